"""Defaults chosen on evidence: A³ variants on every task, chosen on the even episodes, reported on the odd.

    python benchmarks/sweep.py --out benchmarks/results/sweep_gpu \
        --specs a3,a3-paper,a3:inpainting=guided,a3:mode_scale=decision,a3-released

Reads the results files under `--out` (one per task and strategy, `TASK__SPEC.json`, as
`bash benchmarks/gpu_all.sh sweep` writes them; or one per task with all of them), takes the tasks
that have every variant, and applies `a3_jax.eval.evaluate.choose_on_even`: the variant with the most
successes on the even episodes over those tasks is chosen; the table reports every variant's
success on the odd episodes, which the choice never saw. Writes `sweep.md` and `sweep.json` there.
"""

import argparse
import json
from pathlib import Path

from a3_jax.eval.evaluate import choose_on_even
from a3_jax.eval.run import results_present


def markdown(chosen: str, summary: list[dict], per_task: dict, info: dict) -> str:
    tasks = list(per_task)
    lines = ["# A³ variants: chosen on the even episodes, reported on the odd", "",
             f"Device: {info['device']} ({info['platform']}), jax {info['jax']}, {info['date']}; "
             f"{info['episodes']} episodes per task and variant (even ones choose, odd ones report). "
             f"Chosen: `{chosen}`. Cell: success on the even / odd episodes (%). "
             "Produced by `python benchmarks/sweep.py`.", "",
             "| variant | even successes | odd success (%) | calls/ep (sum over tasks) | " + " | ".join(tasks) + " |",
             "| --- | --- | --- | --- |" + " --- |" * len(tasks)]
    for s in summary:
        odd = 100 * s["odd_successes"] / max(s["odd_episodes"], 1)
        cells = [f"{100 * s['per_task'][t][0]:.1f} / {100 * s['per_task'][t][1]:.1f}" for t in tasks]
        mark = " (chosen)" if s["strategy"] == chosen else ""
        lines.append(f"| `{s['strategy']}`{mark} | {s['even_successes']} | {odd:.1f} | "
                     f"{s['forward_calls']:.1f} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", required=True, help="directory of the results files")
    parser.add_argument("--specs", default="a3,a3-paper,a3:inpainting=guided,a3:mode_scale=decision,a3-released")
    args = parser.parse_args()
    specs, out = args.specs.split(","), Path(args.out)
    per_task, info = results_present(out, specs)
    if not per_task:
        raise SystemExit(f"no task under {out} has results for every one of {specs}")
    chosen, summary = choose_on_even(per_task, specs)
    (out / "sweep.md").write_text(markdown(chosen, summary, per_task, info))
    (out / "sweep.json").write_text(json.dumps({"meta": {k: v for k, v in info.items() if k != "tasks"},
                                                "chosen": chosen, "summary": summary}, indent=1))
    print((out / "sweep.md").read_text())


if __name__ == "__main__":
    main()
