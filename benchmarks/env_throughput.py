"""Env control steps per second, batched MJX on the current device vs plain CPU MuJoCo.

    python benchmarks/env_throughput.py --out benchmarks/results/env_throughput.json \
        [--tasks pick_place ...] [--batch-sizes 1 2 4 ... 32768] [--steps 20]

For every task and batch size: `jit(scan(vmap(step)))` over --steps control steps, warm-up, then the
median of --repeats timed calls (`a3_jax.envs.throughput`). A task's batch sizes are compiled ahead
of time in parallel threads (--compile-workers), then timed one after another with the device to
themselves, so compiling never overlaps a timed call. In the same run, plain
MuJoCo (`mujoco.mj_step` in a Python loop, same scene and substeps) on one environment. The results
file is rewritten after every measurement, so a run cut short keeps what it measured; with --merge
the tasks measured are added to (or replace those in) an existing file of the same device (a file
of another device is replaced), so a long sweep can be split into several commands.
"""

import argparse
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor

import a3_jax

from a3_jax import envs
from a3_jax.envs import throughput
from a3_jax.provenance import provenance


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", default="benchmarks/results/env_throughput.json")
    parser.add_argument("--tasks", nargs="+", default=list(envs.nominal_names()), choices=envs.names(), metavar="TASK",
                        help="default: the nominal tasks (a dynamic variant steps the same physics)")
    parser.add_argument("--batch-sizes", nargs="+", type=int, default=None,
                        help="default: powers of 2 up to 32768 on an accelerator, up to 256 on CPU")
    parser.add_argument("--steps", type=int, default=20, help="control steps per timed call")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--cpu-steps", type=int, default=500, help="control steps of the CPU MuJoCo loop (0: skip)")
    parser.add_argument("--merge", action="store_true", help="add to an existing --out of the same device")
    parser.add_argument("--compile-workers", type=int, default=os.cpu_count(),
                        help="threads compiling a task's batch sizes (default: one per CPU core)")
    args = parser.parse_args()

    meta = provenance(steps=args.steps, repeats=args.repeats)
    sizes = args.batch_sizes or throughput.batch_sizes_up_to(256 if meta["platform"] == "cpu" else 32768)
    results = {"meta": meta, "mjx": {}, "cpu_mujoco": {}, "best": {}}
    if args.merge and os.path.exists(args.out):
        with open(args.out) as f:
            old = json.load(f)
        measured_on = old.get("meta", {}).get("device")
        if measured_on == meta["device"]:
            for part in ("mjx", "cpu_mujoco", "best"):
                results[part] = old.get(part, {})
        else:
            print(f"--merge: {args.out} was measured on {measured_on!r}, not "
                  f"{meta['device']!r}; starting a new file")

    def write():
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(results, f, indent=1)

    for name in args.tasks:
        env = envs.make(name)
        results["mjx"].setdefault(name, [])
        if args.cpu_steps:
            cpu = throughput.cpu_mujoco_throughput(env, args.cpu_steps)
            results["cpu_mujoco"][name] = cpu
            print(f"{name:12s} CPU MuJoCo        {cpu['steps_per_s']:12.0f} steps/s", flush=True)
        start = time.perf_counter()
        with ThreadPoolExecutor(max(1, args.compile_workers)) as pool:
            compiled = list(pool.map(lambda b: throughput.compile_mjx_rollout(env, b, args.steps), sizes))
        print(f"{name:12s} compiled {len(sizes)} batch sizes in {time.perf_counter() - start:.0f} s", flush=True)
        for rollout in compiled:
            batch = rollout.batch_size
            r = throughput.time_mjx_rollout(rollout, args.repeats)
            kept = [old for old in results["mjx"][name] if old["batch_size"] != batch]
            results["mjx"][name] = sorted(kept + [r], key=lambda x: x["batch_size"])
            best = max(results["mjx"][name], key=lambda x: x["steps_per_s"])
            results["best"][name] = {"batch_size": best["batch_size"], "steps_per_s": best["steps_per_s"],
                                     "physics_steps_per_s": best["physics_steps_per_s"]}
            print(f"{name:12s} MJX batch {batch:6d}  {r['steps_per_s']:12.0f} steps/s  "
                  f"(compile {r['compile_s']:.1f} s, median {r['median_s'] * 1e3:.2f} ms)", flush=True)
            write()
        write()


if __name__ == "__main__":
    main()
