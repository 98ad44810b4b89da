"""Methods of separate runs side by side on the same episodes, task by task and pooled: e.g. A³
on a baseline's own model against that baseline's rule, where each was run into its own directory.

    python benchmarks/paired.py --tasks mt10 \\
        --method benchmarks/results/metaworld/moh_policy a3 \\
        --method benchmarks/results/metaworld moh \\
        --method benchmarks/results/metaworld/moh_policy fixed:3 \\
        --out benchmarks/results/metaworld/moh_policy/paired

Each `--method DIR STRATEGY` reads the strategy's row from DIR's results file of each task
(`a3_jax.eval.run.paired_methods`; files of different episodes are refused); the first is the
reference; `--perturb P` pairs the runs under that observation perturbation. Writes OUT.md and
OUT.json (`a3_jax.eval.tables.paired_table`).
"""

import argparse
import json
from pathlib import Path

from a3_jax.eval import tables
from a3_jax.eval.run import paired_methods, table_tasks


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--method", nargs=2, action="append", required=True, metavar=("DIR", "STRATEGY"),
                        help="a results directory and a strategy in it (repeatable; the first is the reference)")
    parser.add_argument("--tasks", default=None,
                        help="comma-separated tasks in table order, mt10 for MetaWorld's ten (default: the "
                             "MJX suite's)")
    parser.add_argument("--perturb", default=None,
                        help="the observation perturbation of the runs to pair (a3 eval --perturb, e.g. "
                             "noise:0.005; default: the unperturbed runs)")
    parser.add_argument("--out", required=True, help="path stem of the table (OUT.md, OUT.json)")
    args = parser.parse_args()
    if len(args.method) < 2:
        parser.error("give at least two --method")
    tasks = table_tasks(args.tasks)
    try:
        per_task, info = paired_methods([tuple(m) for m in args.method], tasks, args.perturb)
    except ValueError as error:
        raise SystemExit(str(error)) from None
    if not per_task:
        raise SystemExit(f"no task has a results file for every one of {args.method}")
    text, rows = tables.paired_table(per_task, info)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".md").write_text(text)
    out.with_suffix(".json").write_text(json.dumps(
        {"meta": {k: v for k, v in info.items() if k != "tasks"}, "methods": args.method, "tasks": rows}, indent=1))
    print(text)


if __name__ == "__main__":
    main()
