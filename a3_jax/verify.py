"""Stage 4: dual hierarchical verification by flow-matching inpainting (DESIGN §4.4, paper §3.3).

For every position i two contexts are held at the draft while the rest is re-decoded:
consensus-ordered invariance `C_inv_i = {j : R_j ranks above R_i}` (paper Eq. 6) and prefix-closed
sequential consistency `C_seq_i = {j : j < i}` (Eq. 8). All queries are stacked into one batch and
denoised in one vmapped loop, then each query's re-decoded action at its own position i is checked
against the draft: `V_i = ∀ continuous d: |ã_{i,d} − a_{i,d}| < δ_d` (Eqs. 7, 9).

Inpainting. `"hard"` (default) replaces the held positions by their noised draft before every
velocity call (`flow.inpaint`); `"guided"` pulls them toward the draft by real-time-chunking guidance
on the one-step denoised estimate (`flow.guided_inpaint`, weights = the context mask), which reaches
the free positions through the model's Jacobian and costs one vector-Jacobian product per step.
Either way the held positions equal the draft after the last step.

Ranking. "j ranks above i" means `R_j > R_i`, or `R_j = R_i` and `j < i` (the paper's strict `>`
leaves ties undefined; breaking them by position makes the order total, so exactly one position,
the first in order, is verified with an empty invariance context).

Checks. `checks="both"` (A³) runs both lists; `"invariance"` or `"sequential"` runs one list only
(the paper's ablation, Table 3: "+ consensus-ordered conditional invariance" alone), the other's
results are all accepted, and only that list's queries are computed. Noise is drawn for both lists
either way and each list keeps its own part, so a one-list run re-decodes its queries with the same
noise as the full run on the same key.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from a3_jax import flow
from a3_jax.spread import batch_map

Array = jax.Array

VERIFICATIONS = ("paper", "released")
INPAINTINGS = ("hard", "guided")
CHECKS = ("both", "invariance", "sequential")


class Verification(NamedTuple):
    """Result of stage 4.

    Attributes:
      v_inv: (H,) bool, V_inv per position.
      v_seq: (H,) bool, V_seq per position.
      rejected_inv: (H,) bool, the invariance query at this position was checked and failed (paper:
        `~v_inv`; released: at most one, the list's first failure in consensus order).
      rejected_seq: (H,) bool, likewise for the sequential list (released: its first failure in time).
      redecoded_inv: (H, A) the invariance query's re-decoded action at each position (normalised;
        rows not verified hold the draft).
      redecoded_seq: (H, A) the same for the sequential queries. Both are candidates for the
        released code's "bonus" action (`a3_jax.commit.bonus_action`).
      chunks_seq: (H, H, A) row i the whole re-decoded chunk of the sequential query of position i
        (the suffix re-planned on the prefix before i; `a3_jax.suffix`); rows of positions not
        queried hold the draft. None where a `Verification` is built by hand.
    """

    v_inv: Array
    v_seq: Array
    rejected_inv: Array
    rejected_seq: Array
    redecoded_inv: Array
    redecoded_seq: Array
    chunks_seq: Array | None = None


def contexts(consensus: Array) -> tuple[Array, Array]:
    """Inpainting contexts of the 2H queries.

    Args:
      consensus: `(H,)` float, R_j.

    Returns:
      `(inv, seq)`, both `(H, H)` bool; row i marks the positions held fixed for query i:
      `inv[i, j]` iff j ranks strictly above i in consensus order (ties: earlier position first);
      `seq[i, j]` iff `j < i`.
    """
    h = consensus.shape[0]
    pos = jnp.arange(h)
    r_i, r_j = consensus[:, None], consensus[None, :]
    inv = (r_j > r_i) | ((r_j == r_i) & (pos[None, :] < pos[:, None]))
    seq = pos[None, :] < pos[:, None]
    return inv, seq


def consensus_rank(consensus: Array) -> Array:
    """Rank of each position in consensus order (0 = highest R, ties to earlier), (H,) int32."""
    inv, _ = contexts(consensus)
    return jnp.sum(inv, axis=1).astype(jnp.int32)


def reverify(velocity_fn: flow.VelocityFn, draft: Array, masks: Array, noise: Array,
             num_steps: int, unroll: bool = False, inpainting: str = "hard",
             max_guidance: float = 5.0, devices: int = 1) -> Array:
    """Re-decodes the draft under Q contexts in one vmapped inpainting loop.

    Args:
      velocity_fn: `(x_t (H, A), t ()) -> (H, A)` of the verifier.
      draft: `(H, A)` normalised draft.
      masks: `(Q, H)` bool, True = held at the draft.
      noise: `(Q, H, A)` one noise per query.
      num_steps: verification Euler steps (static).
      unroll: unroll the Euler loop (see `flow.sample`).
      inpainting: `"hard"` (replacement, `flow.inpaint`) or `"guided"` (`flow.guided_inpaint`).
      max_guidance: β, the guidance clip of `"guided"`.
      devices: devices sharing the Q queries (inside `spread.over_devices`; 1: plain vmap).

    Returns:
      `(Q, H, A)` re-decoded chunks; held positions equal the draft.
    """
    if inpainting not in INPAINTINGS:
        raise ValueError(f"inpainting must be one of {INPAINTINGS}, got {inpainting!r}")
    if not max_guidance > 0:
        raise ValueError(f"max_guidance must be > 0, got {max_guidance}")

    def one(mask, eps):
        if inpainting == "hard":
            return flow.inpaint(velocity_fn, eps, draft, mask, num_steps, unroll)
        out = flow.guided_inpaint(velocity_fn, eps, draft, mask.astype(draft.dtype), num_steps,
                                  max_guidance, unroll)
        return jnp.where(mask[:, None], draft, out)

    return batch_map(one, masks, noise, devices=devices)


def accepted(redecoded: Array, draft: Array, positions: Array, delta: Array,
             continuous_dims: int) -> Array:
    """`V_q = ∀ d < continuous_dims: |redecoded[q, p_q, d] − draft[p_q, d]| < delta_d`, (Q,) bool.

    Non-finite values never pass. `delta` is `(A,)` in normalised units (δ = 1 is one data std).
    """
    got = redecoded[jnp.arange(redecoded.shape[0]), positions, :continuous_dims]
    want = draft[positions, :continuous_dims]
    return jnp.all(jnp.abs(got - want) < delta[:continuous_dims], axis=-1)


def stop_at_first_failure(passed: Array, rank: Array) -> Array:
    """Keeps a pass only if every position ranked at or before it passed, (H,) bool."""
    order = jnp.argsort(rank)
    kept = jnp.cumprod(passed[order].astype(jnp.int32)).astype(bool)
    return jnp.zeros_like(passed).at[order].set(kept)


def first_failure(passed: Array, rank: Array) -> Array:
    """Marks the failed position ranked first (none if every position passed), (H,) bool."""
    order = jnp.argsort(rank)
    failed = ~passed[order]
    return jnp.zeros_like(passed).at[order].set(failed & (jnp.cumsum(failed) == 1))


def verify_draft(velocity_fn: flow.VelocityFn, draft: Array, consensus: Array, key: Array, *,
                 num_steps: int, delta: Array, continuous_dims: int, mode: str = "paper",
                 shared_noise: bool = False, unroll: bool = False, inpainting: str = "hard",
                 max_guidance: float = 5.0, checks: str = "both", prefix: Array | int = 0,
                 devices: int = 1) -> Verification:
    """The whole of stage 4.

    Args:
      velocity_fn: the verifier's velocity on the decision's context.
      draft: `(H, A)` normalised draft.
      consensus: `(H,)` R_j.
      key: PRNG key for the queries' noise.
      num_steps: verification Euler steps (paper: 5).
      delta: `(A,)` acceptance thresholds, normalised units.
      continuous_dims: dims checked (the gripper dims come last and are skipped).
      mode: `"paper"`: 2H queries, every position verified. `"released"`: as the authors' code,
        position 0 is always accepted and held in every context (invariance:
        `{0} ∪ C_inv_i`), 2(H − 1) queries verify positions 1 … H−1, and each list stops at its
        first failure (invariance in consensus order, sequential in time order).
      shared_noise: one noise for all queries instead of fresh noise per query.
      unroll: unroll the Euler loop (see `flow.sample`).
      inpainting: `"hard"` or `"guided"`, how each query holds its context (see `reverify`).
      max_guidance: β, the guidance clip of `"guided"`.
      checks: `"both"` (A³), `"invariance"` or `"sequential"`: which lists run; a list that does
        not run accepts every position (`v` all True, nothing rejected, re-decodings = the draft).
      prefix: () int, the first `prefix` positions are held at the draft in every invariance
        context too (an accepted prefix, `a3_jax.suffix`; sequential contexts hold it already for
        the positions after it). 0: the paper's contexts.
      devices: devices sharing the queries (inside `spread.over_devices`; 1: plain vmap).

    Returns:
      `Verification`.
    """
    if mode not in VERIFICATIONS:
        raise ValueError(f"verification must be one of {VERIFICATIONS}, got {mode!r}")
    if checks not in CHECKS:
        raise ValueError(f"checks must be one of {CHECKS}, got {checks!r}")
    if draft.ndim != 2 or not jnp.issubdtype(draft.dtype, jnp.floating):
        raise ValueError(f"draft must be a floating (H, A) array, got {draft.dtype} {draft.shape}")
    h, a = draft.shape
    if consensus.shape != (h,) or jnp.shape(delta) != (a,):
        raise ValueError(f"consensus must be (H,) = {(h,)} and delta (A,) = {(a,)}, got "
                         f"{consensus.shape} and {jnp.shape(delta)}")
    if not (isinstance(num_steps, int) and num_steps >= 1):
        raise ValueError(f"num_steps must be an int ≥ 1, got {num_steps!r}")
    if not 0 <= continuous_dims <= a:
        raise ValueError(f"continuous_dims must be in 0…A = 0…{a}, got {continuous_dims}")

    released = mode == "released"
    first = int(released)
    positions = jnp.arange(first, h)
    q = h - first
    inv, seq = contexts(consensus)
    if released:
        inv = inv | (jnp.arange(h) == 0)  # position 0, accepted unverified, is held in every context
    inv = inv | (jnp.arange(h) < prefix)[None, :]
    runs = {"inv": checks in ("both", "invariance"), "seq": checks in ("both", "sequential")}
    if shared_noise:
        noise = jnp.broadcast_to(jax.random.normal(key, (h, a)), (2 * q, h, a))
    else:
        noise = jax.random.normal(key, (2 * q, h, a))
    blocks = {"inv": (inv[positions], noise[:q]), "seq": (seq[positions], noise[q:])}
    used = [name for name in ("inv", "seq") if runs[name]]
    masks = jnp.concatenate([blocks[name][0] for name in used], axis=0)
    out = reverify(velocity_fn, draft, masks, jnp.concatenate([blocks[name][1] for name in used]),
                   num_steps, unroll, inpainting, max_guidance, devices)
    ok = accepted(out, draft, jnp.tile(positions, len(used)), delta, continuous_dims)
    head = jnp.ones((first,), bool)
    results = {name: (jnp.ones((h,), bool), draft) for name in ("inv", "seq")}
    chunks_seq = jnp.broadcast_to(draft, (h, h, a))
    for n, name in enumerate(used):
        rows = n * q + jnp.arange(q)
        results[name] = (jnp.concatenate([head, ok[rows]]), draft.at[positions].set(out[rows, positions]))
        if name == "seq":
            chunks_seq = chunks_seq.at[positions].set(out[rows])
    (v_inv, redecoded_inv), (v_seq, redecoded_seq) = results["inv"], results["seq"]
    if not released:
        return Verification(v_inv, v_seq, ~v_inv, ~v_seq, redecoded_inv, redecoded_seq, chunks_seq)
    rank_inv = jnp.where(jnp.arange(h) == 0, -1, consensus_rank(consensus))
    rank_seq = jnp.arange(h)
    return Verification(stop_at_first_failure(v_inv, rank_inv), stop_at_first_failure(v_seq, rank_seq),
                        first_failure(v_inv, rank_inv), first_failure(v_seq, rank_seq),
                        redecoded_inv, redecoded_seq, chunks_seq)
