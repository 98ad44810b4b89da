"""The fused Pallas blocks (`ModelConfig.fused_blocks`) against the XLA blocks, on one card.

`check`: on random observations and chunks of the `large` preset with perturbed random weights (so
no adaLN-Zero gate hides a block), the batched velocity's max abs error against the float32 XLA
blocks, for the fused blocks and for the XLA blocks in the same computation dtype, at each batch
(1 chunk, K = 8, 2H queries) and H; and how many of `--decisions` A³ decisions of a bundled
policy (`--policy`) commit the same horizon through the fused blocks as through the XLA ones (same
keys, states drawn from its observation statistics).

`time`: the median of `--repeats` jitted `commit`s (K = 8) and plain samples with the XLA
straight-line blocks and with the fused ones under each of `--settings` (`a3_jax.models.fused`'s
constants: straight-line chunk loops, a separate normalisation kernel, warps, tiles) at the first
H, and the fastest setting at the others; bfloat16-stored weights, all in one process.

    python benchmarks/fused_blocks.py check --out OUT/fused_check.json
    python benchmarks/fused_blocks.py time --out OUT/fused_time.json
"""

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp

from a3_jax import commit, models
from a3_jax.models import fused
from a3_jax.provenance import provenance
from a3_jax.sample import sample_chunks


def setup(preset: str, horizon: int, dtype: str, perturb: float = 0.02):
    """A policy of `preset` with every weight perturbed by `perturb`·N(0, 1) and its params."""
    config = models.preset(preset, horizon=horizon, action_dim=7, obs_dim=32, num_tasks=1, dtype=dtype)
    fresh = models.init_params(config, jax.random.key(0))
    leaves, tree = jax.tree.flatten(fresh.variables["params"])
    keys = jax.random.split(jax.random.key(1), len(leaves))
    noisy = [w + perturb * jax.random.normal(k, w.shape) for w, k in zip(leaves, keys)]
    return models.make_policy(config), models.with_weights(fresh, jax.tree.unflatten(tree, noisy))


def batched_velocity(policy, params):
    @jax.jit
    def run(obs, x, t):
        ctx = policy.encode(params, obs)
        return jax.vmap(lambda chunk: policy.velocity(params, ctx, chunk, t))(x)
    return run


def run_check(args) -> dict:
    rows = []
    for horizon in [int(h) for h in args.horizons.split(",")]:
        exact_policy, params = setup(args.preset, horizon, "float32")
        policy, _ = setup(args.preset, horizon, args.dtype)
        half = models.compute_params(policy, params)
        fast = models.with_compute(policy, fused_blocks=True)
        exact, xla, kernels = (batched_velocity(p, w) for p, w in
                               ((exact_policy, params), (policy, half), (fast, half)))
        for batch in (1, 8, 2 * horizon):
            keys = jax.random.split(jax.random.key(horizon * 1000 + batch), 2)
            obs = models.make_obs(jax.random.normal(keys[0], (32,)))
            x = jax.random.normal(keys[1], (batch, horizon, 7))
            t = jnp.float32(0.6)
            truth, fast = exact(obs, x, t), kernels(obs, x, t)
            row = {"horizon": horizon, "batch": batch, "velocity_max_abs": float(jnp.max(jnp.abs(truth))),
                   "xla_error": float(jnp.max(jnp.abs(xla(obs, x, t) - truth))),
                   "fused_error": float(jnp.max(jnp.abs(fast - truth))), "finite": bool(jnp.all(jnp.isfinite(fast)))}
            rows.append(row)
            print(json.dumps(row), flush=True)
    rows.append(decisions(args.policy, args.decisions))
    return {"rows": rows}


def decisions(name: str, count: int) -> dict:
    """How many of `count` A³ decisions of the bundled policy `name` (its own calibration, states
    drawn from its observation statistics) commit the same horizon, and how far apart the actions
    are, with the fused blocks as with the XLA ones (same keys)."""
    policy, params = models.load(name)
    fast = models.with_compute(policy, fused_blocks=True)
    stats = params.variables["obs_stats"]
    decide = {label: jax.jit(lambda o, k, p=p: commit(params, o, k, policy=p)) for label, p in
              (("xla", policy), ("fused", fast))}
    same, gap, horizons = 0, 0.0, []
    for i in range(count):
        key = jax.random.key(10_000 + i)
        state = stats["mean"][0] + stats["std"][0] * jax.random.normal(jax.random.fold_in(key, 1),
                                                                        stats["mean"].shape[1:])
        obs = models.make_obs(state)
        a, b = decide["xla"](obs, key), decide["fused"](obs, key)
        same += int(a.horizon) == int(b.horizon)
        gap = max(gap, float(jnp.max(jnp.abs(a.actions - b.actions))))
        horizons.append(int(a.horizon))
    print(f"{name}: {same}/{count} decisions commit the same horizon (XLA horizons "
          f"{sorted(set(horizons))}), actions apart by at most {gap:.2e}", flush=True)
    return {"policy": name, "decisions": count, "same_horizon": same, "max_action_gap": gap,
            "xla_horizons": horizons}


KNOBS = {"unroll": "UNROLL", "split": "SPLIT_NORM", "warps": "NUM_WARPS", "rows": "MAX_BLOCK_ROWS",
         "programs": "MIN_PROGRAMS"}
"""`--settings` keys → `a3_jax.models.fused` module constants (read when a program is traced)."""


def apply_setting(setting: str) -> None:
    """Sets the constants a setting `KEY=VALUE:…` names (values ints; 0/1 for the switches)."""
    for item in setting.split(":"):
        name, _, value = item.partition("=")
        if name not in KNOBS or not value.isdigit():
            raise ValueError(f"setting {item!r}: expected KEY=INT with KEY one of {', '.join(KNOBS)}")
        setattr(fused, KNOBS[name], type(getattr(fused, KNOBS[name]))(int(value)))


def decision_ms(policy, params, horizon: int, repeats: int) -> dict:
    """Median ms of one jitted `commit` (K = 8) and one plain sample, their first calls' seconds
    (compile included) and, on a GPU, the decision's kernel profile (`perf.kernel_profile`)."""
    keys = jax.random.split(jax.random.key(1), repeats + 3)
    observations = [models.make_obs(jax.random.normal(k, (32,))) for k in keys]
    ctx_velocity = lambda o: (lambda x, t, c=policy.encode(params, o): policy.velocity(params, c, x, t))  # noqa: E731
    programs = {"commit": jax.jit(lambda o, k: commit(params, o, k, policy=policy).actions),
                "plain": jax.jit(lambda o, k: sample_chunks(ctx_velocity(o), k, 1, horizon, 7, 10))}
    import perf  # benchmarks/perf.py, beside this script (its directory is on the path)
    args_for = lambda i: (observations[i], keys[i])  # noqa: E731
    row = {}
    for name, fn in programs.items():
        start = time.perf_counter()
        jax.block_until_ready(fn(*args_for(0)))
        row[f"{name}_first_call_s"] = time.perf_counter() - start
        row[f"{name}_ms"] = perf.median_ms(fn, args_for, repeats)
    if jax.default_backend() == "gpu":
        found = perf.kernel_profile(programs["commit"], args_for)
        row.update({f"commit_{key}": value for key, value in (found or {}).items()})
    return row


def run_time(args, write) -> dict:
    """At the first H: the XLA straight-line blocks and each fused setting; at the others, the XLA
    blocks and the fastest setting. Every row is written as it is measured."""
    rows = []
    settings = args.settings.split(",")
    defaults = {name: int(getattr(fused, constant)) for name, constant in KNOBS.items()}
    for index, horizon in enumerate(int(h) for h in args.horizons.split(",")):
        policy, params = setup(args.preset, horizon, args.dtype)
        half = models.compute_params(policy, params)
        rows.append({"horizon": horizon, "blocks": "xla_straight",
                     **decision_ms(models.with_compute(policy, unroll_depth=True), half, horizon, args.repeats)})
        print(json.dumps(rows[-1]), flush=True)
        write(rows)
        if index:
            first = [r for r in rows if r["horizon"] == rows[0]["horizon"] and r["blocks"] != "xla_straight"]
            settings = [min(first, key=lambda r: r["commit_ms"])["blocks"]]
        for setting in settings:
            apply_setting(":".join(f"{k}={v}" for k, v in defaults.items()))
            apply_setting(setting)
            jax.clear_caches()  # `commit` is jitted with the policy static: retrace under this setting
            try:
                row = {"horizon": horizon, "blocks": setting,
                       **decision_ms(models.with_compute(policy, fused_blocks=True), half, horizon, args.repeats)}
            except Exception as error:  # a setting Triton cannot build: recorded, the others go on
                row = {"horizon": horizon, "blocks": setting, "error": f"{type(error).__name__}: {error}"[:400]}
            rows.append(row)
            print(json.dumps(row), flush=True)
            write(rows)
    return {"rows": rows}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("command", choices=("check", "time"))
    parser.add_argument("--out", required=True)
    parser.add_argument("--preset", default="large")
    parser.add_argument("--dtype", default="bfloat16")
    parser.add_argument("--horizons", default="10,50")
    parser.add_argument("--policy", default="push", help="check: the bundled policy whose decisions are compared")
    parser.add_argument("--decisions", type=int, default=200)
    parser.add_argument("--settings", default="unroll=0,unroll=1,unroll=0:split=1,unroll=1:split=1,"
                        "unroll=1:rows=16,unroll=1:warps=8",
                        help="time: the fused settings to time at the first H, KEY=VALUE:… each (keys: "
                             + ", ".join(KNOBS) + "); the others take the fastest")
    parser.add_argument("--repeats", type=int, default=100)
    args = parser.parse_args()
    result = {"meta": provenance(preset=args.preset), "args": vars(args)}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)

    def write(rows):
        out.write_text(json.dumps({**result, "rows": rows}, indent=1))

    result.update(run_check(args) if args.command == "check" else run_time(args, write))
    out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
