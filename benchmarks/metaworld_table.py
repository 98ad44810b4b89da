"""The MetaWorld main table: every MT10 task, A³ against the fixed grid l = 1 … H and the default l.

Runs in the MetaWorld environment (docs/metaworld.md). For each task without a results file under
`--out` yet (so an interrupted run resumes task by task, and parts run elsewhere join the table):
`a3_jax.eval.metaworld.evaluate_metaworld([task], ["fixed-grid", A3], episodes=N)`, every strategy
on the same N episodes (MetaWorld goals `goal(seed, e)`, e = 0 … N−1) through the host-loop runner,
then the table of `a3_jax.eval.tables.main_table` (default horizon: the policy's, 3 for H = 5 as in
the paper), written to `main_table.md` and `main_table.json`.

    python benchmarks/metaworld_table.py --episodes 100 --workers 2 --out benchmarks/results/metaworld
"""

import argparse
import json
import os
import time
from pathlib import Path

from tqdm.auto import tqdm

from a3_jax.eval import tables
from a3_jax.eval.run import results_paths, results_present
from a3_jax.metaworld import MT10, qualified
from a3_jax.eval.metaworld import DEFAULT_POLICY, evaluate_metaworld


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default=",".join(MT10), help="MetaWorld names (default: MT10)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=1000,
                        help="episodes' seed (default 1000: goals other than seed 0's, the demonstrations')")
    parser.add_argument("--policy", default=DEFAULT_POLICY)
    parser.add_argument("--a3", default="a3", help="the A³ strategy of the table")
    parser.add_argument("--baselines", default="",
                        help="comma-separated strategies also evaluated, on the same episodes, into a file "
                             "of their own per task (for benchmarks/baselines.py --tasks mt10); default none")
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    parser.add_argument("--out", default="benchmarks/results/metaworld")
    parser.add_argument("--table-only", action="store_true", help="evaluate nothing; build the table")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args()
    out, specs = Path(args.out), ["fixed-grid", args.a3]
    tasks = [qualified(t) for t in args.tasks.split(",")]
    groups = [specs] + ([args.baselines.split(",")] if args.baselines else [])
    for task, group in [] if args.table_only else [(t, g) for g in groups for t in tasks]:
        if all(p.exists() for p in results_paths(out, task, group)):
            continue
        start = time.perf_counter()
        evaluate_metaworld([task], group, episodes=args.episodes, seed=args.seed, policy=args.policy,
                           num_workers=args.workers, out_dir=out, progress=tqdm.write,
                           progress_bar=not args.no_progress)
        tqdm.write(f"{task} {'+'.join(group)}: {time.perf_counter() - start:.0f} s")
    per_task, info = results_present(out, specs, tasks)
    if not per_task:
        raise SystemExit(f"no results files for {specs} under {out}")
    metas = info["tasks"]
    text, verdicts = tables.main_table(per_task, info, args.a3, produced_by="python benchmarks/metaworld_table.py")
    workers = " / ".join(sorted({str(m.get("num_workers", "?")) for m in metas.values()}))
    text = text.replace("\n\n|", f"\n\nSimulator: MetaWorld (CPU, {workers} worker processes on "
                                  f"{info['processor']}, {info['cpu_count']} cores); policy "
                                  f"{args.policy}.\n\n|", 1)
    (out / "main_table.md").write_text(text)
    (out / "main_table.json").write_text(json.dumps({"meta": info, "a3": args.a3, "verdicts": verdicts,
                                                     "rows": per_task}, indent=1))
    print(text)


if __name__ == "__main__":
    main()
