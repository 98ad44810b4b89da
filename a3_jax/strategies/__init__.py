"""Commitment strategies on one interface: `plan(params, obs, key, state) -> (Commitment, state)`."""

from a3_jax.commit import A3Config
from a3_jax.policy import FlowPolicy
from a3_jax.strategies.a3 import A3
from a3_jax.strategies.base import SampleInfo, Strategy
from a3_jax.strategies.fixed import Fixed, FixedState, grid_states, sample_chunk

CHOICES = ("a3", "a3-released", "fixed:L (L in 1…H)", "fixed-grid")


def parse(spec: str, policy: FlowPolicy, num_steps: int = 10) -> Strategy:
    """A strategy from its command-line name: `a3`, `a3-released`, `fixed:L` or `fixed-grid`.

    `fixed-grid` is `Fixed(horizon=None)`: the horizon comes from per-environment state, so one run
    covers l = 1 … H (use `grid_states`). Unknown names or horizons outside 1 … H raise ValueError
    naming the valid choices.
    """
    h = policy.horizon
    if spec == "a3":
        return A3(policy, A3Config(num_steps=num_steps))
    if spec == "a3-released":
        return A3(policy, A3Config.released(num_steps=num_steps))
    if spec == "fixed-grid":
        return Fixed(policy, None, num_steps)
    if spec.startswith("fixed:"):
        value = spec.split(":", 1)[1]
        if not value.isdigit() or not 1 <= int(value) <= h:
            raise ValueError(f"fixed horizon must be an integer in 1…{h} (the policy's H), got {value!r}")
        return Fixed(policy, int(value), num_steps)
    raise ValueError(f"unknown strategy {spec!r}; valid: {', '.join(CHOICES)}")


__all__ = ["A3", "CHOICES", "Fixed", "FixedState", "SampleInfo", "Strategy", "grid_states", "parse",
           "sample_chunk"]
