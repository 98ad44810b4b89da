"""`commit`: the A³ commitment decision, the five stages composed in one jitted function (DESIGN §4).

One call costs one `encode` and `K·num_steps + 2H·verify_steps` velocity evaluations in two batched
loops (sampling and verification), and returns a fixed-shape `Commitment`.
"""

import dataclasses
import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from a3_jax import cluster, integrate, select, verify
from a3_jax.policy import FlowPolicy, Normalization, normalization
from a3_jax.sample import sample_chunks

Array = jax.Array

CONSENSUS = ("mode", "mahalanobis")
MODE_SCALES = ("auto", "policy", "decision", "fixed")


@dataclasses.dataclass(frozen=True)
class A3Config:
    """A³ settings; frozen and hashable, a static argument of `commit`. Defaults follow the paper.

    Attributes:
      num_samples: K, candidate chunks (paper: 8).
      num_steps: Euler steps to sample each candidate.
      verify_steps: Euler steps of each verification query (paper: 5 for π0/π0.5; `released()`: 10).
      window: w, the time-alignment window of the distance, in steps (≥ 0).
      temperature: τ of the cluster score `S_c = p_c·exp(−Disp(c)/τ)`, in units of the mode scale
        (see `mode_scale`); Disp is the mean pairwise D̄ of the cluster (see `a3_jax.cluster`). The
        default τ = 2ε makes a pair at the linking threshold outscore a singleton (2·e^{−1/2} > 1).
      cluster_method: `"components"` (single linkage: connected components of `D̄ ≤ ε`) or
        `"average"` (average-linkage agglomerative merging while the closest pair is ≤ ε).
      cluster_threshold: ε, in units of the mode scale: samples whose mean per-step squared
        separation D̄ is within ε typical nearest-neighbour distances share a mode.
      mode_scale: the unit of ε and τ. `"policy"`: the policy's calibrated typical nearest-neighbour
        D̄ between its own K samples (`policy.mode_scale`, stored with the checkpoint, see
        `a3_jax.calibrate`); `"decision"`: that of this decision's samples; `"fixed"`: 1, i.e. ε and
        τ in raw D̄ units (σ² per step); `"auto"`: the policy's when it has one, else the decision's.
      medoid: `"paper"`: `argmin_k Σ_k' D(k, k')` on the paper's D; `"symmetric"`: on D̄.
      distance_scale: the induced-state unit is `distance_scale · σ_d` per dimension.
      delta_scale: δ = `delta_scale · σ_d`; the paper's default δ = σ is 1.0 (ablated: 0.5–1.5).
      gripper_dims: trailing binary gripper dims, excluded from integration and verification.
      rotation: `"none"` or `"so3"`, see `integrate.induced_states`.
      absolute: actions are absolute targets, not deltas.
      action_scale: execution units per denormalised action unit, per dim (e.g. an environment's
        metres per action unit); None = 1. Matters for SO(3) composition, which needs radians.
      min_horizon, max_horizon: clamp of the committed horizon; max_horizon None = H.
      consensus: `"mode"` (paper: clustering, medoid, Eq. 5) or `"mahalanobis"` (released code).
      verification: `"paper"` (2H queries) or `"released"` (position 0 always accepted and held in
        every context, 2(H−1) queries, each list stopped at its first failure).
      bonus_action: released code: at the first failed position commit the verifier's re-decoded
        action as one extra step, from the list that binds (see `bonus_action`).
      shared_verify_noise: one noise for all verification queries (default: fresh per query).
      inpainting: how a verification query holds its context at the draft: `"hard"` (replacement
        before every velocity call, DESIGN §4.4) or `"guided"` (real-time-chunking guidance on the
        one-step denoised estimate; one vector-Jacobian product per step, not counted in `nfe`).
        See `a3_jax.verify` and docs/algorithm.md, "Verification inpainting".
      max_guidance: β, the clip on the guidance weight of `"guided"` (RTC's default 5).
      unroll: unroll both Euler loops into straight-line code (fewer kernel launches on a GPU,
        longer compiles; results are identical).
    """

    num_samples: int = 8
    num_steps: int = 10
    verify_steps: int = 5
    window: int = 1
    temperature: float = 4.0
    cluster_method: str = "components"
    cluster_threshold: float = 2.0
    mode_scale: str = "auto"
    medoid: str = "paper"
    distance_scale: float = 1.0
    delta_scale: float = 1.0
    gripper_dims: int = 1
    rotation: str = "none"
    absolute: bool = False
    action_scale: tuple[float, ...] | None = None
    min_horizon: int = 1
    max_horizon: int | None = None
    consensus: str = "mode"
    verification: str = "paper"
    bonus_action: bool = False
    shared_verify_noise: bool = False
    inpainting: str = "hard"
    max_guidance: float = 5.0
    unroll: bool = False

    def __post_init__(self):
        if self.action_scale is not None:
            object.__setattr__(self, "action_scale", tuple(float(s) for s in self.action_scale))
        checks = [
            (self.num_samples >= 1, f"num_samples (K) must be ≥ 1, got {self.num_samples}"),
            (self.num_steps >= 1, f"num_steps must be ≥ 1, got {self.num_steps}"),
            (self.verify_steps >= 1, f"verify_steps must be ≥ 1, got {self.verify_steps}"),
            (self.window >= 0, f"window must be ≥ 0, got {self.window}"),
            (self.temperature > 0, f"temperature must be > 0, got {self.temperature}"),
            (self.cluster_threshold >= 0, f"cluster_threshold must be ≥ 0, got {self.cluster_threshold}"),
            (self.distance_scale > 0, f"distance_scale must be > 0, got {self.distance_scale}"),
            (self.delta_scale > 0, f"delta_scale must be > 0, got {self.delta_scale}"),
            (self.gripper_dims >= 0, f"gripper_dims must be ≥ 0, got {self.gripper_dims}"),
            (self.min_horizon >= 1, f"min_horizon must be ≥ 1, got {self.min_horizon}"),
            (self.max_horizon is None or self.max_horizon >= self.min_horizon,
             f"min_horizon ({self.min_horizon}) > max_horizon ({self.max_horizon})"),
            (self.cluster_method in cluster.METHODS,
             f"cluster_method must be one of {cluster.METHODS}, got {self.cluster_method!r}"),
            (self.rotation in integrate.ROTATIONS,
             f"rotation must be one of {integrate.ROTATIONS}, got {self.rotation!r}"),
            (self.consensus in CONSENSUS, f"consensus must be one of {CONSENSUS}, got {self.consensus!r}"),
            (self.mode_scale in MODE_SCALES,
             f"mode_scale must be one of {MODE_SCALES}, got {self.mode_scale!r}"),
            (self.medoid in cluster.MEDOIDS, f"medoid must be one of {cluster.MEDOIDS}, got {self.medoid!r}"),
            (self.verification in verify.VERIFICATIONS,
             f"verification must be one of {verify.VERIFICATIONS}, got {self.verification!r}"),
            (self.inpainting in verify.INPAINTINGS,
             f"inpainting must be one of {verify.INPAINTINGS}, got {self.inpainting!r}"),
            (self.max_guidance > 0, f"max_guidance must be > 0, got {self.max_guidance}"),
            (self.action_scale is None or all(s > 0 for s in self.action_scale),
             f"action_scale entries must be > 0, got {self.action_scale}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"A3Config: {message}")
        for name in ("num_samples", "num_steps", "verify_steps", "window", "gripper_dims", "min_horizon"):
            if not isinstance(getattr(self, name), int):
                raise TypeError(f"A3Config: {name} must be an int, got {getattr(self, name)!r}")

    @classmethod
    def paper(cls, **overrides) -> "A3Config":
        """The paper read literally: fixed ε = 1, τ = 2 in D̄ units (σ² per step; the paper gives no
        values), the paper's medoid, hard-replacement verification with 5 steps."""
        return cls(**{"mode_scale": "fixed", "cluster_threshold": 1.0, "temperature": 2.0,
                      "medoid": "paper", **overrides})

    @classmethod
    def released(cls, **overrides) -> "A3Config":
        """The authors' released code: Mahalanobis consensus, released verification, bonus action,
        and 10 verification steps (its π0.5 LIBERO configs' `spec_diffusion_num_steps`, which sets
        drafting and verification alike)."""
        return cls(**{"consensus": "mahalanobis", "verification": "released", "bonus_action": True,
                      "verify_steps": 10, **overrides})

    def max_horizon_for(self, horizon: int) -> int:
        """The effective max horizon for a policy of chunk length H; ValueError if a bound exceeds H."""
        max_horizon = horizon if self.max_horizon is None else self.max_horizon
        for name, value in (("min_horizon", self.min_horizon), ("max_horizon", max_horizon)):
            if value > horizon:
                raise ValueError(f"{name} must be in 1…{horizon} (the policy's H), got {value}")
        return max_horizon

    def num_queries(self, horizon: int) -> int:
        """Verification queries per decision: 2H (paper) or 2(H − 1) (released)."""
        return 2 * (horizon - (self.verification == "released"))

    def nfe(self, horizon: int) -> int:
        """Velocity evaluations per decision: `K·num_steps + queries·verify_steps`."""
        return self.num_samples * self.num_steps + self.num_queries(horizon) * self.verify_steps


class CommitInfo(NamedTuple):
    """Diagnostics of one decision (fixed shapes).

    Attributes:
      consensus: (H,) R_j of the draft.
      v_inv, v_seq: (H,) bool verification results, before the bonus action.
      labels: (K,) int32 cluster ids.
      draft_index: () int32, k*.
      nfe: () int32 velocity evaluations this decision.
      nonfinite: () bool, the draft had a non-finite entry (then the horizon is `min_horizon`).
    """

    consensus: Array
    v_inv: Array
    v_seq: Array
    labels: Array
    draft_index: Array
    nfe: Array
    nonfinite: Array


class Commitment(NamedTuple):
    """A commitment decision: execute `actions[:horizon]`, then observe again.

    Attributes:
      actions: (H, A) the draft, denormalised (the policy's output units).
      horizon: () int32, l*.
      mask: (H,) bool, `arange(H) < horizon`.
      info: strategy-specific diagnostics; every strategy's info has an `nfe` field.
    """

    actions: Array
    horizon: Array
    mask: Array
    info: Any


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


def _check_call(policy: FlowPolicy, config: A3Config, verifier: FlowPolicy | None, obs: Any,
                key: Array) -> int:
    """Validates a `commit` call at trace time; returns max_horizon."""
    h, a = policy.horizon, policy.action_dim
    if not (isinstance(h, int) and isinstance(a, int) and h >= 1 and a >= 1):
        raise ValueError(f"policy.horizon and policy.action_dim must be positive ints, got {h}, {a}")
    max_horizon = config.max_horizon_for(h)
    if config.gripper_dims >= a:
        raise ValueError(f"gripper_dims ({config.gripper_dims}) leaves no continuous dims of A={a}")
    if config.action_scale is not None and len(config.action_scale) != a:
        raise ValueError(f"action_scale has {len(config.action_scale)} entries, the policy has A={a}")
    if verifier is not None and (verifier.horizon, verifier.action_dim) != (h, a):
        raise ValueError(f"verifier chunk shape {(verifier.horizon, verifier.action_dim)} != policy's {(h, a)}")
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
           verifier: FlowPolicy | None = None, verifier_params: Any = None) -> Commitment:
    """Decides how many actions of a freshly sampled chunk to execute (A³).

    Args:
      params: the policy's parameters.
      obs: one observation, in whatever form `policy.encode` takes (numeric array leaves).
      key: a PRNG key; same key, same decision.
      policy: a `FlowPolicy` (static).
      config: an `A3Config` (static).
      verifier: optional second policy for stage 4 (static; its own `encode` is called once).
      verifier_params: optional verifier parameters (e.g. quantised weights). With no `verifier`,
        stage 4 runs `policy.velocity` with these on the same context, so `encode` runs once.

    Returns:
      `Commitment` with `actions (H, A)`, `horizon ()`, `mask (H,)` and `CommitInfo`.
    """
    max_horizon = _check_call(policy, config, verifier, obs, key)
    h, a = policy.horizon, policy.action_dim
    norm = normalization(policy, params)
    ctx = policy.encode(params, obs)
    sample_key, verify_key = jax.random.split(key)

    chunks = sample_chunks(_checked_velocity(policy, params, ctx, "policy"), sample_key,
                           config.num_samples, h, a, config.num_steps, config.unroll)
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

    v_policy = policy if verifier is None else verifier
    v_params = params if verifier_params is None else verifier_params
    v_ctx = ctx if verifier is None else verifier.encode(v_params, obs)
    checked = verify.verify_draft(
        _checked_velocity(v_policy, v_params, v_ctx, "verifier"), draft, mode.consensus,
        verify_key, num_steps=config.verify_steps, delta=jnp.full((a,), config.delta_scale),
        continuous_dims=continuous, mode=config.verification,
        shared_noise=config.shared_verify_noise, unroll=config.unroll,
        inpainting=config.inpainting, max_guidance=config.max_guidance)

    v_inv, v_seq = checked.v_inv, checked.v_seq
    if config.bonus_action:
        draft, kept = bonus_action(draft, checked)
        v_inv = v_seq = kept
    nonfinite = ~jnp.all(jnp.isfinite(draft))
    horizon = select.committed_horizon(v_inv, v_seq, config.min_horizon, max_horizon)
    horizon = jnp.where(nonfinite, config.min_horizon, horizon).astype(jnp.int32)

    info = CommitInfo(consensus=mode.consensus, v_inv=checked.v_inv, v_seq=checked.v_seq,
                      labels=mode.labels, draft_index=mode.draft_index,
                      nfe=jnp.asarray(config.nfe(h), jnp.int32), nonfinite=nonfinite)
    return Commitment(actions=norm.denormalize(draft), horizon=horizon,
                      mask=jnp.arange(h) < horizon, info=info)
