"""Strategy names: the grammar, parsed here and nowhere else (at the edges: CLI, `eval.run`, benchmarks).

    a3 | a3-paper | a3-released          A3(policy, A3Config() | .paper() | .released())
    PRESET:FIELD=VALUE[:FIELD=VALUE…]    the same with A3Config fields set, e.g. `a3:num_steps=5`,
                                         `a3-released:bonus_action=false`, `a3:max_horizon=none`
    fixed:L[:num_steps=N]                Fixed(policy, L, N), L in 1 … H
    fixed-grid[:num_steps=N]             Fixed(policy, None, N): every l = 1 … H in one rollout
    ensemble[:m=M][:num_steps=N]         TemporalEnsemble(policy, M, N): ACT's temporal ensembling
    bid:weak=NAME[:samples=N][:horizon=L][:decay=R][:num_steps=S]
                                         BID(policy, the policy NAME, …): bidirectional decoding;
                                         NAME a bundled policy or a policy directory (no `:` in it),
                                         `none` for no weak policy (BID's ablation)
    autohorizon[:threshold=T][:step=S][:min_horizon=L][:max_horizon=L|none][:num_steps=N]
                                         AutoHorizon(policy, T, S, …): commit up to where the
                                         action self-attention stops advancing
    moh[:ratio=R][:min_horizon=L][:min_voters=V][:max_horizon=L|none][:gripper_dims=G][:num_steps=N]
                                         MoH(policy, R, L, V, …): commit the prefix a
                                         Mixture-of-Horizons policy's horizons agree on
    adahorizon[:threshold=T][:replan_threshold=R][:min_horizon=L][:max_horizon=L|none]
              [:gripper_dims=G][:num_steps=N]
                                         AdaHorizon(policy, T, R, L, …): commit while the flow
                                         chunk agrees with the discrete head's
    rtc:L[:inpainting=guided|hard][:max_guidance=B][:overlap=exp|linear|none][:num_steps=N]
                                         RTC(policy, L, …): real-time chunking, for evaluations
                                         under inference delay (without delay it is fixed:L)

The inference delay is not part of a name: it is the robot's (the harness's), an evaluation option
(`a3 eval --delay D`, `a3_jax.eval.delay`) that every strategy of a run shares; a strategy learns
the actions it must freeze from the harness (`plan_delayed`). Under delay `fixed:L` is the naive
baseline, `rtc:L` inpaints the frozen actions (guided, with RTC's soft mask over the previous chunk), and
every A³ name is A³ with delay.

Every `A3Config` field but `action_scale` (the task's units, not an experiment's) can be set, each
through this one path; `num_steps` (Euler steps per sampled chunk) defaults to 10 for every kind.
`ablation` is not a strategy but a list of them, the paper's Table 3 (`ablation_specs`); `expand`
replaces it in a list of names.

`parse(text, policy)` gives the value, labelled with `text` as written (results rows and files keep
the user's spelling, so `parse(text, policy).name == text`); `name(strategy)` writes a value's
canonical name (`parse(name(s), policy) == s`); `describe(text)` reads the kind and parameters from
a name without a policy (for results files written before rows recorded them).
"""

import dataclasses
import functools
import math
from typing import Any

from a3_jax.commit import check_config
from a3_jax.config import A3Config
from a3_jax.frozen import INPAINTINGS, OVERLAPS
from a3_jax.policy import FlowPolicy
from a3_jax.strategies.a3 import A3
from a3_jax.strategies.adahorizon import AdaHorizon
from a3_jax.strategies.autohorizon import AutoHorizon
from a3_jax.strategies.base import Strategy
from a3_jax.strategies.bid import BID, WeakPolicy
from a3_jax.strategies.ensemble import TemporalEnsemble
from a3_jax.strategies.fixed import Fixed
from a3_jax.strategies.moh import MoH
from a3_jax.strategies.rtc import RTC

CHOICES = ("a3", "a3-paper", "a3-released", "a3:FIELD=VALUE[:FIELD=VALUE…]", "fixed:L (L in 1…H)",
           "fixed-grid", "fixed:L:num_steps=N", "fixed-grid:num_steps=N", "ensemble[:m=M]",
           "bid:weak=NAME[:samples=N:horizon=L:decay=R]",
           "autohorizon[:threshold=T:step=S:min_horizon=L:max_horizon=L:num_steps=N]",
           "moh[:ratio=R:min_horizon=L:min_voters=V:max_horizon=L]",
           "adahorizon[:threshold=T:replan_threshold=R:min_horizon=L:max_horizon=L]",
           "rtc:L[:inpainting=guided|hard:max_guidance=B:overlap=exp|linear|none:num_steps=N]", "ablation (the paper's Table 3 rows)")
PRESETS = {"a3": A3Config, "a3-paper": A3Config.paper, "a3-released": A3Config.released}
# A3Config fields that a strategy name may set (action_scale is the task's, not an experiment's).
OVERRIDABLE = tuple(f.name for f in dataclasses.fields(A3Config) if f.name != "action_scale")


def _defaults(cls, *names: str) -> dict[str, Any]:
    return {f.name: f.default for f in dataclasses.fields(cls) if f.name in names}


FIXED_NUM_STEPS = _defaults(Fixed, "num_steps")["num_steps"]
ENSEMBLE_DEFAULTS = _defaults(TemporalEnsemble, "m", "num_steps")
BID_DEFAULTS = {"weak": "", **_defaults(BID, "samples", "horizon", "decay", "num_steps")}
AUTOHORIZON_DEFAULTS = _defaults(AutoHorizon, "threshold", "step", "min_horizon", "max_horizon", "num_steps")
MOH_DEFAULTS = _defaults(MoH, "ratio", "min_horizon", "min_voters", "max_horizon", "gripper_dims", "num_steps")
ADAHORIZON_DEFAULTS = _defaults(AdaHorizon, "threshold", "replan_threshold", "min_horizon", "max_horizon",
                                "gripper_dims", "num_steps")
RTC_DEFAULTS = _defaults(RTC, "inpainting", "max_guidance", "overlap", "num_steps")
# The paper's ablation (Table 3) in order: the policy at its default horizon, + consensus-ordered
# conditional invariance alone, + prefix-closed sequential consistency (A³); then consensus without
# clustering (the paper's formula over all K samples, and the released code's Mahalanobis
# consensus) and the released-code variant. `{default}` is the policy's default_horizon.
ABLATION = ("fixed:{default}", "a3:checks=invariance", "a3", "a3:cluster_method=none",
            "a3:consensus=mahalanobis", "a3-released")


def _value(owner: str, field: str, text: str, default):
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
        kind = "true or false" if isinstance(default, bool) else \
            {"int": "an int", "float": "a number"}.get(type(default or 0).__name__, "a string")
        kind += " or none" if field == "max_horizon" else ""
        raise ValueError(f"{owner}.{field} takes {kind}, got {text!r}") from None


def _format(value) -> str:
    """The text `_value` reads back as `value`."""
    if isinstance(value, bool):
        return str(value).lower()
    return "none" if value is None else str(value)


def _options(text: str, pairs: list[str], owner: str, defaults: dict[str, Any]) -> dict[str, Any]:
    """`FIELD=VALUE` pairs as typed overrides of `defaults` (the fields a name may set)."""
    overrides = {}
    for pair in pairs:
        field, sep, value = pair.partition("=")
        if not sep or field not in defaults:
            raise ValueError(f"bad {owner} option {pair!r} in {text!r}; write FIELD=VALUE with FIELD "
                             f"one of {', '.join(defaults)}")
        overrides[field] = _value(owner, field, value, defaults[field])
    return overrides


def a3_config(text: str) -> A3Config:
    """The `A3Config` of `a3`, `a3-paper`, `a3-released` or any of them with `:FIELD=VALUE` overrides.

    e.g. `a3:delta_scale=0.5:num_samples=16`, `a3-released:bonus_action=false`, `a3:num_steps=5`.
    Raises ValueError for other names, unknown fields, ill-typed or invalid values.
    """
    base, *pairs = text.split(":")
    if base not in PRESETS:
        raise ValueError(f"{text!r} is not an A³ strategy; valid: {', '.join(CHOICES[:4])}")
    defaults = A3Config()
    return PRESETS[base](**_options(text, pairs, "A3Config", {f: getattr(defaults, f) for f in OVERRIDABLE}))


def _fixed(text: str, h: int | None = None) -> tuple[int | None, int]:
    """`(horizon, num_steps)` of `fixed:L[:num_steps=N]` (horizon None for `fixed-grid[…]`);
    L is checked against the policy's H when `h` is given."""
    head, *rest = text.split(":")
    horizon = None
    if head == "fixed":
        value = rest.pop(0) if rest else ""
        if not value.isdigit() or (h is not None and not 1 <= int(value) <= h):
            raise ValueError(f"fixed horizon must be an integer in 1…{h or 'H'} (the policy's H), got {value!r}")
        horizon = int(value)
    num_steps = _options(text, rest, "Fixed", {"num_steps": FIXED_NUM_STEPS}).get("num_steps", FIXED_NUM_STEPS)
    if num_steps < 1:
        raise ValueError(f"Fixed: num_steps must be ≥ 1, got {num_steps} in {text!r}")
    return horizon, num_steps


def _ensemble(text: str) -> dict[str, Any]:
    """`{"m", "num_steps"}` of `ensemble[:m=M][:num_steps=N]`."""
    options = {**ENSEMBLE_DEFAULTS, **_options(text, text.split(":")[1:], "ensemble", ENSEMBLE_DEFAULTS)}
    if options["num_steps"] < 1:
        raise ValueError(f"ensemble: num_steps must be ≥ 1, got {options['num_steps']} in {text!r}")
    return options


def _bid(text: str, h: int | None = None) -> dict[str, Any]:
    """`{"weak", "samples", "horizon", "decay", "num_steps"}` of `bid:weak=NAME[:…]` (weak as written,
    `none` for no weak policy); horizon checked against the policy's H when `h` is given."""
    options = {**BID_DEFAULTS, **_options(text, text.split(":")[1:], "bid", BID_DEFAULTS)}
    if options["weak"].lower() == "none":
        options["weak"] = "none"
    if not options["weak"]:
        raise ValueError(f"{text!r}: BID needs a weak policy for its forward contrast; write "
                         "bid:weak=NAME (a bundled policy name or a policy directory, e.g. an early "
                         "checkpoint of the same training run), or bid:weak=none for BID without it")
    if not 1 <= options["horizon"] <= (h or options["horizon"]):
        raise ValueError(f"bid horizon must be an integer in 1…{h or 'H'} (the policy's H), "
                         f"got {options['horizon']} in {text!r}")
    if options["samples"] < 1 or options["num_steps"] < 1 or not 0 < options["decay"] <= 1:
        raise ValueError(f"{text!r}: bid needs samples ≥ 1, num_steps ≥ 1 and decay in (0, 1]")
    return options


def _autohorizon(text: str, h: int | None = None) -> dict[str, Any]:
    """`{"threshold", "step", "min_horizon", "max_horizon", "num_steps"}` of
    `autohorizon[:FIELD=VALUE…]` (max_horizon None for H); horizons checked against the policy's H
    when `h` is given."""
    options = {**AUTOHORIZON_DEFAULTS, **_options(text, text.split(":")[1:], "autohorizon", AUTOHORIZON_DEFAULTS)}
    low, high, steps = options["min_horizon"], options["max_horizon"], options["num_steps"]
    if steps < 1:
        raise ValueError(f"autohorizon: num_steps must be ≥ 1, got {steps} in {text!r}")
    if not 0 <= options["step"] < steps:
        raise ValueError(f"autohorizon: step must be in 0…{steps - 1} (an Euler step of num_steps={steps}), "
                         f"got {options['step']} in {text!r}")
    if not math.isfinite(options["threshold"]):
        raise ValueError(f"autohorizon: threshold must be a finite number, got {options['threshold']} in {text!r}")
    if not 1 <= low <= (h or low):
        raise ValueError(f"autohorizon: min_horizon must be in 1…{h or 'H'} (the policy's H), got {low} in {text!r}")
    if high is not None and not low <= high <= (h or high):
        raise ValueError(f"autohorizon: max_horizon must be in {low}…{h or 'H'} (min_horizon … the policy's H) "
                         f"or none, got {high} in {text!r}")
    return options


def _moh(text: str) -> dict[str, Any]:
    """`{"ratio", "min_horizon", "min_voters", "max_horizon", "gripper_dims", "num_steps"}` of
    `moh[:FIELD=VALUE…]`; the bounds that need the policy (H, its horizons) are checked by `MoH`."""
    options = {**MOH_DEFAULTS, **_options(text, text.split(":")[1:], "moh", MOH_DEFAULTS)}
    if not (math.isfinite(options["ratio"]) and options["ratio"] > 0):
        raise ValueError(f"moh: ratio must be a finite number > 0, got {options['ratio']} in {text!r}")
    _check_common("moh", text, options)
    if options["min_voters"] < 0:
        raise ValueError(f"moh: min_voters must be ≥ 0, got {options['min_voters']} in {text!r}")
    return options


def _adahorizon(text: str) -> dict[str, Any]:
    """`{"threshold", "replan_threshold", "min_horizon", "max_horizon", "gripper_dims", "num_steps"}`
    of `adahorizon[:FIELD=VALUE…]`; the bounds that need the policy (H, A) are checked by `AdaHorizon`."""
    options = {**ADAHORIZON_DEFAULTS, **_options(text, text.split(":")[1:], "adahorizon", ADAHORIZON_DEFAULTS)}
    low, high = options["threshold"], options["replan_threshold"]
    if not (math.isfinite(low) and math.isfinite(high) and 0 <= low <= high):
        raise ValueError(f"adahorizon: thresholds must be finite with 0 ≤ threshold ≤ replan_threshold, "
                         f"got {low} and {high} in {text!r}")
    _check_common("adahorizon", text, options)
    return options


def _check_common(owner: str, text: str, options: dict[str, Any]) -> None:
    """num_steps ≥ 1, min_horizon ≥ 1, max_horizon ≥ 1 or none, gripper_dims ≥ 0."""
    if options["num_steps"] < 1 or options["min_horizon"] < 1 or options["gripper_dims"] < 0 or (
            options["max_horizon"] is not None and options["max_horizon"] < 1):
        raise ValueError(f"{owner}: needs num_steps ≥ 1, min_horizon ≥ 1, max_horizon ≥ 1 (or none) and "
                         f"gripper_dims ≥ 0, got {text!r}")


def _rtc(text: str, h: int | None = None) -> dict[str, Any]:
    """`{"horizon", "inpainting", "max_guidance", "overlap", "num_steps"}` of `rtc:L[:FIELD=VALUE…]`; L is
    checked against the policy's H when `h` is given."""
    _, *rest = text.split(":")
    value = rest.pop(0) if rest else ""
    if not value.isdigit() or int(value) < 1 or (h is not None and int(value) > h):
        raise ValueError(f"rtc horizon must be an integer in 1…{h or 'H'} (the policy's H), got {value!r} "
                         f"in {text!r}; write rtc:L")
    options = {**RTC_DEFAULTS, **_options(text, rest, "rtc", RTC_DEFAULTS)}
    if options["inpainting"] not in INPAINTINGS:
        raise ValueError(f"rtc: inpainting must be one of {', '.join(INPAINTINGS)}, got "
                         f"{options['inpainting']!r} in {text!r}")
    if options["overlap"] not in OVERLAPS:
        raise ValueError(f"rtc: overlap must be one of {', '.join(OVERLAPS)}, got {options['overlap']!r} in {text!r}")
    if options["num_steps"] < 1 or not (math.isfinite(options["max_guidance"]) and options["max_guidance"] > 0):
        raise ValueError(f"{text!r}: rtc needs num_steps ≥ 1 and a finite max_guidance > 0")
    return {"horizon": int(value), **options}


@functools.lru_cache(maxsize=16)
def weak_policy(name: str) -> WeakPolicy:
    """The `WeakPolicy` of a bundled policy name or a policy directory, loaded once per name (so
    strategies parsed from the same name are equal, and share one copy of the parameters)."""
    from a3_jax import models

    policy, params = models.load(name)
    return WeakPolicy(policy, params, name)


def _kind(text: str) -> str:
    head = text.split(":")[0]
    if head in PRESETS:
        return "a3"
    if head in ("fixed", "fixed-grid"):
        return "fixed"
    if head in ("ensemble", "bid", "autohorizon", "moh", "adahorizon", "rtc"):
        return head
    raise ValueError(f"unknown strategy {text!r}; valid: {', '.join(CHOICES)}")


def parse(text: str, policy: FlowPolicy) -> Strategy:
    """The strategy value a name stands for, labelled with the name as written.

    `fixed-grid` is `Fixed(policy, None)`: the horizon comes from per-environment state, so one run
    covers l = 1 … H (`a3_jax.eval.evaluate` does it; by hand, use `grid_states`). Unknown names,
    horizons outside 1 … H, unknown or ill-typed options raise ValueError naming the valid choices,
    here, before anything compiles.
    """
    kind = _kind(text)
    if kind == "a3":
        config = a3_config(text)
        check_config(policy, config)  # fails here rather than at trace time
        return A3(policy, config, label=text)
    if kind == "ensemble":
        return TemporalEnsemble(policy, **_ensemble(text), label=text)
    if kind == "bid":
        options = _bid(text, policy.horizon)
        weak = options.pop("weak")
        return BID(policy, None if weak == "none" else weak_policy(weak), **options, label=text)
    if kind == "autohorizon":
        return AutoHorizon(policy, **_autohorizon(text, policy.horizon), label=text)
    if kind == "moh":
        return MoH(policy, **_moh(text), label=text)
    if kind == "adahorizon":
        return AdaHorizon(policy, **_adahorizon(text), label=text)
    if kind == "rtc":
        return RTC(policy, **_rtc(text, policy.horizon), label=text)
    horizon, num_steps = _fixed(text, policy.horizon)
    return Fixed(policy, horizon, num_steps, label=text)


def ablation_specs(policy: FlowPolicy) -> list[str]:
    """The paper's ablation (Table 3) as strategy names, `ABLATION` with the policy's
    `default_horizon` (the "Original" row, `fixed:L`); ValueError if the policy declares none."""
    default = getattr(policy, "default_horizon", None)
    if default is None:
        raise ValueError("the ablation's first row is the policy at its default horizon, and this "
                         "policy declares no default_horizon (see a3_jax.models.declare)")
    return [text.format(default=default) for text in ABLATION]


def expand(texts: list[str], policy: FlowPolicy) -> list[str]:
    """`texts` with each `ablation` replaced by `ablation_specs(policy)` (duplicates dropped)."""
    out = []
    for text in texts:
        out.extend(ablation_specs(policy) if text == "ablation" else [text])
    return list(dict.fromkeys(out))


def _overrides(params: dict[str, Any], defaults: dict[str, Any]) -> str:
    """`:FIELD=VALUE` for each parameter that differs from its default, in the order of `params`."""
    return "".join(f":{k}={_format(v)}" for k, v in params.items() if v != defaults[k])


def name(strategy: Strategy) -> str:
    """The canonical name of a strategy value: `fixed:L`, `fixed-grid`, `ensemble`, `bid:weak=NAME`,
    `autohorizon`, `moh`, `adahorizon`, `rtc:L`, or the A³ preset the config is fewest overrides away from (ties: `a3`, `a3-paper`,
    `a3-released`) and those overrides in field order, e.g. `a3:inpainting=guided`; each kind's
    parameters that differ from their defaults follow as `:FIELD=VALUE` (`:num_steps=N`, `:m=M`,
    `:horizon=L`…). The config's `action_scale` is not part of the name. A BID whose weak policy
    was given as params has `weak=custom`, a name that does not parse back."""
    if isinstance(strategy, Fixed):
        base = "fixed-grid" if strategy.horizon is None else f"fixed:{strategy.horizon}"
        return base + ("" if strategy.num_steps == FIXED_NUM_STEPS else f":num_steps={strategy.num_steps}")
    if isinstance(strategy, TemporalEnsemble):
        return "ensemble" + _overrides(strategy.params, ENSEMBLE_DEFAULTS)
    if isinstance(strategy, BID):
        return f"bid:weak={strategy.weak_name}" + _overrides(
            {k: v for k, v in strategy.params.items() if k != "weak"}, BID_DEFAULTS)
    if isinstance(strategy, AutoHorizon):
        return "autohorizon" + _overrides(strategy.params, AUTOHORIZON_DEFAULTS)
    if isinstance(strategy, MoH):
        return "moh" + _overrides(strategy.params, MOH_DEFAULTS)
    if isinstance(strategy, AdaHorizon):
        return "adahorizon" + _overrides(strategy.params, ADAHORIZON_DEFAULTS)
    if isinstance(strategy, RTC):
        return f"rtc:{strategy.horizon}" + _overrides(
            {k: v for k, v in strategy.params.items() if k != "horizon"}, RTC_DEFAULTS)
    if isinstance(strategy, A3):
        config = strategy.config
        best = None
        for preset, make in PRESETS.items():
            base = make()
            changed = [f for f in OVERRIDABLE if getattr(config, f) != getattr(base, f)]
            if best is None or len(changed) < len(best[1]):
                best = (preset, changed)
        preset, changed = best
        return preset + "".join(f":{f}={_format(getattr(config, f))}" for f in changed)
    raise TypeError(f"no strategy name for a {type(strategy).__name__}; give it a `name`")


def describe(text: str) -> dict[str, Any]:
    """What a results row records of the strategy named `text`, read from the name alone:
    `{"kind": "a3", "config": {non-default A3Config fields}}`, `{"kind": "fixed", "horizon": L or
    None, "num_steps": N}`, `{"kind": "ensemble", "m", "num_steps"}`, `{"kind": "bid", "weak",
    "samples", "horizon", "decay", "num_steps"}`, `{"kind": "autohorizon", "threshold", "step",
    "min_horizon", "max_horizon", "num_steps"}`, `{"kind": "moh", "ratio", "min_horizon", "min_voters",
    "max_horizon", "gripper_dims", "num_steps"}`, `{"kind": "adahorizon", "threshold",
    "replan_threshold", "min_horizon", "max_horizon", "gripper_dims", "num_steps"}`, `{"kind": "rtc",
    "horizon", "inpainting", "max_guidance", "num_steps"}`, or
    `{"kind": None}` for a name outside the grammar."""
    try:
        kind = _kind(text)
        if kind == "a3":
            return {"kind": "a3", "config": a3_config(text).non_defaults()}
        if kind == "ensemble":
            return {"kind": kind, **_ensemble(text)}
        if kind == "bid":
            return {"kind": kind, **_bid(text)}
        if kind == "autohorizon":
            return {"kind": kind, **_autohorizon(text)}
        if kind == "moh":
            return {"kind": kind, **_moh(text)}
        if kind == "adahorizon":
            return {"kind": kind, **_adahorizon(text)}
        if kind == "rtc":
            return {"kind": kind, **_rtc(text)}
        horizon, num_steps = _fixed(text)
        return {"kind": "fixed", "horizon": horizon, "num_steps": num_steps}
    except ValueError:
        return {"kind": None}
