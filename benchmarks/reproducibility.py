"""Do two runs with the same seed give the same episodes? Compares results files episode by episode.

    python benchmarks/reproducibility.py RUN_A.json RUN_B.json [...] [--out FILE.json] [--same A=B ...]

Each file is an `a3 eval` / main_table / ablation results file (rows with per-episode `outcomes`).
For every strategy present in all files, and every file against the first: episodes whose outcome
(success or not) differs, and the success rates. On CPU the runs are bit-identical; on a GPU, XLA's
autotuned kernels and atomic reductions can change float sums, and contact dynamics amplify them.
`benchmarks/gpu_all.sh determinism` runs the comparison with and without
`--xla_gpu_deterministic_ops=true`.
"""

import argparse
import json
import os

from a3_jax.eval import results


def compare(paths: list[str], same: dict[str, str] | None = None) -> dict:
    """{strategy: {"success": [rate per file], "differing": [episodes differing from file 0]}}.

    `same`: strategy names of the first file → the name the same setting has in the others (e.g.
    `{"a3": "a3:mode_scale=decision"}`, a default that a later tree spells out); the others' rows are
    compared under the first file's name.
    """
    files = [results.read(p) for p in paths]
    renamed = {b: a for a, b in (same or {}).items()}
    by_file = [{r["strategy"]: r for r in files[0]["rows"] if r.get("outcomes")}]
    by_file += [{renamed.get(r["strategy"], r["strategy"]): r for r in f["rows"] if r.get("outcomes")}
                for f in files[1:]]
    shared = [s for s in by_file[0] if all(s in rows for rows in by_file[1:])]
    if not shared:
        raise SystemExit("no strategy with per-episode outcomes is present in every file")
    out = {}
    for s in shared:
        base = by_file[0][s]["outcomes"]
        for rows in by_file[1:]:
            if len(rows[s]["outcomes"]) != len(base):
                raise SystemExit(f"{s}: files hold different numbers of episodes")
        out[s] = {"episodes": len(base),
                  "success": [rows[s]["success_rate"] for rows in by_file],
                  "differing": [sum(a != b for a, b in zip(base, rows[s]["outcomes"])) for rows in by_file]}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="+", help="results files of runs with the same task, seed and episodes")
    parser.add_argument("--out", default=None, help="write the comparison here as JSON")
    parser.add_argument("--same", nargs="*", default=[], metavar="A=B",
                        help="strategy A of the first file is named B in the others")
    args = parser.parse_args()
    if len(args.files) < 2:
        parser.error("give at least two results files")
    if any("=" not in pair for pair in args.same):
        parser.error("--same takes A=B pairs (split at the first '=')")
    same = dict(pair.split("=", 1) for pair in args.same)
    table = compare(args.files, same)
    for s, r in table.items():
        print(f"{s:24s} {r['episodes']} episodes; success " + " / ".join(f"{x:.3f}" for x in r["success"])
              + "; differing from the first run: " + " / ".join(map(str, r["differing"][1:])))
    if args.out:
        meta = [results.read(p)["meta"] for p in args.files]
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump({"files": args.files, "same": same, "meta": meta, "strategies": table}, f, indent=1)


if __name__ == "__main__":
    main()
