"""Environment steps per second with the policy in the loop, and the harness's compute waste.

For each strategy (fixed:1, fixed:H, a3 by default) and batch size N: one whole-episode rollout of
N environments of the task with its bundled policy. All rollouts are compiled ahead of time in
parallel threads, then each is timed on one run, one at a time.
The results file is rewritten after every row. Reported: simulated env-steps/s (N·T per wall
second), executed env-steps/s (steps of still-running episodes), decisions/s, and the waste ratio `spent/needed` of policy lanes
(the harness serves decisions in batches of `capacity`; 1.0 = no padding).

    python benchmarks/eval_throughput.py --batch-sizes 1024,8192,32768 --out benchmarks/results/eval_throughput.json
"""

import argparse
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import a3_jax
import jax
import numpy as np

from a3_jax import strategies
from a3_jax.eval.rollout import compiled_rollout, initial_states
from a3_jax.eval.tasks import load_task
from a3_jax.provenance import provenance


def compile_rollout(setup, spec: str, num_envs: int, capacity: int | None):
    """(spec, N, compiled rollout, strategy state, compile seconds); runs nothing on the device."""
    strategy = strategies.parse(spec, setup.policy)
    ids = np.arange(num_envs, dtype=np.int32)
    state = initial_states(strategy, num_envs)
    start = time.perf_counter()
    run = compiled_rollout(setup.env, strategy, num_envs, capacity, setup.observe).lower(
        setup.params, jax.random.key(0), ids, ids, state).compile()
    return spec, num_envs, run, state, time.perf_counter() - start


def measure(setup, compiled, capacity: int | None) -> dict:
    """Times one run of a compiled rollout (compiling and autotuning happened ahead of time; the run
    includes only first-execution kernel loading and allocation, milliseconds against seconds)."""
    spec, num_envs, run, state, compile_s = compiled
    ids = np.arange(num_envs, dtype=np.int32)
    start = time.perf_counter()
    out = jax.block_until_ready(run(setup.params, jax.random.key(1), ids, ids, state))
    wall = time.perf_counter() - start
    steps = setup.env.episode_length
    executed = int(np.sum(out.stats.steps))
    decisions = int(np.sum(out.stats.decisions))
    return {"strategy": spec, "num_envs": num_envs, "capacity": capacity, "episode_steps": steps,
            "compile_s": compile_s, "wall_s": wall,
            "sim_steps_per_s": num_envs * steps / wall, "executed_steps_per_s": executed / wall,
            "decisions_per_s": decisions / wall, "success_rate": float(np.mean(out.stats.success)),
            "mean_horizon": float(np.sum(out.stats.horizon_sum)) / max(decisions, 1),
            "spent": int(out.spent), "needed": int(out.needed),
            "waste": int(out.spent) / max(int(out.needed), 1)}


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="pick_place")
    parser.add_argument("--strategies", default=None, help="default: fixed:1,fixed:H,a3")
    parser.add_argument("--batch-sizes", default=None, help="default: 1024,8192,32768 (GPU) or 16,64 (CPU)")
    parser.add_argument("--capacity", type=int, default=None, help="decisions per policy batch (default: N/32)")
    parser.add_argument("--out", default="benchmarks/results/eval_throughput.json")
    parser.add_argument("--compile-workers", type=int, default=os.cpu_count(),
                        help="threads compiling the rollouts ahead of timing (default: one per CPU core)")
    parser.add_argument("--merge", action="store_true",
                        help="keep the rows of an existing --out measured on the same device and task "
                             "(a row of the same strategy and N is replaced), so a sweep can span calls")
    args = parser.parse_args()
    setup = load_task(args.task)
    on_cpu = jax.devices()[0].platform == "cpu"
    sizes = [int(b) for b in (args.batch_sizes or ("16,64" if on_cpu else "1024,8192,32768")).split(",")]
    specs = (args.strategies or f"fixed:1,fixed:{setup.policy.horizon},a3").split(",")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    configs = [(spec, n) for n in sizes for spec in specs]  # size-major: a run cut short keeps the small sizes
    start = time.perf_counter()
    with ThreadPoolExecutor(max(1, args.compile_workers)) as pool:
        compiled = list(pool.map(lambda c: compile_rollout(setup, *c, args.capacity), configs))
    print(f"compiled {len(configs)} rollouts in {time.perf_counter() - start:.0f} s", flush=True)
    info = provenance(task=args.task, policy=setup.policy_name)
    kept = []
    if args.merge and out.exists():
        old = json.loads(out.read_text())
        if (old["meta"]["device"], old["meta"]["task"]) == (info["device"], info["task"]):
            remeasured = set(configs)
            kept = [r for r in old["rows"] if (r["strategy"], r["num_envs"]) not in remeasured]
        else:
            print(f"--merge: {out} holds {old['meta']['task']} on {old['meta']['device']}; starting a new file")
    rows = []
    for c in compiled:  # timed one at a time, nothing compiling; the file is rewritten after every row
        row = measure(setup, c, args.capacity)
        rows.append(row)
        print(f"{row['strategy']:>9} N={row['num_envs']:>6}: {row['sim_steps_per_s']:>12,.0f} env-steps/s "
              f"({row['executed_steps_per_s']:>12,.0f} executed), {row['decisions_per_s']:>10,.0f} "
              f"decisions/s, waste {row['waste']:.3f}, compile {row['compile_s']:.0f} s", flush=True)
        merged = sorted(kept + rows, key=lambda r: (r["num_envs"], specs.index(r["strategy"])
                                                    if r["strategy"] in specs else len(specs)))
        out.write_text(json.dumps({"meta": info, "rows": merged}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
