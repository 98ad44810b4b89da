"""The CPU performance report: start-up (`startup.py`'s file) and `commit` latency (`cpu_latency.sh`'s
files) gathered into one Markdown page and one JSON file, against the targets (`a3 --help` ≤ 1 s,
first `a3 eval` result ≤ 30 s, `commit` of the bundled policy ≤ 20 ms on a 2-core CPU).

    python benchmarks/startup.py --source before=/tmp/a3_before --source after=.
    python benchmarks/startup.py --source after=. --out benchmarks/results/startup_cpu_idle.json  # nothing else running
    bash benchmarks/cpu_latency.sh
    bash benchmarks/cpu_latency.sh pick_place 100 benchmarks/results/perf_cpu_latency_idle  # nothing else running
    python benchmarks/perf_cpu.py
"""

import argparse
import json
from pathlib import Path

TARGETS = {"help_s": 1.0, "first_result_s": 30.0, "commit_ms": 20.0}


def help_table(rows: list[dict], meta: dict) -> list[str]:
    lines = [f"| tree | import a3_jax.cli (s) | `a3 --help` (s) | `a3 eval --help` (s) | date |",
             "| --- | --- | --- | --- | --- |"]
    for row in rows:
        lines.append(f"| {row['source']} | {row['import_a3_jax_cli_s']:.2f} | {row['help_s']['median_s']:.2f} "
                     f"| {row['eval_help_s']['median_s']:.2f} | {meta['date']} |")
    return lines


def startup_table(startup: dict) -> list[str]:
    lines = ["| tree | import a3_jax.cli (s) | `a3 --help` (s) | `a3 eval --help` (s) | eval | first result (s) "
             "| exit (s) | programs compiled | XLA compile (s) | cache hits | load |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for row in startup["rows"]:
        for kind in ("eval_cold", "eval_warm"):
            if kind not in row:
                continue
            r = row[kind]
            lines.append(f"| {row['source']} | {row['import_a3_jax_cli_s']:.2f} | {row['help_s']['median_s']:.2f} "
                         f"| {row['eval_help_s']['median_s']:.2f} | {kind.removeprefix('eval_')} "
                         f"| {r['first_result_s']:.1f} | {r['wall_s']:.1f} | {r['programs']} | {r['compile_s']:.1f} "
                         f"| {r['cache_hits']} | {r['load_before']:.1f}–{r['load_after']:.1f} |")
    return lines


def latency_rows(directory: Path) -> list[dict]:
    rows = []
    for path in sorted(directory.glob("*.json")):
        for row in json.loads(path.read_text())["rows"]:
            rows.append({"setting": path.stem, **row})
    return rows


def latency_table(rows: list[dict]) -> list[str]:
    lines = ["| setting | loops | dtype | devices | H | K | plain sample (ms) | K samples (ms) | clustering (ms) | commit (ms) |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r['setting']} | {'unrolled' if r['unroll'] else 'lax.scan'} | {r['dtype']} | {r.get('devices', 1)} "
                     f"| {r['horizon']} "
                     f"| {r['num_samples']} | {r['plain_ms']:.2f} | {r['k_samples_ms']:.2f} | {r['cluster_ms']:.2f} "
                     f"| {r['commit_ms']:.2f} |")
    return lines


def commit_summary(rows: list[dict]) -> dict:
    """The default setting's fastest `commit` (ms) and the fastest of every setting, with its setting and loop."""
    best = min(rows, key=lambda r: r["commit_ms"])
    return {"default": min(r["commit_ms"] for r in rows if r["setting"] == "default"),
            "best": best["commit_ms"], "best_setting": best["setting"], "best_unroll": best["unroll"]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--startup", default="benchmarks/results/startup_cpu.json")
    parser.add_argument("--help-times", default="benchmarks/results/startup_help_cpu.json",
                        help="startup.py --eval '' file: the help timed again on its own")
    parser.add_argument("--idle", default="benchmarks/results/startup_cpu_idle.json",
                        help="startup.py's file of the current tree on an otherwise idle machine (skipped if absent)")
    parser.add_argument("--latency", default="benchmarks/results/perf_cpu_latency")
    parser.add_argument("--idle-latency", default="benchmarks/results/perf_cpu_latency_idle",
                        help="cpu_latency.sh's files on an otherwise idle machine (skipped if absent)")
    parser.add_argument("--out", default="benchmarks/results/perf_cpu")
    parser.add_argument("--notes", default=None, help="a Markdown file of remarks, appended to the page")
    args = parser.parse_args()
    startup = json.loads(Path(args.startup).read_text())
    latency = latency_rows(Path(args.latency))
    help_only = json.loads(Path(args.help_times).read_text())
    after = next(r for r in startup["rows"] if r["source"] == "after")
    summary = {
        "help_s": {"with_evals": after["help_s"]["median_s"],
                   "alone": next(r for r in help_only["rows"] if r["source"] == "after")["help_s"]["median_s"]},
        "first_result_s": {"cold": after["eval_cold"]["first_result_s"],
                           "warm": after["eval_warm"]["first_result_s"]},
        "commit_ms": commit_summary(latency),
    }
    idle = json.loads(Path(args.idle).read_text()) if Path(args.idle).exists() else None
    idle_latency = latency_rows(Path(args.idle_latency)) if Path(args.idle_latency).is_dir() else []
    idle_section = []
    if idle is not None:  # the slowest of the current tree's runs, if there are several
        rows = [r for r in idle["rows"] if r["source"] == "after"] or idle["rows"][:1]
        summary["idle"] = {"help_s": max(r["help_s"]["median_s"] for r in rows),
                           "first_result_s": {kind: max(r[f"eval_{kind}"]["first_result_s"] for r in rows)
                                              for kind in ("cold", "warm")}}
        idle_section = [f"## Start-up on an idle machine (`startup.py`, {idle['meta']['date']}, nothing else running; "
                        f"{idle['meta'].get('runs', 'one run')}; load in the last column)", "",
                        *startup_table(idle), ""]
    if idle_latency:
        summary.setdefault("idle", {})["commit_ms"] = commit_summary(idle_latency)
        idle_section += ["## `commit` latency on an idle machine (`cpu_latency.sh pick_place 100 "
                         f"{args.idle_latency}`, nothing else running)", "", *latency_table(idle_latency), ""]
    meta = startup["meta"]
    md = [f"# CPU start-up and latency ({meta['machine']}; jax {meta['jax']}, {meta['date']})", "",
          f"Targets: `a3 --help` ≤ {TARGETS['help_s']:g} s, first `a3 eval` result ≤ {TARGETS['first_result_s']:g} s, "
          f"`commit` of the bundled policy ≤ {TARGETS['commit_ms']:g} ms.", "",
          f"## Start-up (`benchmarks/startup.py`, `a3 eval {meta['eval']}`)", "",
          *startup_table(startup), "",
          f"The help again, on its own (`startup.py --eval ''`; 1-minute load at its end {help_only['meta'].get('load', '?')}):", "",
          *help_table(help_only["rows"], help_only["meta"]), "", *idle_section,
          "## `commit` latency (`benchmarks/cpu_latency.sh`: `commit_latency.py --policy`, batch 1, median of "
          f"{latency[0]['repeats']} calls after 2 warm-up calls; {latency[0]['num_steps']} sampling and "
          f"{latency[0]['verify_steps']} verification steps)", "",
          *latency_table(latency), "",
          "## Summary", "", "```", json.dumps(summary, indent=1), "```", ""]
    if args.notes:
        md += [Path(args.notes).read_text()]
    out = Path(args.out)
    out.with_suffix(".md").write_text("\n".join(md))
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "summary": summary, "targets": TARGETS,
                                                    "startup": startup["rows"], "help": help_only, "idle": idle, "latency": latency,
                                                    "idle_latency": idle_latency}, indent=1))
    print(f"wrote {out.with_suffix('.md')} and {out.with_suffix('.json')}")


if __name__ == "__main__":
    main()
