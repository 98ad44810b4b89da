"""The benchmark tables (`a3_jax.eval.tables`) on constructed rows whose verdicts are known."""

import benchmark_scripts
import pytest

from a3_jax.eval import results, tables

INFO = {"device": "cpu", "platform": "cpu", "jax": "0.10", "date": "today", "episodes": 40,
        "tasks": {"push": {"default_horizon": 2}}}


def row(strategy: str, outcomes: str, calls: float, **fields) -> dict:
    low, high = results.wilson_interval(outcomes.count("1"), len(outcomes))
    kind, _, l = strategy.partition(":")
    extra = {"horizon": int(l)} if kind == "fixed" else {}
    return {"strategy": strategy, "kind": kind, **extra, "outcomes": outcomes, "episodes": len(outcomes),
            "success_rate": outcomes.count("1") / len(outcomes), "ci95_low": low, "ci95_high": high,
            "forward_calls": calls, "mean_horizon": 3.0, "nfe_per_episode": 10 * calls, **fields}


def grid() -> list[dict]:
    # fixed:1 best on the even episodes, fixed:3 best over all; fixed:2 (the default) fails 20 of 40.
    return [row("fixed:1", "10" * 20, 40.0),                  # 20 successes, all even
            row("fixed:2", "1" * 20 + "0" * 20, 20.0),        # 20 successes
            row("fixed:3", "1" * 30 + "0" * 10, 14.0)]        # 30 successes


def test_main_table_row_compares_against_the_declared_default_best_and_held_out():
    a3 = row("a3", "1" * 40, 12.0)
    line = tables.main_table_row(grid() + [a3], default_l=2)
    assert line["default"]["strategy"] == "fixed:2"
    assert line["best"]["strategy"] == "fixed:3"
    assert line["held_out"]["strategy"] == "fixed:1"  # 20 even-episode successes
    assert line["vs_default"][0] == "A³ wins"  # 20 discordant pairs, all A³'s
    assert line["vs_default"][1] == pytest.approx(results.mcnemar_p("1" * 40, "1" * 20 + "0" * 20))
    assert line["vs_best"][0] == "A³ wins"      # 10 discordant pairs: p = 2 / 2^10 < 0.05
    assert line["vs_held_out"][0] == "A³ wins"  # odd episodes: A³ 20/20, fixed:1 0/20


def test_main_table_row_ties_on_equal_outcomes():
    a3 = row("a3", "1" * 30 + "0" * 10, 10.0)
    line = tables.main_table_row(grid() + [a3], default_l=3)
    assert line["vs_default"] == ("tie", 1.0)


def test_main_table_row_names_what_is_missing():
    with pytest.raises(ValueError, match="no fixed:5 row"):
        tables.main_table_row(grid() + [row("a3", "1" * 40, 1.0)], default_l=5)
    with pytest.raises(ValueError, match="needs an 'a3-paper' row"):
        tables.main_table_row(grid() + [row("a3", "1" * 40, 1.0)], default_l=2, a3_spec="a3-paper")


def test_main_table_uses_each_task_declared_default_else_half_the_chunk():
    per_task = {"push": grid() + [row("a3", "1" * 40, 12.0)],
                "stack": grid() + [row("a3", "0" * 40, 12.0)]}
    text, verdicts = tables.main_table(per_task, INFO)
    assert verdicts["push"]["default_l"] == 2           # declared in the results meta
    assert verdicts["stack"]["default_l"] == 1          # undeclared: H // 2 with H = 3
    assert verdicts["stack"]["vs_default"][0] == "A³ loses"
    lines = [l for l in text.splitlines() if l.startswith("| push") or l.startswith("| stack")]
    assert len(lines) == 2 and "| 100.0 ± " in lines[0] and "A³ loses" in lines[1]
    assert lines[0].count("|") == text.splitlines()[4].count("|")  # every row fills every column


def test_sweep_table_reports_the_even_choice_on_odd_episodes():
    per_task = {"push": [row("a3", "10" * 20, 10.0), row("a3-paper", "01" * 20, 10.0)]}
    text, chosen, summary = tables.sweep_table(per_task, INFO, ["a3", "a3-paper"])
    assert chosen == "a3"
    assert "`a3` (chosen)" in text and "| 100.0 / 0.0 |" in text and "| 0.0 / 100.0 |" in text
    assert [s["odd_successes"] for s in summary] == [0, 20]


def test_baselines_summary_judges_every_method_and_names_the_best_and_cheapest_tied():
    # a3 40/40; ensemble 39/40 (one discordant pair: tie with a3) at 4x a3's network work; bid 20/40.
    rows = grid() + [row("a3", "1" * 40, 12.0), row("ensemble", "1" * 39 + "0", 48.0),
                     row("bid:weak=none", "1" * 20 + "0" * 20, 20.0)]
    summary = tables.baselines_summary(rows, 2, ["a3", "ensemble", "bid:weak=none"])
    methods = {m["method"]: m for m in summary["methods"]}
    assert list(methods) == ["default (fixed:2)", "best fixed (fixed:3, chosen after the fact)", "a3",
                             "ensemble", "bid:weak=none"]
    assert methods["a3"]["vs_a3"] is None
    assert methods["ensemble"]["vs_a3"][0] == "tie"
    assert methods["bid:weak=none"]["vs_a3"][0] == "A³ wins"
    assert methods["default (fixed:2)"]["vs_a3"][0] == "A³ wins"
    assert summary["best"] == "a3"
    # Tied with a3: a3 (120 NFE) and ensemble (480); fixed:3 (30 of 40) is 10 discordant pairs away.
    assert summary["cheapest_tied"] == "a3"
    with pytest.raises(ValueError, match=r"no rows for \['autohorizon'\]"):
        tables.baselines_summary(rows, 2, ["a3", "autohorizon"])


def test_baselines_table_and_plot(tmp_path):
    from a3_jax.eval import plots

    moh = {**row("moh", "1" * 38 + "00", 10.0), "policy": "push_moh"}  # run with a model of its own
    per_task = {"push": grid() + [row("a3", "1" * 40, 12.0), row("ensemble", "1" * 39 + "0", 48.0), moh]}
    summaries = tables.baselines_summaries(per_task, INFO, ["a3", "ensemble", "moh"])
    text, verdicts = tables.baselines_table(summaries, INFO)
    assert "| ensemble | 97.5 ± " in text and "tie (p = 1.000)" in text
    assert "| moh (policy `push_moh`) | 95.0 ± " in text and "| a3 | 100.0 ± " in text
    assert "`a3` against each method over the 1 tasks (wins / ties / losses): default 1 / 0 / 0" in text
    assert "moh 0 / 1 / 0" in text and verdicts["push"]["methods"][-1]["policy"] == "push_moh"
    assert verdicts["push"]["best"] == "a3" and "outcomes" not in verdicts["push"]["methods"][0]
    path = plots.baselines(summaries, tmp_path / "baselines.png")
    assert path.stat().st_size > 10_000


def test_baselines_table_pools_every_method_over_the_tasks_with_each_tasks_own_default():
    # Per task ensemble loses 4 of 40 episodes A³ solves (p = 0.125, a tie); pooled 8 of 80 (p < 0.01).
    per_task = {task: grid() + [row("a3", "1" * 40, 12.0), row("ensemble", "1" * 36 + "0" * 4, 48.0)]
                for task in ("push", "stack")}
    summaries = tables.baselines_summaries(per_task, INFO, ["a3", "ensemble"])
    assert summaries["push"]["methods"][3]["vs_a3"][0] == "tie"
    pooled = {m["method"]: m for m in tables.pooled_methods(summaries)}
    assert list(pooled) == ["default (each task's)", "best fixed (each task's, chosen after the fact)", "a3", "ensemble"]
    assert pooled["ensemble"]["vs_a3"] == ("A³ wins", pytest.approx(results.mcnemar_p("1" * 80, ("1" * 36 + "0" * 4) * 2)))
    assert pooled["ensemble"]["row"]["episodes"] == 80 and pooled["a3"]["vs_a3"] is None
    # push's default is fixed:2 (declared), stack's H // 2 = 1: each task's own row is pooled.
    assert pooled["default (each task's)"]["row"]["success_rate"] == pytest.approx((20 + 20) / 80)
    text, verdicts = tables.baselines_table(summaries, INFO)
    assert "## All tasks, pooled" in text and "| ensemble | 90.0 ± " in text
    assert verdicts["all"][3]["method"] == "ensemble" and verdicts["all"][3]["vs_a3"][0] == "A³ wins"
    assert "A³ wins (p = 0.008)" in text  # pooled: 8 discordant pairs, all A³'s: p = 2 / 2^8
    one, _ = tables.baselines_table({"push": summaries["push"]}, INFO)
    assert "pooled" not in one  # one task: nothing to pool
    assert "perturbed" not in one.splitlines()[0]
    noisy, _ = tables.baselines_table({"push": summaries["push"]}, {**INFO, "perturb": "noise:0.02"})
    assert noisy.splitlines()[0] == "# Every commitment rule on one harness, observations perturbed by `noise:0.02`"


def test_tiny_p_values_read_as_a_bound():
    assert tables._judged(("A³ wins", 2e-5)) == "A³ wins (p < 0.001)"
    assert tables._judged(("tie", 0.0421)) == "tie (p = 0.042)" and tables._judged(("tie", None)) == "tie (p = –)"


def test_pooled_rows_keep_the_episodes_paired_and_weight_the_horizon_by_decisions():
    push = row("a3", "1100", 10.0, episodes=4, mean_horizon=2.0)
    stack = row("a3", "10", 30.0, episodes=2, mean_horizon=6.0)
    all_tasks = tables.pooled([push, stack])
    assert all_tasks["outcomes"] == "110010" and all_tasks["episodes"] == 6
    assert all_tasks["success_rate"] == pytest.approx(3 / 6)
    assert all_tasks["forward_calls"] == pytest.approx((40 + 60) / 6)
    assert all_tasks["mean_horizon"] == pytest.approx((2 * 40 + 6 * 60) / 100)  # per decision, not per task
    assert all_tasks["nfe_per_episode"] == pytest.approx((400 + 600) / 6)


def test_paired_table_judges_every_method_against_the_first_per_task_and_pooled():
    # Per task 10 discordant episodes split 8:2 (a tie), pooled 16:4 (p = 0.012: the first wins).
    first = row("a3", "1" * 8 + "0" * 2 + "1" * 10, 5.0, episodes=20, policy="moh_model")
    other = row("moh", "0" * 8 + "1" * 2 + "1" * 10, 8.0, episodes=20, policy="moh_model")
    text, out = tables.paired_table({"push": [first, other], "stack": [first, other]}, INFO)
    assert out["push"][1]["vs_first"][0] == "tie" and out["push"][0]["vs_first"] is None
    assert out["all tasks"][1]["vs_first"] == ("A³ wins", pytest.approx(results.mcnemar_p("1" * 16 + "0" * 4,
                                                                                        "0" * 16 + "1" * 4)))
    assert out["all tasks"][1]["vs_first"][1] < 0.05
    assert text.startswith("# `a3` against `moh`\n\nPolicy: `moh_model`, per task.") and text.count("| all tasks |") == 1
    # Methods on different policies: each label names its own, task by task.
    on = {task: {**first, "policy": task} for task in ("push", "stack")}
    text, _ = tables.paired_table({task: [on[task], other] for task in on}, INFO)
    assert text.startswith("# `a3` (policy `push`, `stack`) against `moh` (policy `moh_model`)\n\nDevice:")


def test_baselines_script_tables_the_runs_of_one_perturbation_into_files_of_their_own(tmp_path, monkeypatch):
    import json
    import sys

    from a3_jax.eval.run import results_name

    meta = {"device": "cpu", "platform": "cpu", "jax": "0.10", "date": "today", "episodes": 40, "default_horizon": 2}
    for perturb, a3_outcomes in ((None, "1" * 40), ("noise:0.02", "1" * 30 + "0" * 10)):
        results.write(tmp_path / f"{results_name('push', ['fixed-grid', 'a3'], perturb)}.json",
                      {**meta, "perturb": perturb or ""}, grid() + [row("a3", a3_outcomes, 12.0)], None)
    results.write(tmp_path / f"{results_name('push', ['ensemble'], 'noise:0.02')}.json",
                  {**meta, "perturb": "noise:0.02"}, [row("ensemble", "1" * 39 + "0", 48.0)], None)
    script = benchmark_scripts.load("baselines")
    monkeypatch.setattr(sys, "argv", ["baselines.py", "--out", str(tmp_path), "--specs", "a3,ensemble",
                                      "--tasks", "push", "--perturb", "noise:0.02"])
    script.main()
    table = json.loads((tmp_path / "baselines_noise-0.02.json").read_text())
    assert table["meta"]["perturb"] == "noise:0.02" and (tmp_path / "baselines_noise-0.02.png").exists()
    a3 = next(m for m in table["tasks"]["push"]["methods"] if m["method"] == "a3")
    assert a3["success_rate"] == 0.75  # the perturbed run's A³, not the clean one's
    assert not (tmp_path / "baselines.md").exists()  # the clean runs lack ensemble: no clean table
    monkeypatch.setattr(sys, "argv", ["baselines.py", "--out", str(tmp_path), "--specs", "a3,ensemble",
                                      "--tasks", "push"])
    with pytest.raises(SystemExit, match="no task under .* has results for the fixed grid"):
        script.main()
    # Both settings: each one's table, and robustness.md side by side.
    results.write(tmp_path / f"{results_name('push', ['ensemble'], None)}.json", meta,
                  [row("ensemble", "1" * 40, 48.0)], None)
    monkeypatch.setattr(sys, "argv", ["baselines.py", "--out", str(tmp_path), "--specs", "a3,ensemble",
                                      "--tasks", "push", "--perturb", "none,noise:0.02"])
    script.main()
    assert (tmp_path / "baselines.md").exists() and (tmp_path / "baselines_noise-0.02.md").exists()
    robust = json.loads((tmp_path / "robustness.json").read_text())
    assert list(robust["settings"]) == ["", "noise:0.02"] and robust["tasks"] == ["push"]
    a3_rates = [next(m for m in rows if m["method"] == "a3")["success_rate"] for rows in robust["settings"].values()]
    assert a3_rates == [1.0, 0.75]
    assert "| none | `noise:0.02` |" in (tmp_path / "robustness.md").read_text()


def test_robustness_table_sets_each_perturbations_pooled_rows_side_by_side():
    def setting(a3_outcomes):
        per_task = {task: grid() + [row("a3", a3_outcomes, 12.0), row("ensemble", "1" * 20 + "0" * 20, 48.0)]
                    for task in ("push", "stack")}
        return tables.baselines_summaries(per_task, INFO, ["a3", "ensemble"])

    text, pooled = tables.robustness_table({"": setting("1" * 40), "stale:2": setting("1" * 20 + "0" * 20)}, INFO)
    line = next(l for l in text.splitlines() if l.startswith("| ensemble"))
    # Clean: A³ 80/80 against ensemble's 40/80, all 40 discordant pairs A³'s; stale: the same outcomes, a tie.
    assert line.count("A³ wins (p < 0.001)") == 1 and "tie (p = 1.000)" in line
    assert "| **a3** | 100.0 ± " in text and "| none | `stale:2` |" in text
    assert [m["method"] for m in pooled["stale:2"]][2:] == ["a3", "ensemble"]
    assert pooled["stale:2"][2]["success_rate"] == 0.5
    with pytest.raises(ValueError, match="not have the same tasks and methods"):
        tables.robustness_table({"": setting("1" * 40), "mask:0.1": {"push": setting("1" * 40)["push"]}}, INFO)


def test_baselines_script_fills_untimed_rows_from_measured_decision_latency(tmp_path, monkeypatch):
    import json
    import sys

    from a3_jax.eval.run import results_name

    meta = {"device": "gpu0", "platform": "gpu", "jax": "0.11", "date": "today", "episodes": 40,
            "default_horizon": 2, "policy": "push"}
    timed_a3 = results.with_latency(row("a3", "1" * 40, 12.0), 0.5)  # a run that was timed keeps its own
    results.write(tmp_path / f"{results_name('push', ['fixed-grid', 'a3'], None)}.json", meta,
                  grid() + [timed_a3], None)
    results.write(tmp_path / f"{results_name('push', ['ensemble'], None)}.json", meta,
                  [row("ensemble", "1" * 39 + "0", 48.0)], None)
    latency = {"meta": {"device": "NVIDIA H100", "platform": "gpu", "date": "2026-12-25 05:00:00"},
               "latency_s": {"push": {"fixed:1": 0.002, "fixed:2": 0.002, "ensemble": 0.003, "a3": 0.01}}}
    (tmp_path / "decision_latency.json").write_text(json.dumps(latency))
    script = benchmark_scripts.load("baselines")
    monkeypatch.setattr(sys, "argv", ["baselines.py", "--out", str(tmp_path), "--specs", "a3,ensemble",
                                      "--tasks", "push"])
    script.main()
    methods = {m["method"]: m for m in json.loads((tmp_path / "baselines.json").read_text())["tasks"]["push"]["methods"]}
    assert methods["ensemble"]["inference_s_per_episode"] == pytest.approx(0.003 * 48.0)
    assert methods["default (fixed:2)"]["inference_s_per_episode"] == pytest.approx(0.002 * 20.0)
    assert methods["a3"]["inference_s_per_episode"] == pytest.approx(0.5 * 12.0)
    best = next(m for name, m in methods.items() if name.startswith("best fixed"))
    assert best["strategy"] == "fixed:3" and best["inference_s_per_episode"] is None  # not in the file
    text = (tmp_path / "baselines.md").read_text()
    assert "measured apart on NVIDIA H100" in text and "| 0.144 |" in text
    # --latency none: the column as the runs wrote it.
    monkeypatch.setattr(sys, "argv", ["baselines.py", "--out", str(tmp_path), "--specs", "a3,ensemble",
                                      "--tasks", "push", "--latency", "none"])
    script.main()
    methods = {m["method"]: m for m in json.loads((tmp_path / "baselines.json").read_text())["tasks"]["push"]["methods"]}
    assert methods["ensemble"]["inference_s_per_episode"] is None
    assert "measured apart" not in (tmp_path / "baselines.md").read_text()
    monkeypatch.setattr(sys, "argv", ["baselines.py", "--out", str(tmp_path), "--specs", "a3,ensemble",
                                      "--tasks", "push", "--latency", str(tmp_path / "missing.json")])
    with pytest.raises(SystemExit, match="no such file"):
        script.main()
