"""`AdaHorizon(policy, ...)`: head disagreement in the style of AdaHorizon (EverydayVLA, "EverydayVLA:
A Vision-Language-Action Model for Affordable Robotic Manipulation", 2025).

EverydayVLA predicts each chunk twice, with a discrete (binned, token-style) and a continuous
action head on one backbone, and its AdaHorizon rule executes fewer actions where the two disagree.
We did not have the paper's exact formula; the rule below is our reading of its description (and of
the A³ paper's: "adjust windows based on disagreement between discrete and continuous action
heads"), defined precisely here:

1. The continuous prediction a: one chunk sampled from the flow (the same noise as `Fixed` for the
   same key, so the same chunk); the discrete prediction b: the policy's discrete head
   (`discrete_actions`, each entry the centre of its most likely bin, `ModelConfig.action_bins`).
2. Disagreement per step, `d_j = mean_{d continuous} |a_j,d − b_j,d|`, in normalised action units
   (data std; the last `gripper_dims` dimensions, binary gripper commands, are left out).
3. Early replan: if some step j < `min_horizon` has `d_j > replan_threshold`, commit
   `l = max(1, first such j)` (the actions before it; at least one, so the episode moves).
4. Otherwise commit up to the first step at or after the minimum where `d_j > threshold`:
   `l = first j ≥ min_horizon with d_j > threshold`, H if none.
5. `l` is clamped to `max_horizon` (default H). A non-finite `d_j` counts as exceeding both
   thresholds.

The defaults, `threshold` 0.5 and `replan_threshold` 1.0 (normalised units: half and one data
std, the latter A³'s acceptance tolerance δ) and `min_horizon` 2, are round numbers, not tuned on
this suite. The discrete head's bin width (2·range/bins, 6/256 ≈ 0.023 std by default) bounds the
smallest disagreement it can resolve.

NFE per decision: `num_steps` velocity evaluations plus one discrete-head evaluation, `num_steps + 1`.
"""

import dataclasses
import math
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from a3_jax.commitment import Commitment
from a3_jax.policy import FlowPolicy, normalization
from a3_jax.sample import sample_chunks
from a3_jax.strategies.base import Named, check_horizon_bounds, check_num_steps

Array = jax.Array


class AdaHorizonInfo(NamedTuple):
    """Diagnostics of one AdaHorizon decision.

    Attributes:
      nfe: () int32: `num_steps` velocities + 1 discrete-head evaluation.
      disagreement: (H,) float32, d_j (normalised units).
      replanned: () bool, the early-replan rule (step 3) set the horizon.
    """

    nfe: Array
    disagreement: Array
    replanned: Array


def head_disagreement(continuous: Array, discrete: Array, gripper_dims: int) -> Array:
    """`d_j = mean_d |a_j,d − b_j,d|` over the leading `A − gripper_dims` dimensions.

    Args:
      continuous, discrete: `(H, A)` chunks, normalised units.

    Returns:
      `(H,)` float32.
    """
    a = continuous.shape[-1] - gripper_dims
    return jnp.mean(jnp.abs(continuous[:, :a] - discrete[:, :a]), axis=-1).astype(jnp.float32)


def disagreement_horizon(disagreement: Array, threshold: float, replan_threshold: float,
                         min_horizon: int, max_horizon: int) -> tuple[Array, Array]:
    """AdaHorizon's commitment rule (module docstring, steps 3-5).

    Args:
      disagreement: `(H,)` d_j.
      threshold: the disagreement that ends the prefix after the minimum (normalised units).
      replan_threshold: the larger one that cuts it inside the minimum.
      min_horizon: 1 … H; max_horizon: 1 … H, the clamp.

    Returns:
      `(l () int32, replanned () bool)`.
    """
    h = disagreement.shape[0]
    positions = jnp.arange(h)
    ok = jnp.isfinite(disagreement)
    early = (positions < min_horizon) & ~(ok & (disagreement <= replan_threshold))
    late = (positions >= min_horizon) & ~(ok & (disagreement <= threshold))
    replanned = jnp.any(early)
    first_early = jnp.maximum(1, jnp.argmax(early))
    first_late = jnp.where(jnp.any(late), jnp.argmax(late), h)
    horizon = jnp.where(replanned, first_early, first_late)
    return jnp.minimum(horizon, max_horizon).astype(jnp.int32), replanned


@dataclasses.dataclass(frozen=True)
class AdaHorizon(Named):
    """One flow chunk, committed while it agrees with the discrete head's chunk (see the module
    docstring for the rule).

    Attributes:
      policy: a `FlowPolicy` with `discrete_actions(params, obs) -> (H, A)` in normalised units
        (`a3_jax.models.make_policy` of a config with `ModelConfig.action_bins`).
      threshold: d_j above which the prefix ends after the minimum, normalised units (≥ 0).
      replan_threshold: d_j above which it ends inside the minimum (≥ threshold).
      min_horizon: the steps the ordinary threshold does not cut, 1 … H (default 2).
      max_horizon: the longest commitment, min_horizon … H; None (default) is H.
      gripper_dims: trailing action dimensions left out of d_j (default 1).
      num_steps: Euler steps per chunk (default 10).
      label: the display name (`spec.parse` sets it); default the canonical `adahorizon[:…]`.
    """

    policy: FlowPolicy
    threshold: float = 0.5
    replan_threshold: float = 1.0
    min_horizon: int = 2
    max_horizon: int | None = None
    gripper_dims: int = 1
    num_steps: int = 10
    label: str | None = dataclasses.field(default=None, compare=False)

    kind: ClassVar[str] = "adahorizon"

    def __post_init__(self):
        h, a = self.policy.horizon, self.policy.action_dim
        if not callable(getattr(self.policy, "discrete_actions", None)):
            raise ValueError(f"AdaHorizon compares the continuous chunk with a discrete action head's, and "
                             f"this policy ({type(self.policy).__name__}) has none (train one with "
                             "ModelConfig.action_bins, e.g. benchmarks/train_baselines.py --kind adahorizon)")
        for name in ("threshold", "replan_threshold"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                    and value >= 0):
                raise ValueError(f"adahorizon {name} must be a finite number ≥ 0, got {value!r}")
            object.__setattr__(self, name, float(value))
        if self.replan_threshold < self.threshold:
            raise ValueError(f"adahorizon replan_threshold ({self.replan_threshold}) must be ≥ threshold "
                             f"({self.threshold}): it is the larger one, for the first steps")
        check_num_steps(self.num_steps)
        check_horizon_bounds("adahorizon", self.min_horizon, self.max_horizon, h)
        if not (isinstance(self.gripper_dims, int) and 0 <= self.gripper_dims < a):
            raise ValueError(f"adahorizon gripper_dims must be an int in 0…{a - 1}, got {self.gripper_dims!r}")

    @property
    def params(self) -> dict[str, Any]:
        """What a results row records: threshold, replan_threshold, min_horizon, max_horizon,
        gripper_dims, num_steps."""
        return {"threshold": self.threshold, "replan_threshold": self.replan_threshold,
                "min_horizon": self.min_horizon, "max_horizon": self.max_horizon,
                "gripper_dims": self.gripper_dims, "num_steps": self.num_steps}

    @property
    def nfe(self) -> int:
        """Network evaluations per decision: `num_steps` velocities + 1 discrete head."""
        return self.num_steps + 1

    def init(self) -> tuple:
        """No memory: `()`."""
        return ()

    def plan(self, params, obs, key: Array, state: tuple) -> tuple[Commitment, tuple]:
        """One flow chunk `(H, A)` (denormalised) for one observation, committed up to where its
        disagreement with the discrete head's chunk `(H, A)` exceeds the threshold (or replanned
        early past the larger one); `AdaHorizonInfo`."""
        policy, h = self.policy, self.policy.horizon
        ctx = policy.encode(params, obs)
        chunk = sample_chunks(lambda x, t: policy.velocity(params, ctx, x, t), key, 1, h,
                              policy.action_dim, self.num_steps)[0]
        discrete = policy.discrete_actions(params, obs)
        if discrete.shape != chunk.shape:
            raise ValueError(f"policy.discrete_actions must return (H, A) = {chunk.shape}, got {discrete.shape}")
        disagreement = head_disagreement(chunk, discrete, self.gripper_dims)
        horizon, replanned = disagreement_horizon(disagreement, self.threshold, self.replan_threshold,
                                                  self.min_horizon, self.max_horizon or h)
        mask = jnp.arange(h) < horizon
        info = AdaHorizonInfo(jnp.int32(self.nfe), disagreement, replanned)
        return Commitment(normalization(policy, params).denormalize(chunk), horizon, mask, info), state
