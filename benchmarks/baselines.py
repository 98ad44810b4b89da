"""Every commitment rule on one harness: the default and best fixed horizons, the baselines, A³.

    python benchmarks/baselines.py --out benchmarks/results/baselines \
        --specs a3,ensemble,autohorizon,bid:weak=none,a3:checks=invariance,a3:cluster_method=none
    python benchmarks/baselines.py --out benchmarks/results/metaworld --tasks mt10 --specs ...   # MetaWorld
    python benchmarks/baselines.py --out DIR --perturb none,noise:0.005,stale:2 --specs ...   # under perturbations

Reads the results files under `--out` (one per task and strategy, `TASK__SPEC.json`, as
`a3 eval --task TASK --strategy SPEC --out DIR` and `bash benchmarks/gpu_all.sh baselines` write
them; the fixed grid `TASK__fixed-grid.json` among them), takes the tasks that have every method,
and writes `baselines.md` (per task: success ± 95 % interval, mean committed horizon, forward calls,
network evaluations and inference time per episode, A³'s paired verdict against each method; which
method is best where and the cheapest tied with it), `baselines.json` and `baselines.png` (success
against network evaluations per episode, every method, one panel per task).

Runs made with `--no-timing` leave the inference column empty; where `--out` holds
`decision_latency.json` (`benchmarks/decision_latency.py`: each method's decision latency at batch
1, measured apart, with the device to itself), each such row's inference is that latency × its
forward calls per episode, and the table's header names the machine it was measured on
(`--latency FILE` reads another file; `--latency none` leaves the column as the runs wrote it).

`--perturb P` tables the runs of `a3 eval --perturb P` instead (`TASK__P__SPEC.json`, P file-safe)
into `baselines_P.*`. Several, `--perturb none,noise:0.005,stale:2` (`none`: the unperturbed runs),
write each one's table and `robustness.md` + JSON: every method pooled over the tasks all of them
have, a column per perturbation (`tables.robustness_table`).
"""

import argparse
import json
from pathlib import Path

from a3_jax.eval import plots, results, tables
from a3_jax.eval.latency import LATENCY_JSON
from a3_jax.eval.run import merged_meta, results_present, table_tasks

SPECS = "a3,ensemble,autohorizon,bid:weak=none,a3:checks=invariance,a3:cluster_method=none,a3-released"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="directory of the results files")
    parser.add_argument("--specs", default=SPECS, help=f"the methods besides the fixed grid (default {SPECS})")
    parser.add_argument("--a3", default="a3", help="the reference every method is judged against")
    parser.add_argument("--tasks", default=None,
                        help="comma-separated tasks in table order, mt10 for MetaWorld's ten (default: the "
                             "MJX suite's)")
    parser.add_argument("--latency", default=None,
                        help="measured decision latencies for the untimed rows (default: OUT/decision_latency.json "
                             "where present; none: leave them empty)")
    parser.add_argument("--perturb", default=None,
                        help="the observation perturbation of the runs to table, as given to a3 eval --perturb, "
                             "or several, comma-separated, `none` for the unperturbed runs; several also write "
                             "robustness.md (default: the unperturbed runs)")
    args = parser.parse_args()
    specs, out = args.specs.split(","), Path(args.out)
    if args.a3 not in specs:
        parser.error(f"--a3 {args.a3!r} must be one of --specs")
    tasks = table_tasks(args.tasks)
    settings = ["" if p == "none" else p for p in (args.perturb or "none").split(",")]
    latency = read_latency(args.latency, out)
    found = {}
    for perturb in settings:
        per_task, info = results_present(out, ["fixed-grid", *specs], tasks, perturb or None)
        if not per_task:
            under = f" under --perturb {perturb}" if perturb else ""
            raise SystemExit(f"no task under {out} has results{under} for the fixed grid and every one of {specs}")
        if perturb:
            info["perturb"] = perturb
        if latency is not None:
            per_task = with_measured_latency(per_task, info, latency)
        summaries = tables.baselines_summaries(per_task, info, specs, args.a3)
        print(write_table(out, summaries, info, args.a3))
        found[perturb] = summaries, info
    if len(settings) > 1:
        write_robustness(out, found, args.a3)


def read_latency(given: str | None, out: Path) -> dict | None:
    """The measured latencies `--latency` names: None for `none`, `out`'s `decision_latency.json`
    when not given (None if it is absent), else the file given (SystemExit if it is absent)."""
    if given == "none":
        return None
    path = out / LATENCY_JSON if given is None else Path(given)
    if not path.exists():
        if given is None:
            return None
        raise SystemExit(f"--latency {path}: no such file (benchmarks/decision_latency.py writes it)")
    return json.loads(path.read_text())


def with_measured_latency(per_task: dict[str, list[dict]], info: dict, latency: dict) -> dict[str, list[dict]]:
    """`per_task` with each untimed row's inference filled from `latency` (its policy's, its
    strategy's decision latency × its forward calls); rows timed in their run, and pairs the file
    lacks, are kept as they are. Sets `info["inference"]`, the note the table's header shows."""
    filled = {}
    for task, rows in per_task.items():
        policy = info["tasks"][task].get("policy")
        filled[task] = [
            results.with_latency(row, seconds) if row.get("inference_s_per_episode") is None
            and (seconds := latency["latency_s"].get(row.get("policy") or policy, {}).get(row["strategy"])) is not None
            else row for row in rows]
    meta = latency["meta"]
    info["inference"] = (f"each method's decision latency at batch 1 measured apart on {meta['device']} "
                         f"({meta['platform']}, {meta['date']}; `benchmarks/decision_latency.py`) × its calls")
    return filled


def write_table(out: Path, summaries: dict, info: dict, a3: str) -> str:
    """baselines[_P].{md,json,png} of one perturbation's `baselines_summaries` (P = `info["perturb"]`,
    file-safe); the Markdown."""
    perturb = info.get("perturb")
    stem = "baselines" + (f"_{results.file_safe(perturb)}" if perturb else "")
    text, verdicts = tables.baselines_table(summaries, info, a3)
    (out / f"{stem}.md").write_text(text)
    (out / f"{stem}.json").write_text(json.dumps(
        {"meta": {k: v for k, v in info.items() if k != "tasks"}, "tasks": verdicts}, indent=1))
    under = f", observations {perturb}" if perturb else ""
    plots.baselines(summaries, out / f"{stem}.png", f"every method{under}, {info['episodes']} episodes a cell "
                                                    f"({info['device']})")
    return text


def write_robustness(out: Path, found: dict[str, tuple[dict, dict]], a3: str) -> None:
    """robustness.{md,json}: every method pooled under each perturbation (`found`: perturbation →
    its summaries and info), over the tasks all of them have."""
    common = [t for t in next(iter(found.values()))[0] if all(t in summaries for summaries, _ in found.values())]
    if not common:
        raise SystemExit(f"no task has results under every one of {list(found)}")
    settings = {p: {t: summaries[t] for t in common} for p, (summaries, _) in found.items()}
    info = merged_meta([m for _, info in found.values() for t, m in info["tasks"].items() if t in common])
    text, pooled = tables.robustness_table(settings, info, a3)
    (out / "robustness.md").write_text(text)
    (out / "robustness.json").write_text(json.dumps({"meta": info, "tasks": common, "settings": pooled}, indent=1))
    print(text)


if __name__ == "__main__":
    main()
