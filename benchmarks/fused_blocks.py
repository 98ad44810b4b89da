"""The fused Pallas blocks (`ModelConfig.fused_blocks`) against the XLA blocks, on one card.

`check`: on random observations and chunks of the `large` preset with perturbed random weights (so
no adaLN-Zero gate hides a block), the batched velocity's max abs error against the float32 XLA
blocks, for the fused blocks and for the XLA blocks in the same computation dtype, at each batch
(1 chunk, K = 8, 2H queries) and H; and how many of `--decisions` A³ decisions of a bundled
policy (`--policy`) commit the same horizon through the fused blocks as through the XLA ones (same
keys, states drawn from its observation statistics).

`time`: the median of `--repeats` batched velocity calls (one Euler step of the decision's batch)
for the XLA straight-line blocks and the fused ones under each tile setting (`fused.MAX_BLOCK_ROWS`,
`fused.MIN_PROGRAMS`), bfloat16-stored weights, all in one process.

    python benchmarks/fused_blocks.py check --out OUT/fused_check.json
    python benchmarks/fused_blocks.py time --out OUT/fused_time.json
"""

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from a3_jax import A3Config, commit, models
from a3_jax.models import fused
from a3_jax.provenance import provenance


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


def median_ms(fn, args, repeats: int) -> float:
    for _ in range(3):
        jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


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
            truth = exact(obs, x, t)
            row = {"horizon": horizon, "batch": batch, "velocity_max_abs": float(jnp.max(jnp.abs(truth))),
                   "xla_error": float(jnp.max(jnp.abs(xla(obs, x, t) - truth))),
                   "fused_error": float(jnp.max(jnp.abs(kernels(obs, x, t) - truth)))}
            row["finite"] = bool(jnp.all(jnp.isfinite(kernels(obs, x, t))))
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


def run_time(args) -> dict:
    rows = []
    settings = [tuple(int(v) for v in s.split("x")) for s in args.tiles.split(",")]
    for horizon in [int(h) for h in args.horizons.split(",")]:
        policy, params = setup(args.preset, horizon, args.dtype)
        half = models.compute_params(policy, params)
        straight = models.with_compute(policy, unroll_depth=True)
        fast = models.with_compute(policy, fused_blocks=True)
        for batch in (1, 8, 2 * horizon):
            obs = models.make_obs(jax.random.normal(jax.random.key(0), (32,)))
            args_ = (obs, jax.random.normal(jax.random.key(1), (batch, horizon, 7)), jnp.float32(0.6))
            row = {"horizon": horizon, "batch": batch,
                   "xla_straight_ms": median_ms(batched_velocity(straight, half), args_, args.repeats)}
            for rows_cap, programs in settings:
                fused.MAX_BLOCK_ROWS, fused.MIN_PROGRAMS = rows_cap, programs
                row[f"fused_{rows_cap}x{programs}_ms"] = median_ms(batched_velocity(fast, half), args_, args.repeats)
            rows.append(row)
            print(json.dumps(row), flush=True)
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
    parser.add_argument("--tiles", default="64x128,32x128,16x128,64x64,64x256",
                        help="fused tile settings to time, MAX_BLOCK_ROWSxMIN_PROGRAMS each")
    parser.add_argument("--repeats", type=int, default=200)
    args = parser.parse_args()
    result = {"meta": provenance(preset=args.preset), "args": vars(args)}
    result.update(run_check(args) if args.command == "check" else run_time(args))
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
