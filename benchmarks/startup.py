"""Start-up of the `a3` command on this machine: `--help` wall time, and the first `a3 eval` result
with a cold and a warm persistent compilation cache, with its compiled-program counts.

Each measurement runs the command in a fresh interpreter, once per source tree given (`--source
LABEL=DIR`, e.g. the package before and after a change, exported with `git archive`), so the trees
are timed side by side under the same load. An eval is timed to its first result line (the first
strategy's `NAME: N episodes in S s`) and to its exit; `JAX_LOG_COMPILES` counts the programs
compiled and read from the cache and sums XLA's compile seconds. Cold: an empty cache directory
(`A3_JAX_CACHE`); warm: the same directory again; a tree whose CLI has no `--no-compile-cache`
runs without a cache. The load average before and after each measurement goes into the file.

    git archive BASE a3_jax | tar -x -C /tmp/a3_before
    python benchmarks/startup.py --source before=/tmp/a3_before --source after=. \\
        --out benchmarks/results/startup_cpu.json
"""

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMPILED = re.compile(r"Finished XLA compilation of (\S+) in ([0-9.e-]+) sec")
CACHE_HIT = re.compile(r"Persistent compilation cache hit for '([^']+)'")
RESULT = re.compile(r"^\S+: \d+ episodes in [0-9.]+ s")


def load() -> float:
    """The 1-minute load average."""
    return os.getloadavg()[0]


def environment(source: Path, **extra: str) -> dict:
    """The timed command's environment: `source` first on the path (the rest of PYTHONPATH kept, e.g.
    carried wheels), JAX on the platform `main` set (`--platform`), no inherited XLA flags or cache
    directory."""
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_COMPILATION_CACHE_DIR")}
    path = os.pathsep.join(p for p in (str(source), os.environ.get("PYTHONPATH", "")) if p)
    return {**env, "PYTHONPATH": path, **extra}


def has_cache_flag(source: Path) -> bool:
    return "--no-compile-cache" in (source / "a3_jax" / "cli.py").read_text()


def help_wall(source: Path, argv: list[str], repeats: int) -> dict:
    """Median and all wall seconds of `a3 ARGV` (exits 0) over `repeats` fresh interpreters."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "a3_jax.cli", *argv], env=environment(source), check=True,
                       capture_output=True, cwd=tempfile.gettempdir())
        times.append(time.perf_counter() - start)
    return {"median_s": statistics.median(times), "runs_s": times}


def import_time(source: Path) -> float:
    """Seconds `python -X importtime` gives for `import a3_jax.cli`: the cumulative times of its
    two top-level entries, the package root and the module (everything they loaded included)."""
    out = subprocess.run([sys.executable, "-X", "importtime", "-c", "import a3_jax.cli"],
                         env=environment(source), capture_output=True, text=True, check=True,
                         cwd=tempfile.gettempdir())
    rows = [l.split("|") for l in out.stderr.splitlines() if l.startswith("import time:") and "|" in l]
    return sum(int(cumulative) for _, cumulative, name in rows if name.strip() in ("a3_jax", "a3_jax.cli")) / 1e6


def eval_run(source: Path, argv: list[str], cache: Path | None) -> dict:
    """One `a3 eval ARGV` in a fresh interpreter: seconds to its first result line and to its exit,
    programs compiled (and their XLA seconds) and programs read from the persistent cache."""
    flags = [] if not has_cache_flag(source) else (["--no-compile-cache"] if cache is None else [])
    extra = {"JAX_LOG_COMPILES": "1", **({"A3_JAX_CACHE": str(cache)} if cache is not None else {})}
    before = load()
    start = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "a3_jax.cli", *flags, "eval", *argv],
                            env=environment(source, **extra), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, cwd=tempfile.gettempdir())
    first, compiled, hits, lines = None, [], [], []
    for line in proc.stdout:
        lines.append(line)
        if first is None and RESULT.match(line):
            first = time.perf_counter() - start
        if match := COMPILED.search(line):
            compiled.append((match[1], float(match[2])))
        if match := CACHE_HIT.search(line):
            hits.append(match[1])
    if proc.wait() != 0:
        raise RuntimeError(f"a3 eval failed:\n{''.join(lines[-40:])}")
    wall = time.perf_counter() - start
    slowest = sorted(compiled, key=lambda c: -c[1])[:5]
    return {"first_result_s": first, "wall_s": wall, "programs": len(compiled),
            "compile_s": sum(s for _, s in compiled), "cache_hits": len(hits),
            "slowest_compiles": [{"name": n, "s": s} for n, s in slowest],
            "load_before": before, "load_after": load()}


def measure(label: str, source: Path, argv: list[str], repeats: int) -> dict:
    row = {"source": label, "import_a3_jax_cli_s": import_time(source),
           "help_s": help_wall(source, ["--help"], repeats),
           "eval_help_s": help_wall(source, ["eval", "--help"], repeats)}
    print(f"{label}: import {row['import_a3_jax_cli_s']:.2f} s, --help {row['help_s']['median_s']:.2f} s, "
          f"eval --help {row['eval_help_s']['median_s']:.2f} s", flush=True)
    if not argv:
        return row
    if has_cache_flag(source):
        with tempfile.TemporaryDirectory(prefix="a3_startup_cache_") as cache:
            row["eval_cold"] = eval_run(source, argv, Path(cache))
            row["eval_warm"] = eval_run(source, argv, Path(cache))
            row["cache_entries"] = len(list(Path(cache).iterdir()))
    else:
        row["eval_cold"] = eval_run(source, argv, None)
    for kind in ("eval_cold", "eval_warm"):
        if kind in row:
            r = row[kind]
            print(f"{label} {kind}: first result {r['first_result_s']:.1f} s, exit {r['wall_s']:.1f} s, "
                  f"{r['programs']} programs ({r['compile_s']:.1f} s XLA), {r['cache_hits']} cache hits, "
                  f"load {r['load_before']:.1f}", flush=True)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--source", action="append", required=True, metavar="LABEL=DIR",
                        help="a source tree holding a3_jax/ (repeatable)")
    parser.add_argument("--eval", default="--task pick_place --episodes 2",
                        help="arguments of the timed `a3 eval` (its --out goes to a temporary directory); "
                             "empty: time the help only")
    parser.add_argument("--repeats", type=int, default=5, help="runs of each --help")
    parser.add_argument("--platform", default="cpu", help="JAX_PLATFORMS of the timed commands (cuda on a GPU)")
    parser.add_argument("--out", default="benchmarks/results/startup_cpu.json")
    args = parser.parse_args()
    os.environ["JAX_PLATFORMS"] = args.platform  # the timed commands' and this process's own
    rows = []
    with tempfile.TemporaryDirectory(prefix="a3_startup_out_") as out_dir:
        argv = [*args.eval.split(), "--out", out_dir] if args.eval else []
        for spec in args.source:
            label, _, directory = spec.partition("=")
            rows.append(measure(label, Path(directory).resolve(), argv, args.repeats))
    import jax  # noqa: PLC0415  (after the runs: only for the provenance line)
    from a3_jax.provenance import cpu_model  # noqa: PLC0415

    meta = {"machine": f"{os.cpu_count()}-core CPU, "
                       f"{os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES') / 2**30:.0f} GiB, {cpu_model()}",
            "platform": args.platform, "device": jax.devices(args.platform)[0].device_kind,
            "jax": jax.__version__, "python": sys.version.split()[0], "eval": args.eval,
            "date": time.strftime("%Y-%m-%d %H:%M"), "load": round(load(), 1)}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
