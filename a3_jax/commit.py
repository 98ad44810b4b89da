"""`commit`: the A³ commitment decision, the five stages composed in one jitted function (DESIGN §4).

One call costs one `encode` and `K·num_steps + 2H·verify_steps` velocity evaluations in two batched
loops (sampling and verification; `A3Config.nfe` for the other options), and returns a fixed-shape
`Commitment`.
"""

import functools
from typing import Any

import jax
import jax.numpy as jnp

from a3_jax import cluster, integrate, select, spread, suffix, verify
from a3_jax.commitment import CommitInfo, Commitment
from a3_jax.config import A3Config
from a3_jax.frozen import Frozen, context, hold, sample_with_prefix
from a3_jax.policy import FlowPolicy, Normalization, normalization
from a3_jax.sample import sample_chunks

Array = jax.Array


def bonus_action(draft: Array, checked: verify.Verification) -> tuple[Array, Array]:
    """The released code's bonus action: one more step, the verifier's re-decoding at the failure.

    With `l_inv`, `l_seq` the leading runs of V_inv and V_seq, `l = min(l_inv, l_seq)` is the first
    failed position. The list that binds (the shorter run; the sequential one on ties) supplies its
    re-decoded action at l, if it checked and rejected l: always for the sequential list (time
    order); for the released invariance list only when its first failure in consensus order is l
    itself (a list stopped earlier never verified l: no bonus). Nothing failed (l = H): no bonus.

    Args:
      draft: `(H, A)` normalised draft.
      checked: the draft's `Verification`.

    Returns:
      `(chunk, kept)`: `(H, A)` the draft with the bonus at l, `(H,)` bool the positions to commit,
      the verified prefix and then the bonus (nothing after it).
    """
    h = draft.shape[0]
    l_inv, l_seq = select.leading_run(checked.v_inv), select.leading_run(checked.v_seq)
    l = jnp.minimum(l_inv, l_seq)
    from_seq = l_seq <= l_inv
    rejected = jnp.where(from_seq, checked.rejected_seq, checked.rejected_inv)
    at = (jnp.arange(h) == l) & rejected
    redecoded = jnp.where(from_seq, checked.redecoded_seq, checked.redecoded_inv)
    return jnp.where(at[:, None], redecoded, draft), (jnp.arange(h) < l) | at


def check_config(policy: FlowPolicy, config: A3Config, verifier: FlowPolicy | None = None) -> int:
    """Checks that `config` fits `policy` (and `verifier`); returns the effective max horizon.

    What `commit` checks of its static arguments, callable before anything is traced (the strategy
    grammar calls it when it parses a name): positive int H and A, horizon bounds within 1 … H,
    continuous dims left after the gripper's, one `action_scale` entry per action dim, a verifier
    of the same chunk shape, a policy that can quantise itself where `verifier_bits` asks for it
    (and no verifier is given: a given one wins), and a calibrated scale where `mode_scale="policy"`
    asks for one.

    Raises:
      ValueError: naming the setting and the policy's value it conflicts with.
    """
    h, a = policy.horizon, policy.action_dim
    if not (isinstance(h, int) and isinstance(a, int) and h >= 1 and a >= 1):
        raise ValueError(f"policy.horizon and policy.action_dim must be positive ints, got {h}, {a}")
    max_horizon = config.max_horizon_for(h)
    if config.gripper_dims >= a:
        raise ValueError(f"gripper_dims ({config.gripper_dims}) leaves no continuous dims of A={a}")
    if config.action_scale is not None and len(config.action_scale) != a:
        raise ValueError(f"action_scale has {len(config.action_scale)} entries, the policy has A={a}")
    if config.rotation == "so3" and a - config.gripper_dims != 6:
        raise ValueError(f"rotation='so3' needs 6 continuous dims (xyz + rotation vector), got "
                         f"A={a} with gripper_dims={config.gripper_dims}")
    if verifier is not None and (verifier.horizon, verifier.action_dim) != (h, a):
        raise ValueError(f"verifier chunk shape {(verifier.horizon, verifier.action_dim)} != policy's {(h, a)}")
    if config.verifier_bits and verifier is None and not callable(getattr(policy, "quantized", None)):
        raise ValueError(f"verifier_bits={config.verifier_bits} needs a policy with `quantized(bits)` (a "
                         "FlaxPolicy over a module with a quant_bits field, e.g. the bundled action expert); "
                         "for another policy pass commit(..., verifier=...) yourself")
    if config.consensus == "mode":
        mode_scale(policy, config)
    return max_horizon


def _check_call(policy: FlowPolicy, config: A3Config, verifier: FlowPolicy | None, obs: Any,
                key: Array) -> int:
    """Validates a `commit` call at trace time; returns max_horizon."""
    max_horizon = check_config(policy, config, verifier)
    key_ok = jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key) or (
        key.dtype == jnp.uint32 and key.shape == (2,))
    if not key_ok:
        raise TypeError(f"key must be a jax.random key, got dtype {key.dtype} shape {key.shape}")
    for leaf in jax.tree_util.tree_leaves(obs):
        if not (jnp.issubdtype(leaf.dtype, jnp.number) or leaf.dtype == jnp.bool_):
            raise TypeError(f"observation leaves must be numeric arrays, got dtype {leaf.dtype}")
    return max_horizon


def unit_free_states(chunks: Array, norm: Normalization, config: A3Config) -> Array:
    """Stage 2 in A³'s distance unit: `(K, H, A)` normalised chunks -> `(K, H, P)` induced states,
    each continuous dim divided by `distance_scale · σ_d · action_scale_d` (one typical action step)."""
    a = chunks.shape[-1]
    scale = jnp.ones((a,)) if config.action_scale is None else jnp.asarray(config.action_scale)
    states = integrate.induced_states(norm.denormalize(chunks) * scale,
                                      gripper_dims=config.gripper_dims, rotation=config.rotation,
                                      absolute=config.absolute)
    continuous = a - config.gripper_dims
    return states / (config.distance_scale * norm.std[:continuous] * scale[:continuous])


def mode_scale(policy: FlowPolicy, config: A3Config) -> float | None:
    """The unit of ε and τ for `cluster.mode_consensus`: a float, or None for the decision's own.

    Raises ValueError for `mode_scale="policy"` when the policy declares no calibrated scale.
    """
    calibrated = getattr(policy, "mode_scale", None)
    if config.mode_scale == "fixed":
        return 1.0
    if config.mode_scale == "decision" or (config.mode_scale == "auto" and calibrated is None):
        return None
    if calibrated is None:
        raise ValueError("A3Config.mode_scale='policy' but the policy has no calibrated mode_scale; "
                         "calibrate it with a3_jax.calibrate.mode_scale, or use 'decision' or 'fixed'")
    return float(calibrated)


def _checked_velocity(policy: FlowPolicy, params: Any, ctx: Any, name: str):
    """`velocity_fn(x_t, t)` on one context, its output shape and dtype checked at trace time."""

    def velocity_fn(x_t, t):
        v = policy.velocity(params, ctx, x_t, t)
        if v.shape != x_t.shape:
            raise ValueError(f"{name}.velocity returned shape {v.shape}, expected (H, A) = {x_t.shape}")
        if not jnp.issubdtype(v.dtype, jnp.floating):
            raise TypeError(f"{name}.velocity returned dtype {v.dtype}, expected floating point")
        return v

    return velocity_fn


@functools.partial(jax.jit, static_argnames=("policy", "config", "verifier"))
def commit(params: Any, obs: Any, key: Array, *, policy: FlowPolicy, config: A3Config = A3Config(),
           verifier: FlowPolicy | None = None, verifier_params: Any = None,
           frozen: Frozen | None = None) -> Commitment:
    """Decides how many actions of a freshly sampled chunk to execute (A³).

    Args:
      params: the policy's parameters.
      obs: one observation, in whatever form `policy.encode` takes (numeric array leaves).
      key: a PRNG key; same key, same decision.
      policy: a `FlowPolicy` (static).
      config: an `A3Config` (static).
      verifier: optional second policy for stage 4 (static; its own `encode` is called once). None
        with `config.verifier_bits`: `policy.quantized(config.verifier_bits)`.
      verifier_params: optional verifier parameters (e.g. quantised weights). With no `verifier`,
        stage 4 runs `policy.velocity` with these on the same context, so `encode` runs once.
      frozen: beyond the paper, A³ under inference delay: the d actions that execute while this
        decision is computed (`a3_jax.frozen`). Every candidate is inpainted on them
        (`config.inpainting`), the draft holds them exactly, every verification context holds them
        (invariance: with its own context; sequential: as part of every prefix), and they count as
        accepted, so l* ≥ d and A³'s checks decide how far past them to commit. None: the paper's
        decision, unchanged.

    Returns:
      `Commitment` with `actions (H, A)`, `horizon ()`, `mask (H,)` and `CommitInfo`.
    """
    max_horizon = _check_call(policy, config, verifier, obs, key)
    decide = functools.partial(_decide, policy=policy, config=config, verifier=verifier,
                               max_horizon=max_horizon)
    if config.devices > 1:  # every device decides, each computing its share of the batches
        decide = spread.over_devices(decide, config.devices)
    return decide(params, obs, key, verifier_params, frozen)


def _decide(params: Any, obs: Any, key: Array, verifier_params: Any, frozen: Frozen | None, *,
            policy: FlowPolicy, config: A3Config, verifier: FlowPolicy | None,
            max_horizon: int) -> Commitment:
    """`commit`'s five stages, its arguments checked."""
    h, a = policy.horizon, policy.action_dim
    norm = normalization(policy, params)
    ctx = policy.encode(params, obs)
    sample_key, verify_key = jax.random.split(key)

    if frozen is None:
        chunks = sample_chunks(_checked_velocity(policy, params, ctx, "policy"), sample_key,
                               config.num_samples, h, a, config.num_steps, config.unroll,
                               config.devices)
    else:
        known, held = context(frozen, h, norm)
        chunks = sample_with_prefix(_checked_velocity(policy, params, ctx, "policy"), sample_key,
                                    config.num_samples, known, held, config.num_steps,
                                    config.inpainting, config.max_guidance, config.unroll,
                                    devices=config.devices)
    states = unit_free_states(chunks, norm, config)
    continuous = a - config.gripper_dims
    if config.consensus == "mode":
        mode = cluster.mode_consensus(states, window=config.window,
                                      threshold=config.cluster_threshold,
                                      temperature=config.temperature, method=config.cluster_method,
                                      scale=mode_scale(policy, config), medoid_rule=config.medoid)
    else:
        mode = cluster.mahalanobis_consensus(states)
    draft = chunks[mode.draft_index]

    if verifier is None and config.verifier_bits:
        verifier = policy.quantized(config.verifier_bits)  # `_check_call` checked it exists
    v_policy = policy if verifier is None else verifier
    v_params = params if verifier_params is None else verifier_params
    v_ctx = ctx if verifier is None else verifier.encode(v_params, obs)
    checked = verify.verify_draft(
        _checked_velocity(v_policy, v_params, v_ctx, "verifier"), draft, mode.consensus,
        verify_key, num_steps=config.verify_steps, delta=jnp.full((a,), config.delta_scale),
        continuous_dims=continuous, mode=config.verification,
        shared_noise=config.shared_verify_noise, unroll=config.unroll,
        inpainting=config.inpainting, max_guidance=config.max_guidance, checks=config.checks,
        devices=config.devices,
        **({} if frozen is None else {"prefix": jnp.sum(held, dtype=jnp.int32)}))
    if frozen is not None:  # the frozen actions execute whatever the checks say
        checked = checked._replace(v_inv=checked.v_inv | held, v_seq=checked.v_seq | held)

    v_inv, v_seq = checked.v_inv, checked.v_seq
    if config.bonus_action:
        draft, kept = bonus_action(draft, checked)
        v_inv = v_seq = kept
    nonfinite = ~jnp.all(jnp.isfinite(draft))
    planned, extended = draft, jnp.int32(0)
    if config.suffix_rounds:
        grown = suffix.extend(
            _checked_velocity(v_policy, v_params, v_ctx, "verifier"), draft, mode.consensus,
            checked, jax.random.fold_in(verify_key, 1), rounds=config.suffix_rounds,
            num_steps=config.verify_steps, delta=jnp.full((a,), config.delta_scale),
            continuous_dims=continuous, shared_noise=config.shared_verify_noise,
            unroll=config.unroll, inpainting=config.inpainting, max_guidance=config.max_guidance,
            devices=config.devices)
        planned, extended = grown.draft, grown.extended
        v_inv = v_seq = jnp.arange(h) < grown.length
    horizon = select.committed_horizon(v_inv, v_seq, config.min_horizon, max_horizon)
    horizon = jnp.where(nonfinite, config.min_horizon, horizon).astype(jnp.int32)
    mask = jnp.arange(h) < horizon
    # The committed prefix from the (possibly re-planned) chunk, the uncommitted rest the draft's.
    actions = jnp.where(mask[:, None], planned, draft)

    info = CommitInfo(consensus=mode.consensus, v_inv=checked.v_inv, v_seq=checked.v_seq,
                      labels=mode.labels, draft_index=mode.draft_index,
                      nfe=jnp.asarray(config.nfe(h), jnp.int32), nonfinite=nonfinite,
                      extended=extended)
    actions = norm.denormalize(actions)
    if frozen is not None:
        actions = hold(actions, frozen)
    return Commitment(actions=actions, horizon=horizon, mask=mask, info=info)
