"""`AutoHorizon(policy, ...)`: an attention-based execution horizon in the style of AutoHorizon
(Wang, Zhang, Yan, Kompella, Liu 2026, "VLA Knows Its Limits", arXiv 2602.21445).

AutoHorizon reads the action expert's action→action self-attention as a proxy for how far ahead the
model can predict: intermediate action tokens organise around anchor tokens, and the execution
horizon of each chunk is set where the attention stops following the chunk forward (its released
code calls it an "attention-based soft-pointer horizon"). We did not find the paper's exact formula,
so the rule below is *our reading* of it, defined precisely here:

1. Sample one chunk as `Fixed` does (stage 1 with K = 1, `num_steps` Euler steps, the same noise
   for the same key), and keep the noisy chunk `x_t` the Euler step `step` reads (`t = 1 − step/N`,
   openpi time, see `a3_jax.flow`; step 0 is the pure noise at t = 1).
2. Evaluate the policy's `attention(params, ctx, x_t, t) -> (heads, H, H)` once at that point: row
   i is action query i's attention over the H action keys, summing to 1.
3. The attention centroid of query i, averaged over heads (the soft pointer):
   `c_i = mean_h Σ_j j·A[h, i, j]`, in action positions (0 … H − 1).
4. The pointer advances at query i ≥ 1 when `c_i − c_{i−1} ≥ threshold` (positions per query). The
   first i ≥ 1 where it does not ends the prefix: `l = i` (positions 0 … i − 1 are committed);
   `l = H` if it advances at every i. A non-finite centroid counts as not advancing.
5. `l` is clamped to `[min_horizon, max_horizon]`; the first l actions of the chunk are committed.

A diagonal map (each action attends to itself, `c_i = i`) advances by 1 everywhere and commits the
whole chunk for any threshold ≤ 1; a map whose rows from k on all attend to one column stalls at k
and commits k actions. The default threshold 0.5 sits halfway between "follows the query" (advance
1) and "stuck" (advance 0).

NFE per decision: `num_steps` velocity evaluations plus one attention evaluation (a network forward
of its own), `num_steps + 1` in `AutoHorizonInfo.nfe`.
"""

import dataclasses
import math
from typing import Any, ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from a3_jax import flow
from a3_jax.commitment import Commitment
from a3_jax.policy import FlowPolicy, normalization
from a3_jax.strategies.base import Named, check_horizon_bounds, check_num_steps

Array = jax.Array


class AutoHorizonInfo(NamedTuple):
    """Diagnostics of one AutoHorizon decision.

    Attributes:
      nfe: () int32 network evaluations: `num_steps` velocities + 1 attention.
      centroids: (H,) float32 attention centroids c_i, in action positions.
    """

    nfe: Array
    centroids: Array


def attention_centroids(attention: Array) -> Array:
    """`c_i = mean_h Σ_j j·A[h, i, j]`: where each action query's attention points, on average.

    Args:
      attention: `(heads, H, H)` (or `(H, H)`, one head), rows over the action keys summing to 1.

    Returns:
      `(H,)` float32, in action positions 0 … H − 1.
    """
    attention = attention.astype(jnp.float32)
    if attention.ndim == 2:
        attention = attention[None]
    positions = jnp.arange(attention.shape[-1], dtype=jnp.float32)
    return jnp.mean(jnp.sum(attention * positions, axis=-1), axis=0)


def attention_horizon(centroids: Array, threshold: float, min_horizon: int, max_horizon: int) -> Array:
    """The committed horizon l: the first query i ≥ 1 whose centroid advances by less than
    `threshold` over query i − 1 (H if none), clamped to `[min_horizon, max_horizon]`.

    Args:
      centroids: `(H,)` c_i from `attention_centroids`.
      threshold: the least advance per query, in positions, that keeps the prefix going.
      min_horizon, max_horizon: the clamp, 1 ≤ min ≤ max ≤ H.

    Returns:
      `()` int32.
    """
    h = centroids.shape[0]
    advances = jnp.diff(centroids) >= threshold           # (H − 1,); NaN compares False: a stall
    stops = jnp.where(advances, h, jnp.arange(1, h))
    horizon = jnp.min(jnp.concatenate([stops, jnp.array([h])]))
    return jnp.clip(horizon, min_horizon, max_horizon).astype(jnp.int32)


def sample_reading(velocity_fn: flow.VelocityFn, noise: Array, num_steps: int, step: int) -> tuple[Array, Array]:
    """`flow.sample`, also returning the noisy chunk the Euler step `step` is evaluated at.

    Args:
      velocity_fn: `(x_t (H, A), t ()) -> (H, A)`.
      noise: `(H, A)`, x at t = 1.
      num_steps: N (static); step: 0 … N − 1 (static).

    Returns:
      `(x_0, x_{t_step})`, both `(H, A)`; `t_step = 1 − step/N`.
    """
    dt = 1.0 / num_steps

    def euler(x, t):
        return x - dt * velocity_fn(x, t), x

    x, visited = jax.lax.scan(euler, noise, flow.euler_times(num_steps))
    return x, visited[step]


@dataclasses.dataclass(frozen=True)
class AutoHorizon(Named):
    """One chunk, committed up to where the action self-attention stops advancing (see the module
    docstring for the rule).

    Attributes:
      policy: a `FlowPolicy` with an `attention(params, ctx, x_t, t) -> (heads, H, H)` method
        (`a3_jax.models.make_policy`'s has one: the last block's action→action attention).
      threshold: the least advance of the attention centroid per action query, in action positions
        per query, that keeps the committed prefix going (default 0.5; any finite number).
      step: which Euler step's `(x_t, t)` the attention reads, 0 … num_steps − 1 (default 0: the
        first, pure noise at t = 1).
      min_horizon: the shortest commitment, 1 … H (default 1).
      max_horizon: the longest, min_horizon … H; None (default) is H.
      num_steps: Euler steps per chunk (default 10).
      label: the display name (`spec.parse` sets it); default the canonical `autohorizon[:…]`.
    """

    policy: FlowPolicy
    threshold: float = 0.5
    step: int = 0
    min_horizon: int = 1
    max_horizon: int | None = None
    num_steps: int = 10
    label: str | None = dataclasses.field(default=None, compare=False)

    kind: ClassVar[str] = "autohorizon"

    def __post_init__(self):
        h = self.policy.horizon
        if not callable(getattr(self.policy, "attention", None)):
            raise ValueError(f"AutoHorizon reads the action expert's self-attention, and this policy "
                             f"({type(self.policy).__name__}) has no `attention(params, ctx, x_t, t)` "
                             "method (a FlaxPolicy needs attention_method; a3_jax.models.make_policy "
                             "sets it)")
        if not (isinstance(self.threshold, (int, float)) and not isinstance(self.threshold, bool)
                and math.isfinite(self.threshold)):
            raise ValueError(f"autohorizon threshold must be a finite number, got {self.threshold!r}")
        object.__setattr__(self, "threshold", float(self.threshold))
        check_num_steps(self.num_steps)
        if not (isinstance(self.step, int) and 0 <= self.step < self.num_steps):
            raise ValueError(f"autohorizon step must be an int in 0…{self.num_steps - 1} (an Euler step "
                             f"of num_steps={self.num_steps}), got {self.step!r}")
        check_horizon_bounds("autohorizon", self.min_horizon, self.max_horizon, h)

    @property
    def params(self) -> dict[str, Any]:
        """What a results row records: threshold, step, min_horizon, max_horizon, num_steps."""
        return {"threshold": self.threshold, "step": self.step, "min_horizon": self.min_horizon,
                "max_horizon": self.max_horizon, "num_steps": self.num_steps}

    @property
    def nfe(self) -> int:
        """Network evaluations per decision: `num_steps` velocities + 1 attention."""
        return self.num_steps + 1

    def init(self) -> tuple:
        """No memory: `()`."""
        return ()

    def plan(self, params, obs, key: Array, state: tuple) -> tuple[Commitment, tuple]:
        """One chunk `(H, A)` (denormalised) for one observation, committed up to where its
        attention centroids `(H,)` stop advancing by `threshold`; `AutoHorizonInfo`."""
        policy, h, a = self.policy, self.policy.horizon, self.policy.action_dim
        ctx = policy.encode(params, obs)
        noise = jax.random.normal(key, (1, h, a))[0]  # Fixed's noise for the same key
        chunk, x_read = sample_reading(lambda x, t: policy.velocity(params, ctx, x, t), noise,
                                       self.num_steps, self.step)
        t_read = flow.euler_times(self.num_steps)[self.step]
        attention = policy.attention(params, ctx, x_read, t_read)
        if attention.shape[-2:] != (h, h) or attention.ndim not in (2, 3):
            raise ValueError(f"policy.attention must return (heads, H, H) with H = {h}, got {attention.shape}")
        centroids = attention_centroids(attention)
        horizon = attention_horizon(centroids, self.threshold, self.min_horizon, self.max_horizon or h)
        mask = jnp.arange(h) < horizon
        info = AutoHorizonInfo(jnp.int32(self.nfe), centroids)
        return Commitment(normalization(policy, params).denormalize(chunk), horizon, mask, info), state
