"""Environment steps per second with the policy in the loop, and the harness's compute waste.

For each strategy (fixed:1, fixed:H, a3 by default) and batch size N: one whole-episode rollout of
N environments of the task with its bundled policy. All rollouts are compiled ahead of time in
parallel threads, then each is timed on one run, one at a time (`a3_jax.eval.throughput.
batch_throughput`). The results file is rewritten after every row. Reported: simulated env-steps/s
(N·T per wall second), executed env-steps/s (steps of still-running episodes), decisions/s, the
waste ratio `spent/needed` of policy lanes (the harness serves decisions in batches of `capacity`;
1.0 = no padding) and the rollout's peak device memory (XLA's buffer assignment), per 1000 envs.

    python benchmarks/eval_throughput.py --batch-sizes 1024,8192,32768 --out benchmarks/results/eval_throughput.json
"""

import argparse
import json
import os
from pathlib import Path

from tqdm.auto import tqdm

import a3_jax
import jax

from a3_jax import strategies
from a3_jax.eval import throughput
from a3_jax.eval.tasks import load_task
from a3_jax.provenance import provenance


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
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args()
    setup = load_task(args.task)
    on_cpu = jax.devices()[0].platform == "cpu"
    sizes = [int(b) for b in (args.batch_sizes or ("16,64" if on_cpu else "1024,8192,32768")).split(",")]
    values = [strategies.parse(spec, setup.policy)
              for spec in (args.strategies or f"fixed:1,fixed:{setup.policy.horizon},a3").split(",")]
    names = [value.name for value in values]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    info = provenance(task=args.task, policy=setup.policy_name)
    previous = []
    if args.merge and out.exists():
        old = json.loads(out.read_text())
        if (old["meta"]["device"], old["meta"]["task"]) == (info["device"], info["task"]):
            previous = old["rows"]
        else:
            print(f"--merge: {out} holds {old['meta']['task']} on {old['meta']['device']}; starting a new file")
    rows = []

    def write(row: dict) -> None:
        rows.append(row)
        tqdm.write(f"{row['strategy']:>9} N={row['num_envs']:>6}: {row['sim_steps_per_s']:>12,.0f} env-steps/s "
                   f"({row['executed_steps_per_s']:>12,.0f} executed), {row['decisions_per_s']:>10,.0f} "
                   f"decisions/s, waste {row['waste']:.3f}, compile {row['compile_s']:.0f} s, "
                   f"{row['memory_mib_per_1000_envs']:.0f} MiB per 1000 envs")
        merged = throughput.merge_rows(previous, rows, names)
        out.write_text(json.dumps({"meta": info, "rows": merged}, indent=1))

    throughput.batch_throughput(setup, values, sizes, capacity=args.capacity,
                                compile_workers=args.compile_workers, on_row=write,
                                progress=not args.no_progress)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
