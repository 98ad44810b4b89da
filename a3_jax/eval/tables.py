"""The Markdown tables of the benchmarks, built from results rows: the main table, the A³ sweep,
every method side by side (the baselines, and pooled under each perturbation: robustness), and
methods of separate runs paired episode by episode.

The numbers come from `a3_jax.eval.evaluate` (verdicts, the best and held-out fixed horizons,
`choose_on_even`); this module only assembles them per task and formats them, so
`benchmarks/main_table.py` and `benchmarks/sweep.py` are argparse + one call + one file.
"""

from a3_jax.eval import results
from a3_jax.eval.evaluate import best_fixed, choose_on_even, default_verdict, held_out_verdict, verdict


def default_horizon(info: dict, task: str, horizon: int) -> int:
    """The policy's declared default horizon from the task's results meta (files without it: H/2).

    Args:
      info: a table's provenance (`run.results_present`), with each task's meta under `tasks`.
      task: the task's name.
      horizon: the policy's chunk length H (the number of fixed-horizon rows).
    """
    declared = info.get("tasks", {}).get(task, {}).get("default_horizon")
    return int(declared) if declared else max(1, horizon // 2)


def main_table_row(rows: list[dict], default_l: int, a3_spec: str = "a3") -> dict:
    """One task's line of the main table: A³ against the default, the best and the held-out fixed l.

    Args:
      rows: the task's results rows: the A³ row named `a3_spec` and the fixed grid `fixed:1…H`.
      default_l: the policy's default horizon, fixed in advance (the paper's "Original").
      a3_spec: the A³ row's strategy name.

    Returns:
      A dict of the rows compared (`a3`, `default`, `best`, `held_out` or None) and the verdicts
      (`vs_default`, `vs_best`, `vs_held_out`: `(verdict, p)` or None; p is None without outcomes).
    """
    fixed = sorted((r for r in rows if results.fixed_horizon(r) is not None), key=results.fixed_horizon)
    a3 = next((r for r in rows if r["strategy"] == a3_spec), None)
    if a3 is None or not fixed:
        raise ValueError(f"the main table needs an {a3_spec!r} row and the fixed grid; got "
                         f"{[r['strategy'] for r in rows]}")
    default = next((r for r in fixed if results.fixed_horizon(r) == default_l), None)
    if default is None:
        raise ValueError(f"no fixed:{default_l} row (the default horizon) among "
                         f"{[r['strategy'] for r in fixed]}")
    best = best_fixed(fixed)
    held = held_out_verdict(rows, a3=a3_spec)
    return {"a3": a3, "default": default, "best": best, "fixed": fixed,
            "held_out": None if held is None else next(r for r in fixed if r["strategy"] == held[2]),
            "vs_default": default_verdict(rows, default_l, a3=a3_spec),
            "vs_best": verdict(a3, best), "vs_held_out": None if held is None else held[:2]}


def _pct(row: dict) -> str:
    return f"{100 * row['success_rate']:.1f} ± {50 * (row['ci95_high'] - row['ci95_low']):.1f}"


def _judged(result: tuple | None) -> str:
    if result is None:
        return "–"
    p = result[1]
    return f"{result[0]} ({'p = –' if p is None else 'p < 0.001' if p < 0.001 else f'p = {p:.3f}'})"


def main_table(per_task: dict[str, list[dict]], info: dict, a3_spec: str = "a3",
               produced_by: str = "python benchmarks/main_table.py") -> tuple[str, dict]:
    """The main table in Markdown, and its verdicts per task (for the JSON beside it).

    Args:
      per_task: each task's results rows (`run.results_present`).
      info: their merged provenance, each task's meta under `info["tasks"]`.
      a3_spec: which A³ row the table reports.
      produced_by: the command the table's caption names.

    Returns:
      `(markdown, {task: {default_l, best_l, held_out_l, vs_default, vs_best, vs_held_out}})`.
    """
    lines = ["# Main table: A³ against the default horizon and the fixed-horizon grid", "",
             f"Device: {info['device']} ({info['platform']}), jax {info['jax']}, {info['date']}; "
             f"{info['episodes']} episodes per cell, every strategy on the same episodes; "
             "success ± half-width of the 95 % Wilson interval. A³ = `" + a3_spec + "`. Default = the "
             "execution horizon the policy declares in advance (the paper's \"Original\"). Best "
             "fixed = the l with the highest success on this task (ties: fewer calls); choosing it after "
             "the fact favours fixed. Verdicts: win/loss when the exact paired McNemar test on the same "
             "episodes gives p < 0.05 (p shown), else tie; without per-episode outcomes (p = –), when "
             "the 95 % intervals do not overlap. Held out: l chosen on the even episodes, A³ against it "
             "on the odd ones (same test). NFE/ep: velocity evaluations per episode (network work). "
             f"Produced by `{produced_by}`.", "",
             "| task | default l | its success | its calls/ep | A³ success | A³ mean l* | A³ calls/ep | "
             "A³ NFE/ep (default's) | vs default | best fixed l: success, calls/ep | vs best | "
             "held out: l, verdict | fixed-grid success l=1…H |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    verdicts = {}
    for task, rows in per_task.items():
        horizon = sum(results.fixed_horizon(r) is not None for r in rows)
        line = main_table_row(rows, default_horizon(info, task, horizon), a3_spec)
        a3, default, best, held = line["a3"], line["default"], line["best"], line["held_out"]
        verdicts[task] = {"default_l": results.fixed_horizon(default), "best_l": results.fixed_horizon(best),
                          "held_out_l": None if held is None else results.fixed_horizon(held),
                          **{k: line[k] for k in ("vs_default", "vs_best", "vs_held_out")}}
        held_cell = "–" if held is None else f"{results.fixed_horizon(held)}, {_judged(line['vs_held_out'])}"
        grid = " / ".join(f"{100 * r['success_rate']:.0f}" for r in line["fixed"])
        lines.append(
            f"| {task} | {results.fixed_horizon(default)} | {_pct(default)} | {default['forward_calls']:.1f} | "
            f"{_pct(a3)} | {a3['mean_horizon']:.2f} | {a3['forward_calls']:.1f} | "
            f"{a3['nfe_per_episode']:.0f} ({default['nfe_per_episode']:.0f}) | {_judged(line['vs_default'])} | "
            f"{results.fixed_horizon(best)}: {_pct(best)}, {best['forward_calls']:.1f} | "
            f"{_judged(line['vs_best'])} | {held_cell} | {grid} |")
    return "\n".join(lines) + "\n", verdicts


def sweep_table(per_task: dict[str, list[dict]], info: dict, specs: list[str]) -> tuple[str, str, list[dict]]:
    """A³ variants chosen on the even episodes and reported on the odd (`choose_on_even`), in Markdown.

    Returns:
      `(markdown, chosen spec, per-variant summary)`.
    """
    chosen, summary = choose_on_even(per_task, specs)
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
    return "\n".join(lines) + "\n", chosen, summary


def baselines_summary(rows: list[dict], default_l: int, specs: list[str], a3_spec: str = "a3",
                      alpha: float = 0.05) -> dict:
    """One task's methods side by side: the default and best fixed horizons and every `specs` row,
    each against A³ on the same episodes, and which method is best and which is cheapest among
    those that tie with it.

    Args:
      rows: the task's results rows: the fixed grid `fixed:1…H` and one row per name in `specs`
        (`a3_spec` among them).
      default_l: the policy's default horizon.
      specs: the compared strategies' names, in the table's order.
      a3_spec: the reference every method is judged against.
      alpha: the paired test's level.

    Returns:
      `{"methods": [{"method", "row", "vs_a3": (verdict from A³'s side, p) or None}], "best": name,
      "cheapest_tied": name}`: best = highest success; cheapest tied = the fewest network evaluations
      per episode among the methods whose paired test against the best gives p ≥ alpha.
    """
    by_name = {r["strategy"]: r for r in rows}
    missing = [s for s in specs if s not in by_name]
    if missing:
        raise ValueError(f"no rows for {missing} among {sorted(by_name)}")
    line = main_table_row(rows, default_l, a3_spec)
    methods = [(f"default (fixed:{default_l})", line["default"]),
               (f"best fixed (fixed:{results.fixed_horizon(line['best'])}, chosen after the fact)", line["best"])]
    methods += [(s, by_name[s]) for s in specs]
    a3 = by_name[a3_spec]
    out = [{"method": name, "row": row, "vs_a3": None if row is a3 else verdict(a3, row, alpha)}
           for name, row in methods]
    best = max(out, key=lambda m: (m["row"]["success_rate"], -m["row"]["nfe_per_episode"]))
    tied = [m for m in out if m is best or verdict(m["row"], best["row"], alpha)[0] == "tie"]
    cheapest = min(tied, key=lambda m: m["row"]["nfe_per_episode"])
    return {"methods": out, "best": best["method"], "cheapest_tied": cheapest["method"]}


def baselines_summaries(per_task: dict[str, list[dict]], info: dict, specs: list[str],
                        a3_spec: str = "a3") -> dict[str, dict]:
    """`baselines_summary` of every task, each at its policy's declared default horizon."""
    return {task: baselines_summary(rows, default_horizon(info, task, sum(results.fixed_horizon(r) is not None
                                                                          for r in rows)), specs, a3_spec)
            for task, rows in per_task.items()}


def pooled_methods(summaries: dict[str, dict], a3_spec: str = "a3", alpha: float = 0.05) -> list[dict]:
    """Each method's rows over every task as one (`pooled`; the default and the best fixed horizon are
    each task's own), with A³'s paired verdict on the concatenated episodes: [{"method", "row", "vs_a3"}]."""
    tasks = list(summaries.values())
    names = ["default (each task's)", "best fixed (each task's, chosen after the fact)"]
    names += [m["method"] for m in tasks[0]["methods"][2:]]
    rows = [pooled([t["methods"][i]["row"] for t in tasks]) for i in range(len(names))]
    a3 = rows[[m["method"] for m in tasks[0]["methods"]].index(a3_spec)]
    return [{"method": n, "row": r, "vs_a3": None if r is a3 else verdict(a3, r, alpha)} for n, r in zip(names, rows)]


def _pooled_section(methods: list[dict], num_tasks: int, a3_spec: str) -> list[str]:
    lines = ["## All tasks, pooled", "", f"Every episode of the {num_tasks} tasks as one sample (paired: the "
             "same episodes in the same order for every method); l* weighted by decisions.", "",
             "| method | success (%) | l* | calls/ep | NFE/ep | " f"`{a3_spec}` vs it |",
             "| --- | --- | --- | --- | --- | --- |"]
    for m in methods:
        r = m["row"]
        own = f" (policy `{r['policy']}`)" if r.get("policy") else ""
        lines.append(f"| {m['method']}{own} | {_pct(r)} | {r['mean_horizon']:.2f} | {r['forward_calls']:.1f} | "
                     f"{r['nfe_per_episode']:.0f} | {_judged(m['vs_a3'])} |")
    return lines + [""]


def _pooled_verdicts(methods: list[dict]) -> list[dict]:
    return [{"method": m["method"], "vs_a3": m["vs_a3"],
             **{k: m["row"].get(k) for k in ("success_rate", "ci95_low", "ci95_high", "mean_horizon",
                                             "forward_calls", "nfe_per_episode")}}
            for m in methods]


def baselines_table(summaries: dict[str, dict], info: dict, a3_spec: str = "a3",
                    produced_by: str = "python benchmarks/baselines.py") -> tuple[str, dict]:
    """Every method on every task, in Markdown: per task one row per method (success ± 95 % half-width,
    mean committed horizon, forward calls, network evaluations and inference time per episode, the
    paired verdict of A³ against it), then, for several tasks, every method pooled over them
    (`pooled_methods`), then which method is best where and at what cost.

    Args:
      summaries: `baselines_summaries`.
      info: the results' merged provenance; its `perturb`, where set, names the observation
        perturbation the runs were under (in the title).

    Returns:
      `(markdown, {task: the summary with each method's numbers but not its per-episode outcomes,
      and "all": the pooled rows when there are several tasks})`.
    """
    perturb = info.get("perturb")
    lines = ["# Every commitment rule on one harness" + (f", observations perturbed by `{perturb}`" if perturb else ""), "",
             f"Device: {info['device']} ({info['platform']}), jax {info['jax']}, {info['date']}; "
             f"{info['episodes']} episodes per cell, every method on the same episodes. Success ± half-width "
             "of the 95 % Wilson interval; l* = mean committed horizon; calls and NFE (velocity evaluations, "
             "the network work) per episode; inference = policy seconds per episode where timed"
             f"{' (' + info['inference'] + ')' if info.get('inference') else ''}. Verdict: "
             f"`{a3_spec}` against the method, exact paired McNemar test, win/loss at p < 0.05. "
             f"Produced by `{produced_by}`.", ""]
    verdicts = {}
    for task, summary in summaries.items():
        lines += [f"## {task}", "", "| method | success (%) | l* | calls/ep | NFE/ep | inference (s/ep) | "
                  f"`{a3_spec}` vs it |", "| --- | --- | --- | --- | --- | --- | --- |"]
        for m in summary["methods"]:
            r = m["row"]
            timed = r.get("inference_s_per_episode")
            own = f" (policy `{r['policy']}`)" if r.get("policy") else ""
            lines.append(f"| {m['method']}{own} | {_pct(r)} | {r['mean_horizon']:.2f} | {r['forward_calls']:.1f} | "
                         f"{r['nfe_per_episode']:.0f} | {'–' if timed is None else f'{timed:.3f}'} | "
                         f"{'–' if m['vs_a3'] is None else _judged(m['vs_a3'])} |")
        lines += ["", f"Best: {summary['best']}; the cheapest method tied with it: "
                  f"{summary['cheapest_tied']}.", ""]
        verdicts[task] = {"best": summary["best"], "cheapest_tied": summary["cheapest_tied"],
                          "methods": [{"method": m["method"], "vs_a3": m["vs_a3"],
                                       **{k: m["row"].get(k) for k in ("strategy", "policy", "success_rate", "ci95_low",
                                                                       "ci95_high", "mean_horizon", "forward_calls",
                                                                       "nfe_per_episode", "inference_s_per_episode")}}
                                      for m in summary["methods"]]}
    if len(summaries) > 1:
        methods = pooled_methods(summaries, a3_spec)
        lines += _pooled_section(methods, len(summaries), a3_spec)
        verdicts["all"] = _pooled_verdicts(methods)
    lines += ["## Where each method is best", "", "| task | best | cheapest tied with the best |",
              "| --- | --- | --- |"]
    lines += [f"| {task} | {s['best']} | {s['cheapest_tied']} |" for task, s in summaries.items()]
    counts = {}
    for s in summaries.values():
        for m in s["methods"]:
            if m["vs_a3"] is not None:
                tally = counts.setdefault(m["method"].split(" (")[0], {"A³ wins": 0, "tie": 0, "A³ loses": 0})
                tally[m["vs_a3"][0]] += 1
    lines += ["", f"`{a3_spec}` against each method over the {len(summaries)} tasks (wins / ties / losses): "
              + "; ".join(f"{name} {t['A³ wins']} / {t['tie']} / {t['A³ loses']}" for name, t in counts.items())
              + "."]
    return "\n".join(lines) + "\n", verdicts


def robustness_table(settings: dict[str, dict[str, dict]], info: dict, a3_spec: str = "a3",
                     produced_by: str = "python benchmarks/baselines.py") -> tuple[str, dict]:
    """Every method pooled over the same tasks under each observation perturbation, side by side: how
    much of each method's success a perturbation takes, and whether A³ keeps its standing.

    Args:
      settings: perturbation spec ("" for none) → its `baselines_summaries`, each over the same tasks
        and the same methods in the same order.
      info: the results' merged provenance.

    Returns:
      `(markdown, {setting: the pooled rows, as the "all" entry of `baselines_table`'s JSON})`; a row
      per method, a column per setting, each cell success ± 95 % half-width · l* · calls/episode ·
      A³'s paired verdict on the setting's pooled episodes. ValueError when the settings' tasks or
      methods differ.
    """
    pooled_by = {label: pooled_methods(s, a3_spec) for label, s in settings.items()}
    shapes = {label: (list(settings[label]), [m["method"] for m in methods]) for label, methods in pooled_by.items()}
    if len({repr(shape) for shape in shapes.values()}) > 1:
        raise ValueError(f"the settings do not have the same tasks and methods: {shapes}")
    tasks, _ = next(iter(shapes.values()))
    labels = [f"`{label}`" if label else "none" for label in settings]
    lines = ["# Every commitment rule under observation perturbations", "",
             f"Device: {info['device']} ({info['platform']}), jax {info['jax']}, {info['date']}; "
             f"{info['episodes']} episodes per cell on each of {len(tasks)} tasks ({', '.join(tasks)}), pooled: "
             "every method on the same episodes in every column (the perturbations change only what the "
             "policy sees). Cell: success ± half-width of the 95 % Wilson interval · mean l* · calls/episode · "
             f"`{a3_spec}`'s exact paired McNemar verdict against the method (win/loss at p < 0.05). Per task: "
             f"each column's `baselines_P.md`. Produced by `{produced_by}`.", "",
             "| method | " + " | ".join(labels) + " |", "| --- |" + " --- |" * len(labels)]
    for i, method in enumerate(m["method"] for m in next(iter(pooled_by.values()))):
        cells = []
        for methods in pooled_by.values():
            m = methods[i]
            verdict_text = "" if m["vs_a3"] is None else f" · {_judged(m['vs_a3'])}"
            cells.append(f"{_pct(m['row'])} · {m['row']['mean_horizon']:.2f} · {m['row']['forward_calls']:.1f}"
                         + verdict_text)
        lines.append(f"| {'**' + method + '**' if method == a3_spec else method} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n", {label: _pooled_verdicts(m) for label, m in zip(settings, pooled_by.values())}


def pooled(rows: list[dict]) -> dict:
    """One method's rows of several tasks as one row over all their episodes: outcomes concatenated
    in the given order (so two methods pooled over the same tasks stay paired), success and its
    Wilson interval over all episodes, calls and NFE per episode averaged over episodes, and the mean
    committed horizon weighted by the decisions (episodes × calls per episode) of each task."""
    episodes = [r["episodes"] for r in rows]
    n, successes = sum(episodes), sum(round(r["success_rate"] * e) for r, e in zip(rows, episodes))
    low, high = results.wilson_interval(successes, n)
    decisions = [r["forward_calls"] * e for r, e in zip(rows, episodes)]
    outcomes = "".join(r.get("outcomes") or "" for r in rows)
    return {"strategy": rows[0]["strategy"], "policy": rows[0].get("policy"), "episodes": n,
            "success_rate": successes / n, "ci95_low": low, "ci95_high": high,
            "mean_horizon": sum(r["mean_horizon"] * d for r, d in zip(rows, decisions)) / sum(decisions),
            "forward_calls": sum(decisions) / n,
            "nfe_per_episode": sum(r["nfe_per_episode"] * e for r, e in zip(rows, episodes)) / n,
            "outcomes": outcomes if len(outcomes) == n else None}


def paired_table(per_task: dict[str, list[dict]], info: dict,
                 produced_by: str = "python benchmarks/paired.py") -> tuple[str, dict]:
    """Methods side by side on the same episodes, each judged against the first: per task and over
    every task pooled (`pooled`), success ± 95 % half-width, mean committed horizon, calls and NFE per
    episode, and the exact paired McNemar verdict of the first method against each other one.

    Args:
      per_task: `run.paired_methods`: each task's rows, the reference first, each with its `policy`.
      info: their merged provenance.

    Returns:
      `(markdown, {task or "all": [{strategy, policy, success_rate, …, "vs_first": (verdict, p)}]})`.
    """
    def names(column):
        return ", ".join(f"`{p}`" for p in dict.fromkeys(r["policy"] for r in column))

    columns = list(zip(*per_task.values()))
    shared = len({names(c) for c in columns}) == 1  # every method on the same policy of each task
    labels = [f"`{c[0]['strategy']}`" + ("" if shared else f" (policy {names(c)})") for c in columns]
    lines = [f"# {labels[0]} against {', '.join(labels[1:])}", "",
             (f"Policy: {names(columns[0])}, per task. " if shared else "") +
             f"Device: {info['device']} ({info['platform']}), jax {info['jax']}, {info['date']}; "
             f"{info['episodes']} episodes per cell, every method on the same episodes. Cell: success ± "
             "half-width of the 95 % Wilson interval · mean l* · calls/episode · NFE/episode · the verdict "
             "of the first method against this one (exact paired McNemar test, win/loss at p < 0.05; "
             "\"A³ wins\" reads: the first method wins). "
             "All tasks: every episode of every task, pooled and paired. "
             f"Produced by `{produced_by}`.", "",
             "| task | " + " | ".join(labels) + " |", "| --- |" + " --- |" * len(labels)]
    out = {}
    for task, rows in [*per_task.items(), ("all tasks", [pooled(list(c)) for c in columns])]:
        first = rows[0]
        judged = [None] + [verdict(first, r) for r in rows[1:]]
        cells = [f"{_pct(r)} · {r['mean_horizon']:.2f} · {r['forward_calls']:.1f} · {r['nfe_per_episode']:.0f}"
                 + ("" if v is None else f" · {_judged(v)}") for r, v in zip(rows, judged)]
        lines.append(f"| {task} | " + " | ".join(cells) + " |")
        out[task] = [{**{k: r.get(k) for k in ("strategy", "policy", "success_rate", "ci95_low", "ci95_high",
                                                "mean_horizon", "forward_calls", "nfe_per_episode")},
                      "vs_first": v} for r, v in zip(rows, judged)]
    return "\n".join(lines) + "\n", out
