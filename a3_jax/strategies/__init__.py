"""Commitment strategies on one interface: `plan(params, obs, key, state) -> (Commitment, state)`."""

import dataclasses

from a3_jax.commit import A3Config
from a3_jax.policy import FlowPolicy
from a3_jax.strategies.a3 import A3
from a3_jax.strategies.base import SampleInfo, Strategy
from a3_jax.strategies.fixed import Fixed, FixedState, grid_states, sample_chunk

CHOICES = ("a3", "a3-paper", "a3-released", "a3:FIELD=VALUE[:FIELD=VALUE…]", "fixed:L (L in 1…H)",
           "fixed-grid")
PRESETS = {"a3": A3Config, "a3-paper": A3Config.paper, "a3-released": A3Config.released}
# A3Config fields that a strategy name may set (action_scale is the task's, not an experiment's).
OVERRIDABLE = tuple(f.name for f in dataclasses.fields(A3Config)
                    if f.name not in ("action_scale", "num_steps"))


def _value(field: str, text: str, default):
    """`text` as the type of `default` (max_horizon: an int or `none`)."""
    try:
        if isinstance(default, bool):
            if text.lower() not in ("true", "false"):
                raise ValueError
            return text.lower() == "true"
        if field == "max_horizon":
            return None if text.lower() == "none" else int(text)
        return type(default)(text)
    except ValueError:
        kind = "true/false" if isinstance(default, bool) else type(default or 0).__name__
        raise ValueError(f"A3Config.{field} takes a {kind}, got {text!r}") from None


def a3_config(spec: str, num_steps: int = 10) -> A3Config:
    """The `A3Config` of `a3`, `a3-paper`, `a3-released` or any of them with `:field=value` overrides.

    e.g. `a3:delta_scale=0.5:num_samples=16`, `a3-released:bonus_action=false`, `a3:max_horizon=1`.
    """
    base, *pairs = spec.split(":")
    make = PRESETS[base]
    overrides = {}
    for pair in pairs:
        field, sep, text = pair.partition("=")
        if not sep or field not in OVERRIDABLE:
            raise ValueError(f"bad A³ option {pair!r} in {spec!r}; write FIELD=VALUE with FIELD one of "
                             f"{', '.join(OVERRIDABLE)}")
        overrides[field] = _value(field, text, getattr(A3Config(), field))
    return make(num_steps=num_steps, **overrides)


def parse(spec: str, policy: FlowPolicy, num_steps: int = 10) -> Strategy:
    """A strategy from its command-line name: `a3`, `a3-paper`, `a3-released`, `a3:FIELD=VALUE…`,
    `fixed:L`, `fixed-grid`.

    `fixed-grid` is `Fixed(horizon=None)`: the horizon comes from per-environment state, so one run
    covers l = 1 … H (use `grid_states`). Unknown names or horizons outside 1 … H raise ValueError
    naming the valid choices; so do unknown or ill-typed A³ options (see `a3_config`).
    """
    h = policy.horizon
    if spec.split(":")[0] in PRESETS:
        config = a3_config(spec, num_steps)
        config.max_horizon_for(h)  # fails here, before any compilation, rather than at trace time
        return A3(policy, config, spec)
    if spec == "fixed-grid":
        return Fixed(policy, None, num_steps)
    if spec.startswith("fixed:"):
        value = spec.split(":", 1)[1]
        if not value.isdigit() or not 1 <= int(value) <= h:
            raise ValueError(f"fixed horizon must be an integer in 1…{h} (the policy's H), got {value!r}")
        return Fixed(policy, int(value), num_steps)
    raise ValueError(f"unknown strategy {spec!r}; valid: {', '.join(CHOICES)}")


__all__ = ["A3", "CHOICES", "OVERRIDABLE", "a3_config", "Fixed", "FixedState", "SampleInfo", "Strategy",
           "grid_states", "parse", "sample_chunk"]
