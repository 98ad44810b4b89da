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
from a3_jax.eval import plots, results
from a3_jax.eval.evaluate import best_fixed, default_verdict, held_out_verdict, verdict
from a3_jax.eval.run import evaluate_task, results_paths, results_present

SPECS = ["a3", "fixed-grid"]


def default_horizon(info: dict, task: str, horizon: int) -> int:
    """The policy's declared default horizon from the task's results meta (older files: H/2)."""
    declared = info["tasks"].get(task, {}).get("default_horizon")
    return int(declared) if declared else max(1, horizon // 2)


def markdown(per_task: dict[str, list[dict]], info: dict, a3_spec: str = "a3") -> str:
    lines = [f"# Main table: A³ against the default horizon and the fixed-horizon grid",
             "",
             f"Device: {info['device']} ({info['platform']}), jax {info['jax']}, {info['date']}; "
             f"{info['episodes']} episodes per cell, every strategy on the same episodes; "
             "success ± half-width of the 95 % Wilson interval. A³ = `" + a3_spec + "`. Default = the "
             "execution horizon the policy declares in advance (the paper's \"Original\", H/2). Best "
             "fixed = the l with the highest success on this task (ties: fewer calls); choosing it after "
             "the fact favours fixed. Verdicts: win/loss when the exact paired McNemar test on the same "
             "episodes gives p < 0.05 (p shown), else tie; without per-episode outcomes (p = –), when "
             "the 95 % intervals do not overlap. Held out: l chosen on the even episodes, A³ against it "
             "on the odd ones (same test). NFE/ep: velocity evaluations per episode (network work). "
             "Produced by `python benchmarks/main_table.py`.",
             "",
             "| task | default l | its success | its calls/ep | A³ success | A³ mean l* | A³ calls/ep | "
             "A³ NFE/ep (default's) | vs default | best fixed l: success, calls/ep | vs best | "
             "held out: l, verdict | fixed-grid success l=1…H |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]

    def pct(r):
        return f"{100 * r['success_rate']:.1f} ± {50 * (r['ci95_high'] - r['ci95_low']):.1f}"

    def judged(result):
        return "–" if result is None else f"{result[0]} (p = {'–' if result[1] is None else f'{result[1]:.3f}'})"

    for task, rows in per_task.items():
        fixed = [r for r in rows if results.fixed_horizon(r) is not None]
        a3 = next(r for r in rows if r["strategy"] == a3_spec)
        best = best_fixed(rows)
        l0 = default_horizon(info, task, len(fixed))
        default = next(r for r in fixed if results.fixed_horizon(r) == l0)
        held = held_out_verdict(rows, a3=a3_spec)
        if held is not None:
            chosen = next(r for r in fixed if r["strategy"] == held[2])
            held = f"{results.fixed_horizon(chosen)}, {judged(held[:2])}"
        held = held or "–"
        grid = " / ".join(f"{100 * r['success_rate']:.0f}" for r in fixed)
        lines.append(
            f"| {task} | {l0} | {pct(default)} | {default['forward_calls']:.1f} | {pct(a3)} | "
            f"{a3['mean_horizon']:.2f} | {a3['forward_calls']:.1f} | "
            f"{a3['nfe_per_episode']:.0f} ({default['nfe_per_episode']:.0f}) | "
            f"{judged(default_verdict(rows, l0, a3=a3_spec))} | {results.fixed_horizon(best)}: "
            f"{pct(best)}, {best['forward_calls']:.1f} | {judged(verdict(a3, best))} | {held} | {grid} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--tasks", default=None, help="comma-separated (default: every registered task)")
    parser.add_argument("--out", default="benchmarks/results/main_table")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--a3", default="a3", help="the A³ strategy of the table (default: a3)")
    parser.add_argument("--no-timing", action="store_true",
                        help="skip the per-decision latency (e.g. when other jobs share the device)")
    parser.add_argument("--table-only", action="store_true",
                        help="evaluate nothing: rebuild the table and plots from the results files under --out")
    args = parser.parse_args()
    out = Path(args.out)
    specs = [args.a3, "fixed-grid"]
    tasks = [] if args.table_only else args.tasks.split(",") if args.tasks else list(envs.names())
    for task in tasks:
        start = time.perf_counter()
        path = evaluate_task(task, specs, episodes=args.episodes, seed=args.seed,
                             out_dir=out, timing=not args.no_timing, progress=lambda line: None)
        plots.plot_results(path)
        print(f"{task}: {time.perf_counter() - start:.0f} s", flush=True)
    per_task, info = results_present(out, specs)
    if args.table_only:
        for task in per_task:
            for path in results_paths(out, task, specs):
                plots.plot_results(path)
    if not per_task:
        raise SystemExit(f"no results files for {specs} under {out}")
    (out / "main_table.md").write_text(markdown(per_task, info, args.a3))
    (out / "main_table.json").write_text(json.dumps({"meta": info, "rows": per_task}, indent=1))
    print((out / "main_table.md").read_text())


if __name__ == "__main__":
    main()
