"""Per-decision latency of every method of a baselines table, measured apart from its untimed runs.

    python benchmarks/decision_latency.py --out benchmarks/results/baselines_gpu \
        --specs a3,ensemble,autohorizon,bid:weak=none,a3:checks=invariance
    python benchmarks/baselines.py --out benchmarks/results/baselines_gpu --specs ...   # fills the column

A table's evaluations run many processes at once with `--no-timing` (timing needs the device to
itself), so their inference column is empty. This fills it: for every (policy, strategy) pair the
table's rows name (`results_present`, the fixed grid and `--specs`, as `baselines.py` reads them),
the median wall time of one decision at batch 1 (`a3_jax.eval.latency.decision_latency`: jitted,
warmed up, synced, a fresh key per repeat) on the first observation of the task's first episode,
one pair after the other in this one process. A dynamic variant runs its nominal task's policy, so
the pair is measured once, on the first task that has it. Writes `decision_latency.json` under
`--out` (after each pair, so a stopped run keeps what it measured): `{"meta": {provenance,
repeats}, "latency_s": {policy: {strategy: seconds}}}`;
`baselines.py` multiplies each row's forward calls per episode by its pair's latency. The latency
of a decision does not depend on the observation's values, so one file serves every perturbation
column of the same runs.
"""

import argparse
import json
import time
from pathlib import Path

import jax

from a3_jax import strategies
from a3_jax.eval.latency import LATENCY_JSON, decision_latency
from a3_jax.eval.run import results_present, table_tasks
from a3_jax.eval.tasks import load_task
from a3_jax.provenance import provenance


def pairs(out: Path, specs: list[str], tasks: list[str] | None) -> dict[tuple[str, str], str]:
    """`{(policy, strategy): the first task whose rows name it}` over the table's rows under `out`."""
    per_task, info = results_present(out, ["fixed-grid", *specs], tasks)
    if not per_task:
        raise SystemExit(f"no task under {out} has results for the fixed grid and every one of {specs}")
    found = {}
    for task, rows in per_task.items():
        for row in rows:
            found.setdefault((row.get("policy") or info["tasks"][task]["policy"], row["strategy"]), task)
    return found


def measure(found: dict[tuple[str, str], str], repeats: int, progress=print,
            save=lambda latency: None) -> dict[str, dict[str, float]]:
    """`{policy: {strategy: median seconds a decision}}` for each pair of `found`, on its task;
    `save(latency)` after each pair (a run stopped early keeps what it measured)."""
    latency, setups = {}, {}
    for (policy, name), task in found.items():
        if (task, policy) not in setups:
            setup = load_task(task, policy=policy)
            obs = setup.env.reset(jax.random.key(0)).obs
            setups[task, policy] = setup, setup.observe(obs)
        setup, obs = setups[task, policy]
        start = time.perf_counter()
        seconds = decision_latency(strategies.parse(name, setup.policy), setup.params, obs,
                                   jax.random.key(1), repeats=repeats)
        latency.setdefault(policy, {})[name] = seconds
        progress(f"{policy:12s} {name:28s} {1e3 * seconds:9.2f} ms  ({time.perf_counter() - start:.1f} s with compiling)")
        save(latency)
    return latency


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="the results folder of the table (written there too)")
    parser.add_argument("--specs", required=True, help="the methods besides the fixed grid, as for baselines.py")
    parser.add_argument("--tasks", default=None, help="comma-separated tasks (default: the MJX suite's)")
    parser.add_argument("--repeats", type=int, default=20, help="timed decisions per pair (default 20)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be ≥ 1")
    path, meta = Path(args.out) / LATENCY_JSON, provenance(repeats=args.repeats)
    found = pairs(Path(args.out), args.specs.split(","), table_tasks(args.tasks))
    print(f"{len(found)} (policy, strategy) pairs to time")
    measure(found, args.repeats,
            save=lambda latency: path.write_text(json.dumps({"meta": meta, "latency_s": latency}, indent=1)))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
