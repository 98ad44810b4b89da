"""Closed-loop success of every bundled policy at every fixed horizon l = 1 … H.

For each task: `evaluate_task(task, ["fixed-grid"], episodes=N)` (every l on the same N episodes),
then the best fixed horizon, its success, and the whole curve (success and forward calls against l),
written to `benchmarks/results/policies.json`. The curve should show the paper's trade-off:
forward calls fall as l grows, success eventually falls too.

    python benchmarks/policies.py --episodes 64
"""

import argparse
import json
from pathlib import Path

import a3_jax  # noqa: F401  (sets the XLA:CPU flags before JAX starts)

from a3_jax import envs
from a3_jax.eval import results
from a3_jax.eval.evaluate import best_fixed, meta
from a3_jax.eval.run import evaluate_task


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--tasks", default=None, help="comma-separated (default: every registered task)")
    parser.add_argument("--out", default="benchmarks/results/policies.json")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    tasks = args.tasks.split(",") if args.tasks else list(envs.names())
    out = Path(args.out)
    report = {"meta": meta(episodes=args.episodes, seed=args.seed), "tasks": {}}
    for task in tasks:
        path = evaluate_task(task, ["fixed-grid"], episodes=args.episodes, seed=args.seed,
                             out_dir=out.parent / "policies", timing=False, progress=lambda line: None)
        rows = results.read(path)["rows"]
        best = best_fixed(rows)
        report["tasks"][task] = {
            "policy": results.read(path)["meta"]["policy"],
            "best_fixed_horizon": int(best["strategy"].split(":")[1]),
            "best_success_rate": best["success_rate"],
            "curve": [{k: r[k] for k in ("strategy", "success_rate", "ci95_low", "ci95_high",
                                         "forward_calls", "mean_steps")} for r in rows],
        }
        curve = " ".join(f"{100 * r['success_rate']:.0f}" for r in rows)
        print(f"{task:20s} best l={report['tasks'][task]['best_fixed_horizon']:>2} "
              f"({100 * best['success_rate']:.1f} %); success by l: {curve}", flush=True)
        out.write_text(json.dumps(report, indent=1))  # rewritten per task: a cut-off run keeps its rows


if __name__ == "__main__":
    main()
