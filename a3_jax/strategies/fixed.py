"""`fixed(l)`: execute the first l actions of every chunk, the standard paper baseline."""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from a3_jax import flow
from a3_jax.commit import Commitment
from a3_jax.policy import FlowPolicy, normalization
from a3_jax.strategies.base import SampleInfo

Array = jax.Array


class FixedState(NamedTuple):
    """`horizon` () int32: the fixed horizon l, held per environment so that one compiled rollout
    can run the whole grid l = 1 … H side by side (see `grid_states`)."""

    horizon: Array


def sample_chunk(policy: FlowPolicy, params, obs, key: Array, num_steps: int,
                 unroll: bool = False) -> Array:
    """One chunk from the policy, denormalised, `(H, A)`: encode once, `num_steps` Euler steps."""
    ctx = policy.encode(params, obs)
    noise = jax.random.normal(key, (policy.horizon, policy.action_dim))
    chunk = flow.sample(lambda x, t: policy.velocity(params, ctx, x, t), noise, num_steps, unroll)
    return normalization(policy, params).denormalize(chunk)


@dataclasses.dataclass(frozen=True)
class Fixed:
    """Sample one chunk, commit its first `horizon` actions (None: per-environment, from state).

    Attributes:
      policy: the `FlowPolicy`.
      horizon: l in 1 … H, or None to read l from each environment's `FixedState`.
      num_steps: Euler steps per chunk.
    """

    policy: FlowPolicy
    horizon: int | None = None
    num_steps: int = 10

    def __post_init__(self):
        h = self.policy.horizon
        if self.horizon is not None and not (isinstance(self.horizon, int) and 1 <= self.horizon <= h):
            raise ValueError(f"fixed horizon must be an int in 1…{h} (the policy's H), got {self.horizon!r}")
        if self.num_steps < 1:
            raise ValueError(f"num_steps must be ≥ 1, got {self.num_steps}")

    @property
    def name(self) -> str:
        return "fixed" if self.horizon is None else f"fixed:{self.horizon}"

    def init(self) -> FixedState:
        return FixedState(jnp.int32(self.policy.horizon if self.horizon is None else self.horizon))

    def plan(self, params, obs, key: Array, state: FixedState) -> tuple[Commitment, FixedState]:
        actions = sample_chunk(self.policy, params, obs, key, self.num_steps)
        horizon = state.horizon if self.horizon is None else jnp.int32(self.horizon)
        mask = jnp.arange(self.policy.horizon) < horizon
        return Commitment(actions, horizon, mask, SampleInfo(jnp.int32(self.num_steps))), state


def grid_states(horizon: int, num_envs: int) -> tuple[FixedState, Array]:
    """Per-environment `FixedState`s that cycle l = 1 … H over `num_envs` environments.

    Returns:
      `(states, horizons)`: `FixedState` with `(num_envs,)` horizons, and those horizons.
    """
    horizons = (jnp.arange(num_envs, dtype=jnp.int32) % horizon) + 1
    return FixedState(horizons), horizons
