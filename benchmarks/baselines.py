"""Every commitment rule on one harness: the default and best fixed horizons, the baselines, A³.

    python benchmarks/baselines.py --out benchmarks/results/baselines \
        --specs a3,ensemble,autohorizon,bid:weak=none,a3:checks=invariance,a3:cluster_method=none
    python benchmarks/baselines.py --out benchmarks/results/metaworld --tasks mt10 --specs ...   # MetaWorld
    python benchmarks/baselines.py --out DIR --perturb noise:0.02 --specs ...   # runs of `a3 eval --perturb noise:0.02`

Reads the results files under `--out` (one per task and strategy, `TASK__SPEC.json`, as
`a3 eval --task TASK --strategy SPEC --out DIR` and `bash benchmarks/gpu_all.sh baselines` write
them; the fixed grid `TASK__fixed-grid.json` among them; with `--perturb P`, the files of runs under
that observation perturbation, `TASK__P__SPEC.json`, into `baselines_P.*`), takes the tasks that have
every method, and writes `baselines.md` (per task: success ± 95 % interval, mean committed horizon, forward calls,
network evaluations and inference time per episode, A³'s paired verdict against each method; which
method is best where and the cheapest tied with it), `baselines.json` and `baselines.png` (success
against network evaluations per episode, every method, one panel per task).
"""

import argparse
import json
from pathlib import Path

from a3_jax.eval import plots, results, tables
from a3_jax.eval.run import results_present, table_tasks

SPECS = "a3,ensemble,autohorizon,bid:weak=none,a3:checks=invariance,a3:cluster_method=none,a3-released"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="directory of the results files")
    parser.add_argument("--specs", default=SPECS, help=f"the methods besides the fixed grid (default {SPECS})")
    parser.add_argument("--a3", default="a3", help="the reference every method is judged against")
    parser.add_argument("--tasks", default=None,
                        help="comma-separated tasks in table order, mt10 for MetaWorld's ten (default: the "
                             "MJX suite's)")
    parser.add_argument("--perturb", default=None,
                        help="the observation perturbation of the runs to table, as given to a3 eval --perturb "
                             "(default: the unperturbed runs)")
    args = parser.parse_args()
    specs, out = args.specs.split(","), Path(args.out)
    if args.a3 not in specs:
        parser.error(f"--a3 {args.a3!r} must be one of --specs")
    tasks = table_tasks(args.tasks)
    per_task, info = results_present(out, ["fixed-grid", *specs], tasks, args.perturb)
    if not per_task:
        under = f" under --perturb {args.perturb}" if args.perturb else ""
        raise SystemExit(f"no task under {out} has results{under} for the fixed grid and every one of {specs}")
    if args.perturb:
        info["perturb"] = args.perturb
    stem = "baselines" + (f"_{results.file_safe(args.perturb)}" if args.perturb else "")
    summaries = tables.baselines_summaries(per_task, info, specs, args.a3)
    text, verdicts = tables.baselines_table(summaries, info, args.a3)
    (out / f"{stem}.md").write_text(text)
    (out / f"{stem}.json").write_text(json.dumps(
        {"meta": {k: v for k, v in info.items() if k != "tasks"}, "tasks": verdicts}, indent=1))
    under = f", observations {args.perturb}" if args.perturb else ""
    plots.baselines(summaries, out / f"{stem}.png", f"every method{under}, {info['episodes']} episodes a cell "
                                                    f"({info['device']})")
    print(text)


if __name__ == "__main__":
    main()
