"""Success against inference delay: fixed (naive), RTC-style and A³ with delay, d ∈ {0, 1, 2, 4}.

Each decision is computed while the previous one executes, for d control steps (`a3_jax.eval.delay`,
docs/eval.md "Inference delay"). For each task and each d: `evaluate_task(task, [fixed:L, rtc:L,
a3], delay=d)` on the same episodes, L the task policy's default horizon (`--horizon` to set it;
`--a3` other A³ names in place of `a3`, e.g. `a3,a3:max_horizon=5`, an end-position cap),
one results file per (task, d) under `--out` (a file already there is kept, not recomputed, so a
rerun after a cut-off call does only what is missing; a (task, d) cut off midway resumes from its
finished strategies). Then, from every results file under `--out` (so
tasks run as separate processes, one `--tasks` each, merge; `--tasks ""` only rebuilds):
`delay.md` (success ± 95 % half-width and forward calls per episode, per task, strategy and d,
with the paired McNemar p of A³ against RTC and against fixed at the same d; with several tasks,
every task pooled), `delay.json` and `delay.png`.

    python benchmarks/delay.py --tasks pick_place --episodes 16 --out /tmp/delay       # CPU, tiny
    python benchmarks/delay.py --episodes 1000 --out benchmarks/results/delay          # GPU
"""

import argparse
import json
import time
from pathlib import Path

import a3_jax

TASKS = "pick_place,stack,peg_insert,pick_place_dynamic,stack_dynamic,peg_insert_dynamic"
DELAYS = "0,1,2,4"
KINDS = ("fixed", "rtc", "a3")  # the rows' order in the table


def specs(default_horizon: int, a3: tuple[str, ...] = ("a3",)) -> list[str]:
    """The strategies compared: fixed and RTC at the end position L = `default_horizon`, then `a3`."""
    return [f"fixed:{default_horizon}", f"rtc:{default_horizon}", *a3]


def collect(out: Path) -> tuple[list[dict], dict]:
    """The rows of every results file under `out` whose strategies are this benchmark's kinds, with
    `delay` set (0 for files of runs without delay), and their metas merged (`run.merged_meta`)."""
    from a3_jax.eval import results
    from a3_jax.eval.run import merged_meta

    rows, metas = [], []
    for path in sorted(out.glob("*.json")):
        if path.name == "delay.json":
            continue
        payload = results.read(path)
        kept = [r for r in payload["rows"] if r.get("kind") in KINDS]
        if kept:
            rows += [{**r, "delay": r.get("delay", 0)} for r in kept]
            metas.append(payload["meta"])
    order = {t: i for i, t in enumerate(TASKS.split(","))}
    rows.sort(key=lambda r: (order.get(r["task"], len(order)), r["task"], KINDS.index(r["kind"]), r["delay"]))
    return rows, merged_meta(metas) if metas else {}


def markdown(rows: list[dict], info: dict) -> str:
    """The table: one row per (task, strategy), one column per delay; with several tasks, one more
    row per kind pooled over them (`tables.pooled`: their episodes concatenated, still paired), at
    each d every task has."""
    from a3_jax.eval.results import mcnemar_p
    from a3_jax.eval.tables import pooled

    delays = sorted({r["delay"] for r in rows})
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    group = lambda r: r["strategy"] if r["kind"] == "a3" else r["kind"]  # one fixed, one rtc, each A³ name
    at = {(r["task"], group(r), r["delay"]): r for r in rows}

    def p_value(a3: dict, other: dict | None) -> str:
        if other is None or not a3.get("outcomes") or not other.get("outcomes"):
            return "–"
        return f"{mcnemar_p(a3['outcomes'], other['outcomes']):.3f}"

    def cell(row: dict | None, of: dict) -> str:
        if row is None:
            return "–"
        text = f"{100 * row['success_rate']:.1f} ± {50 * (row['ci95_high'] - row['ci95_low']):.1f} · {row['forward_calls']:.1f}"
        if row["kind"] != "a3":
            return text
        return text + f" · p = {p_value(row, of.get('rtc'))} (RTC), {p_value(row, of.get('fixed'))} (fixed)"

    lines = ["# Success against inference delay", "",
             f"Device: {info.get('device', '?')} ({info.get('platform', '?')}), jax {info.get('jax', '?')}, "
             f"{info.get('date', '?')}; {info.get('episodes', '?')} episodes per cell, every strategy on the "
             "same episodes. Each decision is computed while the previous one executes, for d control "
             "steps (docs/eval.md, \"Inference delay\"). Cell: success % ± 95 % half-width (Wilson) · "
             "forward calls per episode; for A³, p is the exact paired McNemar test against `rtc:L` and "
             "against `fixed:L` at the same d. All tasks: every task's episodes pooled (paired), at the d "
             "every task has. Produced by `python benchmarks/delay.py`.", "",
             "| task | strategy | " + " | ".join(f"d = {d}" for d in delays) + " |",
             "| --- | --- |" + " --- |" * len(delays)]
    for task, g, name in dict.fromkeys((r["task"], group(r), r["strategy"]) for r in rows):
        cells = [cell(at.get((task, g, d)), {k: at.get((task, k, d)) for k in ("fixed", "rtc")}) for d in delays]
        lines.append(f"| {task} | `{name}` | " + " | ".join(cells) + " |")
    if len(tasks) > 1:  # fixed:L and rtc:L pooled by kind (L may differ per task), each A³ name by name
        kinds = {group(r): r["kind"] for r in rows}
        merged = {d: {g: {**pooled([at[t, g, d] for t in tasks]), "kind": kind}
                      if all((t, g, d) in at for t in tasks) else None for g, kind in kinds.items()} for d in delays}
        for g in kinds:
            if all(m[g] is None for m in merged.values()):
                continue
            name = {"fixed": "fixed:L", "rtc": "rtc:L"}.get(g, g)
            cells = [cell(m[g], m) for m in merged.values()]
            lines.append(f"| all tasks, pooled | `{name}` | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", default=TASKS, help=f"comma-separated tasks (default {TASKS}; \"\": only rebuild)")
    parser.add_argument("--delays", default=DELAYS, help=f"comma-separated delays in control steps (default {DELAYS})")
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--horizon", type=int, default=None,
                        help="the fixed end position L of fixed:L and rtc:L (default: each task policy's default horizon)")
    parser.add_argument("--a3", default="a3", help="comma-separated A³ names compared (default a3; e.g. "
                        "a3,a3:max_horizon=5)")
    parser.add_argument("--out", default="benchmarks/results/delay")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--no-timing", action="store_true",
                        help="skip the per-decision latency (e.g. when other jobs share the device)")
    args = parser.parse_args()

    from a3_jax import strategies
    from a3_jax.eval import plots
    from a3_jax.eval.run import evaluate_task, results_name
    from a3_jax.eval.tasks import load_task

    out = Path(args.out)
    delays = [int(d) for d in args.delays.split(",")]
    a3_specs = tuple(args.a3.split(","))
    try:
        for spec in a3_specs:
            strategies.a3_config(spec)  # an A³ name with valid options, or ValueError
    except ValueError as error:
        parser.error(f"--a3: {error}")
    for task in filter(None, args.tasks.split(",")):
        horizon = args.horizon or getattr(load_task(task).policy, "default_horizon", None)
        if horizon is None:
            raise SystemExit(f"{task}: its policy declares no default_horizon; pass --horizon L")
        for d in delays:
            if (out / f"{results_name(task, specs(horizon, a3_specs), None, d)}.json").exists():
                print(f"{task}, d = {d}: kept", flush=True)
                continue
            start = time.perf_counter()
            evaluate_task(task, specs(horizon, a3_specs), episodes=args.episodes, seed=args.seed, out_dir=out,
                          timing=not args.no_timing, trace_envs=0, delay=d, progress=lambda line: None)
            print(f"{task}, d = {d}: {time.perf_counter() - start:.0f} s", flush=True)
    rows, info = collect(out)
    if not rows:
        raise SystemExit(f"no results of {', '.join(KINDS)} under {out}")
    (out / "delay.md").write_text(markdown(rows, info))
    (out / "delay.json").write_text(json.dumps({"meta": info, "rows": rows}, indent=1))
    plots.success_vs_delay(rows, out / "delay.png",
                           f"success vs inference delay, {info.get('episodes', '?')} episodes per point")
    print((out / "delay.md").read_text())


if __name__ == "__main__":
    main()
