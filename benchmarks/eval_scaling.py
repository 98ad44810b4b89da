"""Evaluation throughput on 1, 2, 4, … devices of one host: fixed total batch and fixed per-device batch.

For each device count n (a prefix of `jax.devices()`), A³ and fixed(H) run whole-episode sharded
rollouts (`a3_jax.eval.sharding.sharded_rollout` over a mesh of the first n devices), compiled first
and then timed on fresh episodes. Reported: episodes/s, env-steps/s, and the scaling efficiency
against the one-device run of the same call and mode, `episodes/s(n) / (n · episodes/s(1))`
(1.0 = linear). At a fixed total batch the same environments run on every device count, so the
script also checks that their per-episode results equal the fewer-device run's.

    python benchmarks/eval_scaling.py --total 32768 --per-device 8192 --out benchmarks/results/eval_scaling.json

On a CPU host, fake devices test the script: XLA_FLAGS=--xla_force_host_platform_device_count=4.
"""

import argparse
import json
import time
from pathlib import Path

import a3_jax
import jax
import numpy as np

from a3_jax import strategies
from a3_jax.eval.sharding import env_mesh, gather, sharded_rollout
from a3_jax.eval.tasks import load_task
from a3_jax.provenance import provenance


def timed(setup, strategy, num_envs, mesh):
    def once(seed):
        return gather(sharded_rollout(setup.env, strategy, setup.params, jax.random.key(seed), num_envs,
                                      mesh=mesh, observe=setup.observe))

    start = time.perf_counter()
    once(0)
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    out = once(1)
    return out, time.perf_counter() - start, compile_s


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="pick_place")
    parser.add_argument("--total", type=int, default=32768, help="fixed total batch")
    parser.add_argument("--per-device", type=int, default=8192, help="fixed per-device batch")
    parser.add_argument("--devices", default=None, help="device counts, default 1,2,4,8 up to what is there")
    parser.add_argument("--out", default="benchmarks/results/eval_scaling.json")
    args = parser.parse_args()
    setup = load_task(args.task)
    available = jax.device_count()
    counts = [int(c) for c in args.devices.split(",")] if args.devices else [c for c in (1, 2, 4, 8) if c <= available]
    rows, reference = [], {}
    for spec in ("a3", f"fixed:{setup.policy.horizon}"):
        strategy = strategies.parse(spec, setup.policy)
        base = {}
        for mode, size_of in (("fixed_total", lambda n: args.total), ("fixed_per_device", lambda n: args.per_device * n)):
            for n in counts:
                num_envs = size_of(n)
                out, wall, compile_s = timed(setup, strategy, num_envs, env_mesh(jax.devices()[:n]))
                steps = setup.env.episode_length * num_envs
                row = {"strategy": spec, "mode": mode, "devices": n, "num_envs": num_envs, "wall_s": wall,
                       "compile_s": compile_s, "episodes_per_s": num_envs / wall, "env_steps_per_s": steps / wall,
                       "success_rate": float(np.mean(out.stats.success))}
                base.setdefault(mode, row["episodes_per_s"])
                row["efficiency"] = row["episodes_per_s"] / (n * base[mode])
                key = (spec, num_envs)
                if key in reference:  # same envs on another device count: results must agree
                    row["equal_to_fewer_devices"] = all(
                        np.array_equal(a, b) for a, b in zip(reference[key], out.stats))
                reference.setdefault(key, out.stats)
                rows.append(row)
                print(json.dumps(row), flush=True)
    out_path = Path(args.out)
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps({"meta": provenance(task=args.task, devices=available), "rows": rows}, indent=1))
    print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
