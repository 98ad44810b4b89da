"""Host-loop throughput on MetaWorld: env-steps/s and decisions/s at 1, 2, 4, … worker processes.

Runs in the MetaWorld environment (docs/metaworld.md). For each worker count, N environments of one
task: the simulator alone (random actions, every environment stepped `--steps` times), then the
host-loop runner with the bundled MT10 policy for each strategy (`fixed:3`, the default horizon, and
`a3`), each run twice with the same episodes and the second one timed, so compilation is left out
(`HostRun.timing.compiles` of the timed run is recorded: 0 when nothing compiled). Episodes are cut
at `--steps` control steps and do not end on success, so every run simulates the same N × steps.

    python benchmarks/metaworld_throughput.py --workers 1,2 --envs 32 --steps 100 --out benchmarks/results/metaworld/throughput.json
"""

import argparse
import json
import os
import time
from pathlib import Path

import jax
import numpy as np

from a3_jax import models
from a3_jax.eval.host import run_host
from a3_jax.metaworld import MetaWorldVectorEnv
from a3_jax.eval.metaworld import DEFAULT_POLICY, policy_task_id, strategy_values, task_observe
from a3_jax.provenance import provenance


def simulator_rate(env: MetaWorldVectorEnv, steps: int, seed: int) -> float:
    """Env-steps per second of `env` alone under uniform random actions (after one warm-up step)."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    env.step(rng.uniform(-1, 1, (env.num_envs, 4)))
    start = time.perf_counter()
    for _ in range(steps - 1):
        env.step(rng.uniform(-1, 1, (env.num_envs, 4)))
    return env.num_envs * (steps - 1) / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="push-v3")
    parser.add_argument("--policy", default=DEFAULT_POLICY, help="bundled policy name or directory")
    parser.add_argument("--workers", default=None, help="comma-separated (default 1, 2, 4, … up to the cores)")
    parser.add_argument("--envs", type=int, default=32)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--strategies", default="fixed:3,a3")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--out", default="benchmarks/results/metaworld/throughput.json")
    args = parser.parse_args()
    cores = os.cpu_count() or 1
    counts = ([int(w) for w in args.workers.split(",")] if args.workers
              else [1 << i for i in range(cores.bit_length()) if 1 << i <= cores])
    policy, params = models.load(args.policy)
    task_id = policy_task_id(args.policy, args.task)
    values = strategy_values(args.strategies.split(","), policy)
    rows = []
    for workers in counts:
        with MetaWorldVectorEnv([args.task], np.zeros(args.envs, np.int64), num_workers=workers,
                                seed=args.seed, max_episode_steps=args.steps) as env:
            row = {"workers": workers, "envs": args.envs, "steps": args.steps,
                   "simulator_env_steps_per_s": simulator_rate(env, args.steps, args.seed)}
            for value in values:
                for _ in range(2):  # the second run is timed: its plans are compiled already
                    run = run_host(env, value, params, jax.random.key(args.seed), args.steps, seed=args.seed,
                                   task_ids=np.full(args.envs, task_id), observe=task_observe)
                t = run.timing
                row[value.name] = {"env_steps_per_s": run.env_steps_per_s, "decisions_per_s": run.decisions_per_s,
                                   "wall_s": t.wall_s, "simulator_s": t.simulator_s, "policy_s": t.policy_s,
                                   "compiles": t.compiles, "mean_horizon": float(run.stats.horizon_sum.sum()
                                                                                / max(run.stats.decisions.sum(), 1))}
            rows.append(row)
            print(json.dumps(row), flush=True)
    meta = provenance(task=args.task, policy=args.policy, load_average=os.getloadavg())
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    lines = [f"# MetaWorld host-loop throughput ({args.task}, {args.envs} environments, {args.steps} steps)", "",
             f"Machine: {meta['processor']}, {meta['cpu_count']} cores; policy on {meta['device']} "
             f"({meta['platform']}); load average at the end {meta['load_average'][0]:.1f}. "
             "Env-steps/s of wall time; decisions/s of policy time; compilation excluded. "
             "Produced by `python benchmarks/metaworld_throughput.py`.", "",
             "| workers | simulator alone, env-steps/s | " + " | ".join(
                 f"{v.name}: env-steps/s, decisions/s, simulator share" for v in values) + " |",
             "| --- | --- | " + " | ".join("---" for _ in values) + " |"]
    for row in rows:
        cells = [f"{row[v.name]['env_steps_per_s']:.0f}, {row[v.name]['decisions_per_s']:.0f}, "
                 f"{row[v.name]['simulator_s'] / row[v.name]['wall_s']:.0%}" for v in values]
        lines.append(f"| {row['workers']} | {row['simulator_env_steps_per_s']:.0f} | " + " | ".join(cells) + " |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
