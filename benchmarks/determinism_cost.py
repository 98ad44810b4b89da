"""What deterministic GPU ops cost: evaluation throughput, compile time and `commit` latency, measured
with XLA's default kernels and with `--xla_gpu_deterministic_ops=true`, one after the other on one card.

    python benchmarks/determinism_cost.py --default DIR_A --deterministic DIR_B \\
        --out benchmarks/results/determinism_gpu/cost

Each DIR holds `eval_throughput.json` (`benchmarks/eval_throughput.py`) and `commit_latency.json`
(`benchmarks/commit_latency.py --policy …`) measured in one process under that mode's `XLA_FLAGS`
(`bash benchmarks/gpu_all.sh determinism_cost OUT` runs both). Writes OUT.json and OUT.md: per
strategy and batch, env-steps/s and compile seconds in each mode and the ratio deterministic/default;
per `commit` setting, the latency in each mode and the ratio. Files from different cards, tasks or
policies, or a mode whose flags say otherwise, are refused.
"""

import argparse
import json
from pathlib import Path

FLAG = "--xla_gpu_deterministic_ops=true"


def read(directory: Path, name: str) -> dict:
    path = directory / name
    if not path.is_file():
        raise SystemExit(f"{path}: no such file (run the mode's measurements first)")
    return json.loads(path.read_text())


def check(default: dict, deterministic: dict, what: str) -> None:
    """Refuses a pair that is not one setting measured in the two modes on one card."""
    a, b = default["meta"], deterministic["meta"]
    for field in ("device", "task", "policy", "preset"):
        if a.get(field) != b.get(field):
            raise SystemExit(f"{what}: the modes differ in {field} ({a.get(field)!r} vs {b.get(field)!r})")
    if FLAG in (a.get("xla_flags") or ""):
        raise SystemExit(f"{what}: the default run has {FLAG} in its XLA_FLAGS")
    if FLAG not in (b.get("xla_flags") or ""):
        raise SystemExit(f"{what}: the deterministic run lacks {FLAG} in its XLA_FLAGS")


def cost(default_dir: Path, deterministic_dir: Path) -> dict:
    """{"meta", "throughput": [rows], "latency": [rows]}: each row a setting in both modes and the ratio."""
    out = {}
    for name, key, fields, value in (
            ("eval_throughput.json", "throughput", ("strategy", "num_envs"), "sim_steps_per_s"),
            ("commit_latency.json", "latency", ("model", "unroll", "horizon", "num_samples"), "commit_ms")):
        a, b = read(default_dir, name), read(deterministic_dir, name)
        check(a, b, name)
        theirs = {tuple(r[f] for f in fields): r for r in b["rows"]}
        rows = []
        for r in a["rows"]:
            other = theirs.get(tuple(r[f] for f in fields))
            if other is None:
                continue
            row = {f: r[f] for f in fields}
            row |= {f"default_{value}": r[value], f"deterministic_{value}": other[value],
                    "ratio": other[value] / r[value]}
            if "compile_s" in r:
                row |= {"default_compile_s": r["compile_s"], "deterministic_compile_s": other["compile_s"]}
            rows.append(row)
        if not rows:
            raise SystemExit(f"{name}: the two modes share no setting")
        out[key] = rows
        out.setdefault("meta", {"device": a["meta"]["device"], "jax": a["meta"].get("jax"),
                                "dates": [a["meta"].get("date"), b["meta"].get("date")]})
    return out


def markdown(table: dict) -> str:
    meta = table["meta"]
    lines = [f"# Deterministic GPU ops: their cost ({meta['device']}, jax {meta['jax']})", "",
             f"Default kernels, then `{FLAG}`, one process each, one after the other on the card "
             f"({meta['dates'][0]}, {meta['dates'][1]}). Produced by `python benchmarks/determinism_cost.py`.", "",
             "| strategy | N | env-steps/s default | deterministic | ratio | compile s default | deterministic |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in table["throughput"]:
        lines.append(f"| {r['strategy']} | {r['num_envs']} | {r['default_sim_steps_per_s']:,.0f} | "
                     f"{r['deterministic_sim_steps_per_s']:,.0f} | {r['ratio']:.2f} | "
                     f"{r['default_compile_s']:.1f} | {r['deterministic_compile_s']:.1f} |")
    lines += ["", "| policy | H | K | loops | commit ms default | deterministic | ratio |",
              "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in table["latency"]:
        lines.append(f"| {r['model']} | {r['horizon']} | {r['num_samples']} | "
                     f"{'unrolled' if r['unroll'] else 'lax.scan'} | {r['default_commit_ms']:.2f} | "
                     f"{r['deterministic_commit_ms']:.2f} | {r['ratio']:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--default", required=True, type=Path, help="the default mode's measurements")
    parser.add_argument("--deterministic", required=True, type=Path, help="the deterministic mode's")
    parser.add_argument("--out", required=True, help="OUT.json and OUT.md are written")
    args = parser.parse_args(argv)
    table = cost(args.default, args.deterministic)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(table, indent=1))
    out.with_suffix(".md").write_text(markdown(table))
    print(markdown(table))


if __name__ == "__main__":
    main()
