"""Latency of `a3_jax.commit` against one plain chunk sample with the same policy.

For each (H, K): the median wall time of (a) one plain sample (encode + `num_steps` Euler steps at
batch 1, the fixed-horizon baseline's call), (b) the K-sample stage alone, (c) the whole A³
decision, and (d) the clustering stage alone on states of the same shape. Verification is then
roughly (c) − (b) − (d). The policy is the reference transformer action expert with random weights
(`--preset large` is a realistic action-expert size), or a bundled policy with its trained weights
and its own H (`--policy pick_place`, `a3 demo`'s default; `--dtype bfloat16` computes in bf16
from the same weights). Results go to a JSON file with the device.

    python benchmarks/commit_latency.py --out benchmarks/results/commit_latency.json
    python benchmarks/commit_latency.py --policy pick_place --samples 8 --repeats 100 --unroll 0,1
    python benchmarks/commit_latency.py --policy pick_place --samples 8 --repeats 100 --devices 1,2

`--devices 1,2` times each decision unsplit and split over two host devices (`A3Config.devices`,
`a3_jax.spread`), the CPU's way to put a second core on one decision.
"""

import argparse
import itertools
import json
import time
from pathlib import Path

import a3_jax
import jax
import jax.numpy as jnp
import numpy as np

from a3_jax import A3Config, cluster, commit, models, normalization, spread
from a3_jax.models import cost
from a3_jax.sample import sample_chunks
from a3_jax.provenance import provenance


def median_time(fn, args_for, repeats: int) -> float:
    """Median seconds of `fn(*args_for(i))` after two warm-up calls; each call is synced."""
    for i in range(2):
        jax.block_until_ready(fn(*args_for(i)))
    times = []
    for i in range(repeats):
        args = args_for(i + 2)
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def bundled(name: str, dtype: str | None) -> tuple:
    """(policy, params, ModelConfig) of the bundled policy `name`, computing in `dtype` if given."""
    policy, params = models.load(name)
    if dtype is not None:
        policy = models.with_compute(policy, dtype=dtype)
    return policy, params, policy.module.config


def random_weights(preset: str, horizon: int, action_dim: int = 7, obs_dim: int = 32) -> tuple:
    """(policy, params, ModelConfig) of the reference action expert `preset` with random weights."""
    config = models.preset(preset, horizon=horizon, action_dim=action_dim, obs_dim=obs_dim, num_tasks=1)
    return models.make_policy(config), models.init_params(config, jax.random.key(0)), config


def matmul_gflops(m: int, k: int, n: int, repeats: int) -> float:
    """This device's float32 matrix rate (GFLOP/s) on an (m, k) @ (k, n) product, median of `repeats`."""
    a, b = jnp.ones((m, k), jnp.float32), jnp.ones((k, n), jnp.float32)
    return 2 * m * k * n / median_time(jax.jit(jnp.matmul), lambda i: (a, b), repeats) / 1e9


def measure(policy, params, config, k: int, num_steps: int, verify_steps: int, repeats: int,
            unroll: bool, devices: int = 1) -> dict:
    horizon, action_dim, obs_dim = config.horizon, config.action_dim, config.obs_dim
    a3 = A3Config(num_samples=k, num_steps=num_steps, verify_steps=verify_steps, unroll=unroll,
                  devices=devices)
    keys = jax.random.split(jax.random.key(1), repeats + 2)
    obs = [models.make_obs(jax.random.normal(kk, (obs_dim,))) for kk in keys]

    decide = jax.jit(lambda o, kk: commit(params, o, kk, policy=policy, config=a3))

    def samples(o, kk, count):
        split = devices if count > 1 else 1

        def draw(o, kk):
            ctx = policy.encode(params, o)
            return sample_chunks(lambda x, t: policy.velocity(params, ctx, x, t), kk, count, horizon,
                                 action_dim, num_steps, unroll, split)

        return (draw if split == 1 else spread.over_devices(draw, split))(o, kk)

    # The fixed-horizon baseline's call (`strategies.Fixed.plan`): stage 1 with K = 1, denormalised.
    plain = jax.jit(lambda o, kk: normalization(policy, params).denormalize(samples(o, kk, 1)[0]))
    k_samples = jax.jit(lambda o, kk: samples(o, kk, k))

    states = [jax.random.normal(kk, (k, horizon, action_dim - 1)) for kk in keys]
    consensus = jax.jit(lambda s: cluster.mode_consensus(s, window=a3.window, threshold=a3.cluster_threshold,
                                                         temperature=a3.temperature))
    t_plain = median_time(plain, lambda i: (obs[i], keys[i]), repeats)
    t_k = median_time(k_samples, lambda i: (obs[i], keys[i]), repeats)
    t_commit = median_time(decide, lambda i: (obs[i], keys[i]), repeats)
    t_cluster = median_time(consensus, lambda i: (states[i],), repeats)
    # The compute floor: the decision's FLOPs (the architecture's count; XLA's cost analysis counts a
    # loop body once) at the best float32 rate measured here, a large product's and one the shape of a
    # verification step's MLP (2H chunks of H tokens).
    flops = a3.nfe(horizon) * cost.chunk_cost(config)["chunk_flops"]
    rates = {"1024": matmul_gflops(1024, 1024, 1024, repeats),
             "verify_mlp": matmul_gflops(2 * horizon * horizon, config.width, config.mlp_ratio * config.width, repeats)}
    return {
        "dtype": config.dtype, "unroll": unroll, "devices": devices, "horizon": horizon, "num_samples": k, "num_steps": num_steps,
        "verify_steps": verify_steps, "repeats": repeats, "parameters": models.num_parameters(params),
        "plain_ms": 1e3 * t_plain, "k_samples_ms": 1e3 * t_k, "commit_ms": 1e3 * t_commit,
        "cluster_ms": 1e3 * t_cluster,
        "verify_ms_estimate": 1e3 * max(0.0, t_commit - t_k - t_cluster),
        "ratio": t_commit / t_plain,
        "launch_bound_floor": (num_steps + verify_steps) / num_steps,
        "decision_gflop": flops / 1e9, "matmul_gflops": rates,
        "compute_floor_ms": flops / max(rates.values()) / 1e6,
    }


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="benchmarks/results/commit_latency.json")
    parser.add_argument("--preset", default=None, help="model preset (default: large on GPU, small on CPU)")
    parser.add_argument("--policy", default=None,
                        help="a bundled policy (or policy directory) instead: its weights and its own H")
    parser.add_argument("--dtype", default=None, help="with --policy: computation dtype (default: the policy's)")
    parser.add_argument("--horizons", default="5,10,20", help="chunk lengths H (not with --policy)")
    parser.add_argument("--samples", default="4,8,16")
    parser.add_argument("--num-steps", type=int, default=10)
    parser.add_argument("--verify-steps", type=int, default=5)
    parser.add_argument("--repeats", type=int, default=30)
    parser.add_argument("--unroll", default="0,1", help="loop variants to time: 0 = lax.scan loop, 1 = unrolled")
    parser.add_argument("--devices", default="1",
                        help="A3Config.devices values to time (a3_jax.spread); on a CPU the process gets "
                             "as many host devices as the largest")
    args = parser.parse_args()
    device_counts = [int(d) for d in args.devices.split(",")]
    if max(device_counts) > 1:  # host devices for a3_jax.spread (before JAX starts; the CPU's only)
        jax.config.update("jax_num_cpu_devices", max(device_counts))
    device = jax.devices()[0]
    preset = args.preset or ("small" if device.platform == "cpu" else "large")
    if args.policy:
        loaded = [bundled(args.policy, args.dtype)]
    else:
        loaded = [random_weights(preset, h) for h in map(int, args.horizons.split(","))]
    rows = []
    for unroll, devices in itertools.product((bool(int(u)) for u in args.unroll.split(",")), device_counts):
        for policy, params, config in loaded:
            h = config.horizon
            for k in map(int, args.samples.split(",")):
                row = measure(policy, params, config, k, args.num_steps, args.verify_steps, args.repeats,
                              unroll, devices)
                row["model"] = args.policy or preset
                rows.append(row)
                print(f"unroll={int(unroll)} devices={devices} H={h:>2} K={k:>2}: plain {row['plain_ms']:7.2f} ms  "
                      f"K-sample {row['k_samples_ms']:7.2f}  cluster {row['cluster_ms']:6.2f}  "
                      f"commit {row['commit_ms']:7.2f}  ratio {row['ratio']:.2f}  ({row['decision_gflop']:.2f} "
                      f"GFLOP: floor {row['compute_floor_ms']:.1f} ms)", flush=True)
    meta = provenance(preset=args.policy or preset)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
