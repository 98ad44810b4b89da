"""`MoH(policy, ...)`: cross-horizon agreement, the dynamic inference of Mixture of Horizons (Jing,
Wang, Liu, Tang, Sun, Yao, Wei, Liu, Lu, Ding 2025, "Mixture of Horizons in Action Chunking", arXiv
2511.19433; the rule of its released code, `sample_actions(use_dynamic_replanning=True)`).

The policy is a Mixture-of-Horizons model (`ModelConfig.horizons`, trained by `a3_jax.train` with
MoH's loss): branch m of the shared transformer predicts the chunk's first h_m actions
(h_1 < … < h_M = H) and a gate fuses them (`horizon_velocities`). One chunk is sampled from the
fused velocity (the same noise as `Fixed` for the same key, so the same chunk), and along the way:

1. Disagreement (MoH's per-step L1). At every Euler step n (Δ = 1/N) and position j,
   `δ_n,j = Σ_m g_j,m · Σ_d |Δ·(v_m − v̄)_j,d|`, v̄ = Σ_m g_m v_m the fused velocity and g the gate
   weights (0 for horizons not covering j); summed over the N steps, `D_j = Σ_n δ_n,j`. Units:
   normalised action units (data std) per step of the flow. The sum runs over the continuous
   dimensions (the last `gripper_dims` are binary gripper commands, excluded from every distance in
   this package; `gripper_dims=0` is MoH's sum over every dimension).
2. Threshold, relative to the first steps: `τ = ratio · mean(D_0 … D_{m−1})`, m = `min_horizon`.
3. Commitment: `l = m`; then for j = m, m + 1, …: stop if at most `min_voters` horizons cover j
   (`#{h_k > j} ≤ min_voters`: too few voters to judge), stop if `D_j ≥ τ`, else `l ← j + 1`.
   Finally `l` is clamped to `max_horizon` (default H; MoH's code has no such clamp).

MoH's released defaults for H = 30, horizons 3, 6, …, 30, are `min_horizon` 5, `min_voters` 5 (at
most 15 actions), `ratio` 1. Here the defaults are `min_horizon` 2, `min_voters` 2 and `ratio` 1,
the same proportions for H = 10 and the horizons 2, 4, …, 10 that `benchmarks/train_baselines.py`
trains (at most 6 actions).

NFE per decision: `num_steps` velocity evaluations, each of which runs the M branches in one batch
(about Σ h_m / H times one branch's token work if the masked keys were skipped; here every branch
runs all H tokens).
"""

import dataclasses
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from a3_jax import flow
from a3_jax.commitment import Commitment
from a3_jax.policy import FlowPolicy, normalization
from a3_jax.strategies.base import Named, check_horizon_bounds, check_num_steps

Array = jax.Array


class MoHInfo(NamedTuple):
    """Diagnostics of one MoH decision.

    Attributes:
      nfe: () int32 velocity evaluations (`num_steps`).
      disagreement: (H,) float32, D_j (normalised units).
      threshold: () float32, τ.
    """

    nfe: Array
    disagreement: Array
    threshold: Array


def horizon_coverage(horizons: tuple[int, ...], horizon: int) -> Array:
    """`(H,)` int32: how many horizons cover each position, `#{m : h_m > j}`."""
    return jnp.sum(jnp.arange(horizon)[:, None] < jnp.asarray(horizons)[None, :], axis=1).astype(jnp.int32)


def step_disagreement(velocities: Array, gates: Array, dt: float, continuous: int) -> Array:
    """One Euler step's δ_j = Σ_m g_j,m Σ_{d < continuous} |dt·(v_m − v̄)_j,d|, v̄ = Σ_m g_j,m v_m.

    Args:
      velocities: `(M, H, A)`; gates: `(H, M)`; dt: the step size 1/N; continuous: the number of
        leading dimensions compared (A − gripper_dims).

    Returns:
      `(H,)` float32.
    """
    fused = jnp.sum(gates.T[..., None] * velocities, axis=0)
    gap = jnp.sum(jnp.abs(dt * (velocities - fused[None]))[..., :continuous], axis=-1)  # (M, H)
    return jnp.sum(gates.T * gap, axis=0)


def agreement_horizon(disagreement: Array, coverage: Array, ratio: float, min_horizon: int,
                      min_voters: int, max_horizon: int) -> tuple[Array, Array]:
    """MoH's commitment rule (module docstring, steps 2-3).

    Args:
      disagreement: `(H,)` D_j.
      coverage: `(H,)` int, horizons covering each position (`horizon_coverage`).
      ratio: τ relative to the mean of the first `min_horizon` D_j.
      min_horizon: m, 1 … H, always committed; max_horizon: m … H, the clamp.
      min_voters: a position covered by this many horizons or fewer ends the prefix.

    Returns:
      `(l () int32, τ () float32)`. A non-finite D_j (or τ) stops the prefix there.
    """
    h = disagreement.shape[0]
    threshold = ratio * jnp.mean(disagreement[:min_horizon])
    extends = (disagreement < threshold) & (coverage > min_voters)
    extends = jnp.where(jnp.arange(h) < min_horizon, True, extends)
    horizon = jnp.sum(jnp.cumprod(extends.astype(jnp.int32)))
    return jnp.clip(horizon, min_horizon, max_horizon).astype(jnp.int32), threshold.astype(jnp.float32)


@dataclasses.dataclass(frozen=True)
class MoH(Named):
    """One chunk of a Mixture-of-Horizons policy, committed over the prefix its horizons agree on
    (see the module docstring for the rule).

    Attributes:
      policy: a `FlowPolicy` with `horizon_velocities(params, ctx, x_t, t) -> ((M, H, A), (H, M))`
        and a `horizons` tuple on its module config (`a3_jax.models.make_policy` of a config with
        `ModelConfig.horizons`).
      ratio: τ as a multiple of the mean disagreement of the first `min_horizon` positions (> 0).
      min_horizon: m, the actions always committed, 1 … H (default 2).
      min_voters: positions covered by at most this many horizons end the prefix, 0 … M − 1
        (default 2).
      max_horizon: the longest commitment, min_horizon … H; None (default) is H.
      gripper_dims: trailing action dimensions left out of the disagreement (default 1).
      num_steps: Euler steps per chunk (default 10).
      label: the display name (`spec.parse` sets it); default the canonical `moh[:…]`.
    """

    policy: FlowPolicy
    ratio: float = 1.0
    min_horizon: int = 2
    min_voters: int = 2
    max_horizon: int | None = None
    gripper_dims: int = 1
    num_steps: int = 10
    label: str | None = dataclasses.field(default=None, compare=False)

    kind: ClassVar[str] = "moh"

    def __post_init__(self):
        h, a = self.policy.horizon, self.policy.action_dim
        horizons = policy_horizons(self.policy)
        if not (isinstance(self.ratio, (int, float)) and not isinstance(self.ratio, bool) and self.ratio > 0
                and self.ratio != float("inf")):
            raise ValueError(f"moh ratio must be a finite number > 0, got {self.ratio!r}")
        object.__setattr__(self, "ratio", float(self.ratio))
        check_num_steps(self.num_steps)
        check_horizon_bounds("moh", self.min_horizon, self.max_horizon, h)
        if not (isinstance(self.min_voters, int) and 0 <= self.min_voters < len(horizons)):
            raise ValueError(f"moh min_voters must be an int in 0…{len(horizons) - 1} (the policy has "
                             f"{len(horizons)} horizons), got {self.min_voters!r}")
        if not (isinstance(self.gripper_dims, int) and 0 <= self.gripper_dims < a):
            raise ValueError(f"moh gripper_dims must be an int in 0…{a - 1}, got {self.gripper_dims!r}")

    @property
    def params(self) -> dict[str, Any]:
        """What a results row records: ratio, min_horizon, min_voters, max_horizon, gripper_dims,
        num_steps."""
        return {"ratio": self.ratio, "min_horizon": self.min_horizon, "min_voters": self.min_voters,
                "max_horizon": self.max_horizon, "gripper_dims": self.gripper_dims,
                "num_steps": self.num_steps}

    @property
    def nfe(self) -> int:
        """Velocity evaluations per decision (each one runs every horizon branch)."""
        return self.num_steps

    def init(self) -> tuple:
        """No memory: `()`."""
        return ()

    def plan(self, params, obs, key: Array, state: tuple) -> tuple[Commitment, tuple]:
        """One fused chunk `(H, A)` (denormalised) for one observation, committed over the prefix
        where the horizon branches agree (per-position disagreement `(H,)` against the threshold);
        `MoHInfo`."""
        policy, h, a = self.policy, self.policy.horizon, self.policy.action_dim
        ctx = policy.encode(params, obs)
        noise = jax.random.normal(key, (1, h, a))[0]  # Fixed's noise for the same key
        dt = 1.0 / self.num_steps

        def euler(carry, t):
            x, total = carry
            velocities, gates = policy.horizon_velocities(params, ctx, x, t)
            fused = jnp.sum(gates.T[..., None] * velocities, axis=0)
            total = total + step_disagreement(velocities, gates, dt, a - self.gripper_dims)
            return (x - dt * fused, total), None

        (chunk, disagreement), _ = jax.lax.scan(euler, (noise, jnp.zeros((h,), jnp.float32)),
                                                flow.euler_times(self.num_steps))
        coverage = horizon_coverage(policy_horizons(policy), h)
        horizon, threshold = agreement_horizon(disagreement, coverage, self.ratio, self.min_horizon,
                                               self.min_voters, self.max_horizon or h)
        mask = jnp.arange(h) < horizon
        info = MoHInfo(jnp.int32(self.nfe), disagreement, threshold)
        return Commitment(normalization(policy, params).denormalize(chunk), horizon, mask, info), state


def policy_horizons(policy: FlowPolicy) -> tuple[int, ...]:
    """The horizons h_1 < … < h_M of a Mixture-of-Horizons policy: its `horizons` attribute, else
    its module config's; ValueError for a policy without them."""
    horizons = getattr(policy, "horizons", None)
    if horizons is None:
        horizons = getattr(getattr(getattr(policy, "module", None), "config", None), "horizons", None)
    if not callable(getattr(policy, "horizon_velocities", None)) or not horizons:
        raise ValueError(f"MoH reads the horizon-specific predictions of a Mixture-of-Horizons model, and "
                         f"this policy ({type(policy).__name__}) has none (train one with "
                         "ModelConfig.horizons, e.g. benchmarks/train_baselines.py --kind moh)")
    return tuple(horizons)
