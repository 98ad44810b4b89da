"""The figures people look at, from a results file: the success/forward-calls trade-off, committed
horizon over an episode with contact phases marked, and the horizon histogram; and, over several
files, success against inference delay.

Rows are told apart by their recorded strategy kind and horizon (`results.fixed_horizon`), not by
parsing their names."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import matplotlib.ticker  # noqa: E402
from matplotlib.transforms import Bbox  # noqa: E402
import numpy as np  # noqa: E402

from a3_jax.eval import results  # noqa: E402

EPISODE_ENVS = 4
"""Traced environments drawn in the episode plot."""


def _save(fig, path: str | Path, dpi: int = 110, rect: tuple | None = None) -> Path:
    """Lays out `fig` (within `rect` of the figure, if given), writes it to `path` (creating its
    folder), closes it; returns the path."""
    fig.tight_layout(rect=rect)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def heading(meta: dict) -> str:
    """What a figure shows, for its title: task, perturbation and episodes per strategy, e.g.
    `push, perturbation noise:0.02, 64 episodes` (`no perturbation` for an empty spec, `perturbation
    not recorded` where the key is missing, as in files written without it)."""
    perturb = meta.get("perturb")
    perturbation = ("perturbation not recorded" if perturb is None
                    else f"perturbation {perturb}" if perturb else "no perturbation")
    return f"{meta.get('task') or '?'}, {perturbation}, {meta.get('episodes', '?')} episodes"


def rows_meta(rows: list[dict]) -> dict:
    """Task, perturbation and episode count as `heading` reads them, from rows (their fields)."""
    meta = {key: rows[0][key] for key in ("task", "perturb") if rows and key in rows[0]}
    counts = list(dict.fromkeys(r["episodes"] for r in rows if "episodes" in r))
    return {**meta, "episodes": " / ".join(map(str, counts)) if counts else "?"}


def _place_labels(ax, points, texts, obstacles, **style) -> list:
    """Annotates each data point with its text at the first of a few offsets where the label stays
    inside the axes and overlaps neither an earlier label nor an obstacle (display bboxes); a label
    with no free offset is left out. Labels take no part in the layout, so laying the figure out
    again does not move the axes under them. Returns the annotations drawn."""
    renderer = ax.figure.canvas.get_renderer()
    frame = ax.get_window_extent(renderer)
    offsets = ((4, 4), (4, -11), (-11, 4), (-11, -11), (6, 12), (6, -18))
    placed, boxes = [], list(obstacles)
    for point, text in zip(points, texts):
        for offset in offsets:
            note = ax.annotate(text, point, textcoords="offset points", xytext=offset, **style)
            note.set_in_layout(False)
            box = note.get_window_extent(renderer)
            inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
            if inside and not any(box.overlaps(other) for other in boxes):
                placed.append(note)
                boxes.append(box)
                break
            note.remove()
    return placed


def tradeoff(rows: list[dict], path: Path, title: str = "") -> Path:
    """Success rate (± 95 % CI) against forward calls per episode: the fixed-horizon curve, labelled
    by l, and where each adaptive strategy lands (the paper's Fig. 3).

    Adaptive strategies are hollow stars drawn under the fixed curve, so a fixed point they land on
    stays visible; horizon labels that would overlap each other, the legend or a star are left out.
    The default title is `heading` of the rows."""
    fig, ax = plt.subplots(figsize=(6, 4))
    fixed = sorted((r for r in rows if results.fixed_horizon(r) is not None), key=results.fixed_horizon)
    if fixed:
        x = [r["forward_calls"] for r in fixed]
        y = [100 * r["success_rate"] for r in fixed]
        err = [[100 * (r["success_rate"] - r["ci95_low"]) for r in fixed],
               [100 * (r["ci95_high"] - r["success_rate"]) for r in fixed]]
        ax.errorbar(x, y, yerr=err, marker="o", color="tab:gray", capsize=2, label="fixed horizon l", zorder=3)
    adaptive_colors = [c for i, c in enumerate(plt.get_cmap("tab10").colors) if i != 7]  # 7 is the grey
    stars, bars_at = [], []  # each adaptive strategy's star and its error bar's ends: labels keep off
    for i, r in enumerate(r for r in rows if results.fixed_horizon(r) is None):
        color = adaptive_colors[(i + 3) % len(adaptive_colors)]  # red first, as A³ always was
        bars = ax.errorbar([r["forward_calls"]], [100 * r["success_rate"]],
                           yerr=[[100 * (r["success_rate"] - r["ci95_low"])],
                                 [100 * (r["ci95_high"] - r["success_rate"])]],
                           marker="*", markersize=14, markerfacecolor="none", markeredgewidth=1.5,
                           color=color, capsize=3, zorder=2,
                           label=f"{r['strategy']} (mean l = {r['mean_horizon']:.1f})")
        stars.append(bars.lines[0])
        bars_at.append([(r["forward_calls"], 100 * r[end]) for end in ("ci95_low", "ci95_high")])
    ax.set_xscale("log")
    ax.xaxis.set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax.xaxis.set_minor_formatter(matplotlib.ticker.ScalarFormatter())
    ax.tick_params(axis="x", which="minor", labelsize=7)
    ax.set_xlabel("forward calls per episode")
    ax.set_ylabel("success rate (%)")
    ax.set_title(title or f"{heading(rows_meta(rows))}: success vs forward calls", fontsize=9)
    ax.grid(alpha=0.3)
    legend = ax.legend(fontsize=8, loc="best")
    if fixed:
        fig.tight_layout()  # labels are placed in display space: lay out first
        renderer = fig.canvas.get_renderer()
        obstacles = ([legend.get_window_extent(renderer)] + [s.get_window_extent(renderer) for s in stars]
                     + [Bbox(ax.transData.transform(ends)).padded(4) for ends in bars_at])
        _place_labels(ax, list(zip(x, y)), [str(results.fixed_horizon(r)) for r in fixed], obstacles,
                      fontsize=8, color="tab:gray")
    return _save(fig, path, dpi=120)


def horizon_over_episode(trace: dict, horizon: int, path: Path, title: str = "",
                         max_envs: int = EPISODE_ENVS, labels: list[str] | None = None) -> Path:
    """Committed horizon at each decision over an episode, contact-critical phases shaded; one row
    per traced environment, named by `labels` (default: `env ID`)."""
    h_all = np.asarray(trace["horizon"])
    phase_all, active_all = np.asarray(trace["phase"]), np.asarray(trace["active"])
    count = min(max_envs, len(h_all))
    fig, axes = plt.subplots(count, 1, figsize=(7, 1.6 * count + 0.6), sharex=True, squeeze=False)
    labels = labels or [f"env {int(i)}" for i in trace["env_ids"]]
    for ax, h, phase, active, label in zip(axes[:, 0], h_all, phase_all, active_all, labels):
        steps = np.arange(len(h))
        live = int(active.sum())
        contact = (phase == 1) & active
        ax.fill_between(steps, 0, horizon + 0.5, where=contact, step="post", color="tab:orange",
                        alpha=0.25, linewidth=0, label="contact-critical phase")
        made = (h > 0) & active
        executed = np.minimum(h[made], live - steps[made])  # the episode may end mid-commitment
        ax.bar(steps[made], h[made], width=executed, align="edge", color="tab:blue", alpha=0.35,
               edgecolor="tab:blue", label="committed prefix")
        ax.plot(steps[made], h[made], "o", color="tab:blue", markersize=3)
        ax.axvline(live, color="k", linewidth=0.8, linestyle=":")
        ax.set_ylim(0, horizon + 0.5)
        ax.set_ylabel(f"{label}\nl*", fontsize=8)
    # Outside the axes, right of the top one: inside it would cover the data.
    axes[0, 0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    axes[-1, 0].set_xlabel("control step")
    fig.suptitle(title or "committed horizon over an episode", fontsize=10)
    return _save(fig, path, dpi=120)


def horizon_histogram(rows: list[dict], path: Path, title: str = "") -> Path:
    """How often each horizon 1 … H was committed, per adaptive strategy."""
    adaptive = [r for r in rows if results.fixed_horizon(r) is None]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    width = 0.8 / max(1, len(adaptive))
    for i, r in enumerate(adaptive):
        hist = np.asarray(r["horizon_hist"], float)
        ax.bar(np.arange(1, len(hist) + 1) + i * width - 0.4 + width / 2, hist / max(hist.sum(), 1),
               width=width, label=r["strategy"])
    ax.set_xlabel("committed horizon l*")
    ax.set_ylabel("fraction of decisions")
    ax.set_title(title or f"{heading(rows_meta(rows))}: committed horizons", fontsize=9)
    ax.legend(fontsize=8)
    return _save(fig, path, dpi=120)


def success_vs_delay(rows: list[dict], path: Path, title: str = "") -> Path:
    """Success rate (± 95 % CI) against the inference delay d, one line per strategy kind, one panel
    per task (in the rows' order), every panel on the same d axis (ticks at every d measured, so a
    task measured at fewer delays reads on the others' scale). Rows carry `task`, `strategy`, `kind`
    and `delay` (0 where absent: rows of runs without delay)."""
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    delays = sorted({r.get("delay", 0) for r in rows})
    fig, axes = plt.subplots(1, len(tasks), figsize=(3.2 * len(tasks) + 0.8, 3.4), sharey=True, squeeze=False)
    colors = {"fixed": "tab:gray", "rtc": "tab:blue", "a3": "tab:red"}
    for ax, task in zip(axes[0], tasks):
        mine = [r for r in rows if r["task"] == task]
        for name in dict.fromkeys(r["strategy"] for r in mine):
            line = sorted((r for r in mine if r["strategy"] == name), key=lambda r: r.get("delay", 0))
            d = [r.get("delay", 0) for r in line]
            y = np.array([100 * r["success_rate"] for r in line])
            err = [y - [100 * r["ci95_low"] for r in line], [100 * r["ci95_high"] for r in line] - y]
            ax.errorbar(d, y, yerr=err, marker="o", capsize=3, label=name,
                        color=colors.get(line[0].get("kind")))
        ax.set_title(task, fontsize=9)
        ax.set_xlabel("inference delay d (control steps)")
        ax.set_xticks(delays)
        ax.set_xlim(delays[0] - 0.5, delays[-1] + 0.5)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0, 0].set_ylabel("success rate (%)")
    fig.suptitle(title or "success vs inference delay", fontsize=10)
    return _save(fig, path, dpi=120)


def plot_results(path: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """Draws every figure a results file supports next to it (or into `out_dir`); returns the PNGs."""
    path = Path(path)
    payload = results.read(path)
    out = Path(out_dir) if out_dir else path.parent
    out.mkdir(parents=True, exist_ok=True)
    stem, rows = path.stem, payload["rows"]
    name = heading({**rows_meta(rows), **payload["meta"]})  # the meta's word where it has one
    made = [tradeoff(rows, out / f"{stem}_tradeoff.png", f"{name}: success vs forward calls")]
    if any(results.fixed_horizon(r) is None for r in rows):
        made.append(horizon_histogram(rows, out / f"{stem}_horizons.png", f"{name}: committed horizons"))
    for strategy, trace in payload.get("traces", {}).items():
        shown = min(EPISODE_ENVS, len(trace["env_ids"]))
        made.append(horizon_over_episode(trace, payload["meta"]["horizon"],
                                         out / f"{stem}_{results.file_safe(strategy)}_episode.png",
                                         f"{name} ({shown} shown): {strategy} horizon over an episode"))
    return made


def diagnosis(summary: dict, title: str, path: Path) -> Path:
    """The figure of a `diagnose.summarize` summary: four panels, horizon by phase, pass rate by
    position, draft error against the expert by position, dominant-mode size."""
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
    return _save(fig, path)


def learning_curve(curve: dict, path: Path, title: str = "") -> Path:
    """Success against training steps (`learning.checkpoint_curve`): each strategy's success (the
    grid: its best l and the policy's default) with 95 % intervals, the validation loss on a twin axis."""
    steps = [p["step"] for p in curve["points"]]
    fig, ax = plt.subplots(figsize=(7, 4))
    names = dict.fromkeys(r["strategy"] for p in curve["points"] for r in p["rows"]
                          if results.fixed_horizon(r) is None)
    series = {name: [next(r for r in p["rows"] if r["strategy"] == name) for p in curve["points"]]
              for name in names}
    if any(results.fixed_horizon(r) is not None for r in curve["points"][0]["rows"]):
        series["best fixed l"] = [max((r for r in p["rows"] if results.fixed_horizon(r) is not None),
                                      key=lambda r: r["success_rate"]) for p in curve["points"]]
    for name, rows in series.items():
        rate = np.array([r["success_rate"] for r in rows])
        low = np.array([r["ci95_low"] for r in rows])
        high = np.array([r["ci95_high"] for r in rows])
        ax.errorbar(steps, 100 * rate, yerr=100 * np.stack([rate - low, high - rate]), marker="o",
                    capsize=3, label=name)
        if name == "best fixed l":
            for step, r in zip(steps, rows):
                ax.annotate(f"l={results.fixed_horizon(r)}", (step, 100 * r["success_rate"]),
                            textcoords="offset points", xytext=(0, -14), ha="center", fontsize=7)
    ax.set(xlabel="optimiser steps", ylabel="success (%)", ylim=(0, 105))
    losses = [(p["step"], p["val_loss"]) for p in curve["points"] if p["val_loss"] is not None]
    if losses:
        twin = ax.twinx()
        twin.plot(*zip(*losses), "--", color="tab:gray", label="validation loss")
        twin.set(ylabel="validation loss")
        handles = ax.get_legend_handles_labels()[0] + twin.get_legend_handles_labels()[0]
        ax.legend(handles=handles, loc="lower right", fontsize=8)
    else:
        ax.legend(loc="lower right", fontsize=8)
    ax.set_title(title or f"{curve['task']}: {curve['episodes']} episodes per point", fontsize=10)
    return _save(fig, path)


def baselines(summaries: dict[str, dict], path: Path, title: str = "") -> Path:
    """Success (± 95 % CI) against network evaluations per episode, one panel per task, every method
    of a `tables.baselines_summary` a marker and colour of its own, one legend for all panels."""
    tasks = list(summaries)
    cols = min(3, len(tasks))
    rows_n = -(-len(tasks) // cols)
    fig, axes = plt.subplots(rows_n, cols, figsize=(4.2 * cols, 3.2 * rows_n + 0.8), squeeze=False)
    names = list(dict.fromkeys(m["method"].split(" (")[0] for s in summaries.values() for m in s["methods"]))
    colors = dict(zip(names, plt.get_cmap("tab20").colors))
    markers = dict(zip(names, "ov^<>sDpP*hX" * 2))
    for ax, task in zip(axes.flat, tasks):
        for m in summaries[task]["methods"]:
            r, name = m["row"], m["method"].split(" (")[0]
            ax.errorbar([r["nfe_per_episode"]], [100 * r["success_rate"]],
                        yerr=[[100 * (r["success_rate"] - r["ci95_low"])], [100 * (r["ci95_high"] - r["success_rate"])]],
                        marker=markers[name], color=colors[name], capsize=2, linestyle="none", label=name)
        ax.set_xscale("log")
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())  # within a decade they overlap
        ax.set(title=task, xlabel="network evaluations per episode", ylabel="success (%)")
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(tasks):]:
        ax.axis("off")
    handles = {label: h for ax in axes.flat for h, label in zip(*ax.get_legend_handles_labels())}
    fig.legend(handles.values(), handles.keys(), loc="lower center", ncol=min(6, len(handles)), fontsize=8)
    fig.suptitle(title or "success against network work, every method", fontsize=10)
    return _save(fig, path, rect=(0, 0.08 + 0.02 * (len(handles) // 6), 1, 0.97))
