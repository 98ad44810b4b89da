"""The main table: every task (nominal and dynamic), the fixed-horizon grid and A³, with plots.

For each task: `a3_jax.eval.run.evaluate_task(task, ["a3", "fixed-grid"], episodes=N)` (every
strategy on the same N episodes), its results file and figures under `--out`, and one Markdown
table with, per task (every task with a results file under `--out`, so the table can be built over
several runs), the best fixed horizon (chosen per task, as the paper's grid search does), A³,
and the verdict (`a3_jax.eval.evaluate.verdict`): A³ wins or loses when the exact paired McNemar test
on the same episodes gives p < 0.05, else it ties (files without per-episode outcomes: when the 95 %
intervals do not overlap).

    python benchmarks/main_table.py --episodes 1000 --out benchmarks/results/main_table

The header's device, jax and dates come from the results files, so `--table-only` rebuilds the table
and plots anywhere from files measured elsewhere (e.g. parts run in parallel on a GPU).
"""

import argparse
import json
import time
from pathlib import Path

import a3_jax
import jax

from a3_jax import envs
from a3_jax.eval import plots
from a3_jax.eval.evaluate import best_fixed, held_out_verdict, verdict
from a3_jax.eval.run import evaluate_task, results_name, results_present

SPECS = ["a3", "fixed-grid"]


def markdown(per_task: dict[str, list[dict]], info: dict) -> str:
    lines = [f"# Main table: A³ against the fixed-horizon grid",
             "",
             f"Device: {info['device']} ({info['platform']}), jax {info['jax']}, {info['date']}; "
             f"{info['episodes']} episodes per cell, every strategy on the same episodes; "
             "success ± half-width of the 95 % Wilson interval. Best fixed = the l with the highest "
             "success on this task (ties: fewer calls); choosing it after the fact favours fixed. Verdict: "
             "win/loss when the exact paired McNemar test on the same episodes gives p < 0.05 (p shown), "
             "else tie; without per-episode outcomes (p = –), when the 95 % intervals do not overlap. "
             "Held out: l chosen on the even episodes, A³ against it on the odd ones (same test), "
             "which removes the after-the-fact choice. Produced by `python benchmarks/main_table.py`.",
             "",
             "| task | best fixed l | success (best fixed) | calls/ep | A³ success | A³ mean l* | A³ calls/ep | verdict | held out: l, verdict | fixed-grid success l=1…H |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def pct(r):
        return f"{100 * r['success_rate']:.1f} ± {50 * (r['ci95_high'] - r['ci95_low']):.1f}"

    for task, rows in per_task.items():
        best = best_fixed(rows)
        a3 = next(r for r in rows if r["strategy"] == "a3")
        outcome, p = verdict(a3, best)
        held = held_out_verdict(rows)
        held = "–" if held is None else f"{held[2].split(':')[1]}, {held[0]} (p = {held[1]:.3f})"
        grid = " / ".join(f"{100 * r['success_rate']:.0f}" for r in rows if r["strategy"].startswith("fixed:"))
        lines.append(f"| {task} | {best['strategy'].split(':')[1]} | {pct(best)} | {best['forward_calls']:.1f} "
                     f"| {pct(a3)} | {a3['mean_horizon']:.2f} | {a3['forward_calls']:.1f} | "
                     f"{outcome} (p = {'–' if p is None else f'{p:.3f}'}) | {held} | {grid} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--tasks", default=None, help="comma-separated (default: every registered task)")
    parser.add_argument("--out", default="benchmarks/results/main_table")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-timing", action="store_true",
                        help="skip the per-decision latency (e.g. when other jobs share the device)")
    parser.add_argument("--table-only", action="store_true",
                        help="evaluate nothing: rebuild the table and plots from the results files under --out")
    args = parser.parse_args()
    out = Path(args.out)
    tasks = [] if args.table_only else args.tasks.split(",") if args.tasks else list(envs.names())
    for task in tasks:
        start = time.perf_counter()
        path = evaluate_task(task, SPECS, episodes=args.episodes, seed=args.seed,
                             out_dir=out, timing=not args.no_timing, progress=lambda line: None)
        plots.plot_results(path)
        print(f"{task}: {time.perf_counter() - start:.0f} s", flush=True)
    per_task, info = results_present(out, SPECS)
    if args.table_only:
        for task in per_task:
            plots.plot_results(out / f"{results_name(task, SPECS, None)}.json")
    (out / "main_table.md").write_text(markdown(per_task, info))
    (out / "main_table.json").write_text(json.dumps({"meta": info, "rows": per_task}, indent=1))
    print((out / "main_table.md").read_text())


if __name__ == "__main__":
    main()
