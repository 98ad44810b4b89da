"""Beyond the paper: suffix re-verification, A³'s commitment extended past its first failure.

The paper's future work (§6): prefix-closed acceptance "conservatively discards the entire suffix
following the first verification failure. Selectively re-planning and re-verifying such suffixes
could recover usable subsequent actions while preserving causal execution." This is one such rule,
`A3Config.suffix_rounds` rounds of it after stage 4 (off by default).

One round, with l the committed length so far (positions < l accepted) and l < H:
1. Re-plan. The sequential query of position l held the accepted prefix {j < l} at the draft and
   re-decoded everything else, so its output from l on is the suffix re-planned on the accepted
   prefix (no extra network call). The proposal is the accepted prefix followed by that suffix.
2. Re-verify. Both of A³'s checks on the proposal, 2H queries with fresh noise: invariance contexts
   in the original consensus order with the accepted prefix also held in every one of them,
   sequential contexts {j < i} as always; positions < l stay accepted.
3. Extend. l' = the leading run of accepted positions. If l' > l the proposal and l' replace the
   draft and l, and the next round starts from l'; otherwise the rounds stop.
Every committed action passed both checks in the round that accepted it, conditioned on all the
actions before it, so the commitment stays prefix-closed and never skips an unverified action.
The consensus order of a re-planned suffix is the original R (its samples' agreement at those time
steps): the re-planned suffix has no K samples of its own.

Cost. Shapes are fixed, so every round runs whether or not it is needed: a decision costs A³'s NFE
plus `rounds · 2H · verify_steps` (`A3Config.nfe` counts it).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from a3_jax import flow, select, verify

Array = jax.Array


class Extension(NamedTuple):
    """Result of the suffix rounds: `draft (H, A)` the draft with its re-planned suffix (normalised),
    `length ()` int32 the accepted prefix (before clamping), `extended ()` int32 rounds that grew it."""

    draft: Array
    length: Array
    extended: Array


def extend(velocity_fn: flow.VelocityFn, draft: Array, consensus: Array, checked: verify.Verification,
           key: Array, *, rounds: int, num_steps: int, delta: Array, continuous_dims: int,
           shared_noise: bool = False, unroll: bool = False, inpainting: str = "hard",
           max_guidance: float = 5.0, devices: int = 1) -> Extension:
    """Up to `rounds` rounds of suffix re-planning and re-verification (the module's rule).

    Args:
      velocity_fn: the verifier's velocity on the decision's context.
      draft: `(H, A)` normalised draft, as verified by stage 4.
      consensus: `(H,)` R_j of the draft (the invariance order of every round).
      checked: stage 4's `Verification` of `draft` (paper mode, both lists, with `chunks_seq`).
      key: PRNG key of the rounds' queries.
      rounds: R ≥ 1 (static).
      num_steps, delta, continuous_dims, shared_noise, unroll, inpainting, max_guidance, devices: as for
        `verify.verify_draft`.

    Returns:
      `Extension`.
    """
    if checked.chunks_seq is None:
        raise ValueError("suffix re-verification needs the sequential queries' chunks (verify_draft's)")
    h = draft.shape[0]
    pos = jnp.arange(h)
    length = select.leading_run(checked.v_inv & checked.v_seq)

    def one(carry, round_key):
        current, chunks_seq, length, open_ = carry
        replan = chunks_seq[jnp.minimum(length, h - 1)]
        proposal = jnp.where((pos < length)[:, None], current, replan)
        again = verify.verify_draft(velocity_fn, proposal, consensus, round_key, num_steps=num_steps,
                                    delta=delta, continuous_dims=continuous_dims,
                                    shared_noise=shared_noise, unroll=unroll, inpainting=inpainting,
                                    max_guidance=max_guidance, prefix=length, devices=devices)
        passed = (again.v_inv & again.v_seq) | (pos < length)
        grown = select.leading_run(passed)
        grow = open_ & (grown > length)
        carry = (jnp.where(grow, proposal, current), jnp.where(grow, again.chunks_seq, chunks_seq),
                 jnp.where(grow, grown, length), grow)
        return carry, grow

    init = (draft, checked.chunks_seq, length, length < h)
    (draft, _, length, _), grew = jax.lax.scan(one, init, jax.random.split(key, rounds))
    return Extension(draft, length.astype(jnp.int32), jnp.sum(grew, dtype=jnp.int32))
