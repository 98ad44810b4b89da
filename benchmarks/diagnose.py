"""Why A³ loses to a fixed horizon: per-decision diagnostics of closed-loop A³, per task.

    python benchmarks/diagnose.py --tasks push stack --episodes 8 [--specs a3,a3:cluster_threshold=4] \
        [--seed 0] [--out benchmarks/results/diagnose.json] [--plots benchmarks/results/diagnose]

For each task and A³ spec, one `a3_jax.eval.diagnose.collect` call with the task's bundled policy
(seed s plays the same episodes as `a3 eval`/`benchmarks/main_table.py` with seed s), summarised
over all episodes, the failed and the successful ones (`diagnose.summarize`: plan switches, draft
error against the scripted expert, horizon by phase, pass rates by position, mode structure; see
that module and docs/eval.md). Writes the JSON with provenance, and one figure per task and spec.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import a3_jax
import jax
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from a3_jax import strategies  # noqa: E402
from a3_jax.eval import diagnose  # noqa: E402
from a3_jax.eval.results import file_safe  # noqa: E402
from a3_jax.eval.tasks import load_task  # noqa: E402
from a3_jax.provenance import provenance  # noqa: E402


def figure(summary: dict, title: str, path: Path) -> Path:
    """Four panels: horizon by phase, pass rate by position, draft error by position, dominant size."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    ax = axes[0, 0]
    phases = summary["horizon_by_phase"]
    h = len(phases["free"]["hist"])
    for i, (name, color) in enumerate((("free", "tab:blue"), ("contact", "tab:orange"))):
        hist = np.asarray(phases[name]["hist"], float)
        mean = phases[name]["mean_horizon"]
        label = f"{name} ({phases[name]['decisions']} decisions" + (f", mean {mean:.2f})" if mean else ")")
        ax.bar(np.arange(1, h + 1) + (i - 0.5) * 0.4, hist / max(hist.sum(), 1), width=0.4, color=color,
               label=label)
    ax.set(xlabel="committed horizon l*", ylabel="fraction of decisions", title="horizon by phase")
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    positions = np.arange(h)
    for name, style in (("inv", "--"), ("seq", ":"), ("both", "-")):
        ax.plot(positions, summary["pass_rates"][name], style, marker="o", markersize=3, label=f"V_{name}")
    ax.set(xlabel="position j", ylabel="pass rate", ylim=(0, 1.05), title="verification pass rate by position")
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    error = summary["draft_error"]
    rms = [np.nan if x is None else x for x in error["rms_by_position"]]
    within = [np.nan if x is None else x for x in error["within_delta_by_position"]]
    ax.plot(positions, rms, marker="o", markersize=3, color="tab:red", label="RMS error (σ)")
    ax.set(xlabel="position j (executed)", ylabel="|draft − expert| / σ, RMS", title="draft error vs expert")
    twin = ax.twinx()
    twin.plot(positions, within, marker="s", markersize=3, color="tab:gray", label="within δ")
    twin.set(ylabel="share within δ", ylim=(0, 1.05))
    ax.legend(handles=ax.get_lines() + twin.get_lines(), fontsize=8)
    ax = axes[1, 1]
    sizes = np.asarray(summary["modes"]["dominant_size_hist"], float)
    ax.bar(np.arange(1, len(sizes) + 1), sizes / max(sizes.sum(), 1), color="tab:green")
    ax.set(xlabel="dominant-mode size |c*|", ylabel="fraction of decisions",
           title=f"modes (all singletons: {summary['modes']['all_singletons']:.2f}, "
                 f"plan switches: {summary['switches']['rate'] or 0:.2f})")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def run(task: str, spec: str, episodes: int, seed: int, switch_threshold: float | None) -> dict:
    """One `collect` call; its summaries over all, failed and successful episodes."""
    setup = load_task(task)
    strategy = strategies.parse(spec, setup.policy)
    if not isinstance(strategy, strategies.A3):
        raise SystemExit(f"{spec!r} is not an A³ strategy")
    start = time.perf_counter()
    records = diagnose.collect(setup.env, setup.policy, setup.params, strategy, episodes,
                               jax.random.key(seed), observe=setup.observe)
    seconds = time.perf_counter() - start
    config = strategy.config
    threshold = config.cluster_threshold if switch_threshold is None else switch_threshold
    summaries = {name: diagnose.summarize(diagnose.select(records, mask), threshold=threshold,
                                          delta=config.delta_scale)
                 for name, mask in (("all", np.ones_like(records.success)), ("failed", ~records.success),
                                    ("succeeded", records.success))}
    return {"task": task, "spec": spec, "policy": setup.policy_name, "seconds": seconds,
            "switch_threshold": threshold, "delta": config.delta_scale, **summaries}


def line(row: dict) -> str:
    s = row["all"]
    by_phase = s["horizon_by_phase"]
    mean = {k: "–" if v["mean_horizon"] is None else f"{v['mean_horizon']:.2f}" for k, v in by_phase.items()}
    rate, quartiles = s["switches"]["rate"], s["switches"]["distance_quartiles"]
    return (f"{row['task']:12s} {row['spec']:40s} {100 * s['success_rate']:5.1f} {s['mean_horizon']:5.2f} "
            f"{mean['free']:>5s} {mean['contact']:>5s} {'–' if rate is None else f'{rate:.2f}':>6s} "
            f"{'–' if quartiles is None else f'{quartiles[1]:.1f}':>5s} "
            f"{s['draft_error']['first_rms'] or 0:6.2f} {s['draft_error']['first_within_delta'] or 0:5.2f} "
            f"{s['modes']['all_singletons']:5.2f} {s['modes']['mean_dominant_size']:5.2f}")


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["push", "stack"])
    parser.add_argument("--specs", default="a3", help="comma-separated A³ strategy specs (a3, a3:FIELD=VALUE…)")
    parser.add_argument("--episodes", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--switch-threshold", type=float, default=None,
                        help="plan-switch threshold on D̄ (default: the spec's cluster_threshold ε)")
    parser.add_argument("--out", default="benchmarks/results/diagnose.json")
    parser.add_argument("--plots", default="benchmarks/results/diagnose", help="directory of the PNG figures")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error("--episodes must be ≥ 1")
    rows = []
    print(f"{'task':12s} {'spec':40s} succ%   l*  free  cont switch D̄50 err(0) in-δ0 singl  |c*|")
    for task in args.tasks:
        for spec in args.specs.split(","):
            row = run(task, spec, args.episodes, args.seed, args.switch_threshold)
            rows.append(row)
            print(line(row), flush=True)
            figure(row["all"], f"{task}, {spec}: {args.episodes} episodes, seed {args.seed}",
                   Path(args.plots) / f"{task}__{file_safe(spec)}.png")
    info = provenance(episodes=args.episodes, seed=args.seed, command=" ".join(["python"] + sys.argv))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"format": "a3_jax.diagnose/1", "meta": info, "rows": rows}, indent=1))


if __name__ == "__main__":
    main()
