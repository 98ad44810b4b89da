"""Commitment strategies as values on one interface: `plan(params, obs, key, state) -> (Commitment, state)`.

`A3(policy, config)` and `Fixed(policy, horizon, num_steps)` are built directly or from their names
by `spec.parse` (the one place the name grammar lives; see `a3_jax.strategies.spec`).
"""

from a3_jax.commitment import SampleInfo
from a3_jax.strategies import spec
from a3_jax.strategies.a3 import A3
from a3_jax.strategies.base import Strategy
from a3_jax.strategies.fixed import Fixed, FixedState, grid_states
from a3_jax.strategies.spec import CHOICES, OVERRIDABLE, a3_config, describe, parse

__all__ = ["A3", "CHOICES", "OVERRIDABLE", "a3_config", "describe", "Fixed", "FixedState", "SampleInfo",
           "Strategy", "grid_states", "parse", "spec"]
