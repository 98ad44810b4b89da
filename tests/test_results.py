"""eval/results.py and eval/plots.py: summaries, atomic versioned files, figures."""

import json
import math

import numpy as np
import pytest

from a3_jax import strategies
from a3_jax.eval import plots, results
from a3_jax.eval.rollout import EpisodeStats
from toy_env import PointPolicy
import benchmark_scripts


def named(name: str):
    """The strategy value of `name` on a policy of H = 5."""
    return strategies.parse(name, PointPolicy(horizon=5))


def stats(n=10, wins=7, h=5):
    rng = np.random.default_rng(0)
    decisions = rng.integers(1, 10, n)
    counts = np.zeros((n, h), int)
    for i, d in enumerate(decisions):
        counts[i] = np.bincount(rng.integers(0, h, d), minlength=h)
    return EpisodeStats(np.arange(n) < wins, rng.integers(5, 30, n), decisions,
                        (counts * np.arange(1, h + 1)).sum(1), decisions * 30, counts, np.zeros(n, int))


def test_wilson_interval_known_values():
    lo, hi = results.wilson_interval(7, 10)
    assert abs(lo - 0.3968) < 1e-3 and abs(hi - 0.8922) < 1e-3
    assert results.wilson_interval(0, 20)[0] == 0.0 and results.wilson_interval(20, 20)[1] == 1.0
    for n in (1, 7, 100, 1000):
        for wins in {0, 1, n // 3, n - 1, n}:
            lo, hi = results.wilson_interval(wins, n)
            assert lo <= wins / n <= hi


def test_summarize_and_split():
    s = stats()
    row = results.summarize(s, named("a3"), task="push")
    assert row["success_rate"] == 0.7 and row["episodes"] == 10
    assert (row["strategy"], row["kind"], row["config"]) == ("a3", "a3", {})
    assert row["mean_horizon"] == pytest.approx(s.horizon_sum.sum() / s.decisions.sum())
    assert row["forward_calls"] == pytest.approx(s.decisions.mean())
    assert sum(row["horizon_hist"]) == s.decisions.sum()
    parts = results.split_by(s, np.arange(10) % 2 + 1)
    assert sorted(parts) == [1, 2] and parts[1].success.shape == (5,)
    assert row["outcomes"] == "1111111000"  # episode order
    assert results.summarize(parts[1], named("fixed:1"))["outcomes"] == "11110"  # episodes 0, 2, 4, 6, 8
    timed = results.with_latency(row, 0.002)
    assert timed["inference_s_per_episode"] == pytest.approx(0.002 * row["forward_calls"])


def test_episodes_stopped_as_failures_are_reported_with_their_reason():
    from a3_jax.eval.rollout import NONFINITE_ACTION

    s = stats(wins=0)
    clean = results.summarize(s, named("a3"))
    assert clean["failures"] == {} and clean["failed_episodes"] == 0
    assert "stopped" not in results.table([clean])
    failure = np.zeros(10, int)
    failure[[2, 7]] = NONFINITE_ACTION
    row = results.summarize(s._replace(failure=failure), named("a3"), task="push")
    assert row["failures"] == {"nonfinite_action": [2, 7]} and row["failed_episodes"] == 2
    assert results.table([row]).splitlines()[-1] == (
        "a3: 2 of 10 episodes stopped as failures (nonfinite_action: 2, episodes 2, 7)")
    assert results.rows_csv([row]).splitlines()[1].split(",")[results.CSV_FIELDS.index("failed_episodes")] == "2"
    assert results.failure_note({"strategy": "a3", "episodes": 3}) == ""  # rows of older files


def _mcnemar_reference(a, b):
    """Brute force: the two-sided exact binomial test on the discordant episodes, by enumeration."""
    only_a = sum(1 for x, y in zip(a, b) if x > y)
    d = only_a + sum(1 for x, y in zip(a, b) if x < y)
    probs = [math.comb(d, k) * 0.5**d for k in range(d + 1)]
    observed = probs[only_a]
    return min(1.0, sum(q for q in probs if q <= observed * (1 + 1e-12)))


def test_mcnemar_known_values_and_reference():
    assert results.mcnemar_p("1" * 6, "0" * 6) == pytest.approx(2 / 64)  # 6 discordant, all one way
    assert results.mcnemar_p("1" * 9 + "0", "0" * 9 + "1") == pytest.approx(2 * 11 / 1024)
    assert results.mcnemar_p("1100", "1100") == 1.0  # no discordant episodes: no evidence
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(1, 60))
        a, b = ("".join(rng.choice(["0", "1"], n, p=[1 - q, q])) for q in rng.uniform(0.2, 0.9, 2))
        assert results.mcnemar_p(a, b) == pytest.approx(_mcnemar_reference(a, b), rel=1e-9)
        assert results.mcnemar_p(a, b) == pytest.approx(results.mcnemar_p(b, a))
    with pytest.raises(ValueError, match="not paired"):
        results.mcnemar_p("10", "101")


def test_rows_record_the_strategy_and_older_rows_are_read_from_their_names():
    for name, fields in [("fixed:5", {"kind": "fixed", "horizon": 5, "num_steps": 10}),
                         ("fixed:2:num_steps=3", {"kind": "fixed", "horizon": 2, "num_steps": 3}),
                         ("a3", {"kind": "a3", "config": {}}),
                         ("a3-paper", {"kind": "a3", "config": {"temperature": 2.0, "cluster_threshold": 1.0,
                                                                "mode_scale": "fixed"}}),
                         ("a3:inpainting=guided", {"kind": "a3", "config": {"inpainting": "guided"}})]:
        row = results.summarize(stats(), named(name))
        assert row["strategy"] == name and {k: row[k] for k in fields} == fields
        old = {k: v for k, v in row.items() if k not in ("kind", "horizon", "num_steps", "config")}
        for r in (row, old):  # a row as written now, and as files written before kept it
            assert results.kind(r) == fields["kind"]
            assert results.fixed_horizon(r) == fields.get("horizon")
    assert results.kind({"strategy": "something-else"}) is None
    assert results.fixed_horizon({"strategy": "something-else"}) is None
    csv_head = results.rows_csv([results.summarize(stats(), named("fixed:5"))]).splitlines()
    assert csv_head[0].endswith(",kind,horizon") and csv_head[1].endswith(",fixed,5")


def test_files_are_complete_or_absent(tmp_path, monkeypatch):
    rows = [results.summarize(stats(), named("a3"), task="push", perturb="")]
    path = results.write(tmp_path / "r.json", {"task": "push", "horizon": 5}, rows)
    assert results.read(path)["rows"][0]["strategy"] == "a3"
    assert (tmp_path / "r.csv").read_text().splitlines()[0].startswith("task,perturb,strategy")
    (tmp_path / "plain.txt").write_text("")  # what `open` gives under this umask, not owner-only
    assert path.stat().st_mode & 0o777 == (tmp_path / "plain.txt").stat().st_mode & 0o777
    assert (tmp_path / "r.csv").stat().st_mode & 0o777 == path.stat().st_mode & 0o777

    def broken(*args, **kwargs):
        raise KeyboardInterrupt  # the evaluation is interrupted while writing

    monkeypatch.setattr(json, "dumps", broken)
    with pytest.raises(KeyboardInterrupt):
        results.write(tmp_path / "new.json", {}, rows)
    assert not (tmp_path / "new.json").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".new.json")]
    monkeypatch.undo()
    (tmp_path / "bad.json").write_text(json.dumps({"format": "other"}))
    with pytest.raises(ValueError, match="format"):
        results.read(tmp_path / "bad.json")


def test_plots_are_drawn(tmp_path):
    rows = [results.summarize(stats(wins=w), named(f"fixed:{l}"), task="push") for l, w in ((1, 9), (3, 8), (5, 5))]
    rows.append(results.summarize(stats(wins=9), named("a3"), task="push"))
    t = 30
    trace = {"env_ids": [0, 1], "horizon": np.tile([3, 0, 0], (2, 10)),
             "phase": (np.arange(t) > 15)[None].repeat(2, 0).astype(int), "active": np.ones((2, t), bool)}
    path = results.write(tmp_path / "res.json", {"task": "push", "horizon": 5}, rows, {"a3": trace})
    made = plots.plot_results(path)
    assert len(made) == 3 and all(p.exists() and p.stat().st_size > 1000 for p in made)
    print(results.table(rows))
    # Rows of files written before rows recorded kind and horizon: told apart by their names.
    old = [{k: v for k, v in r.items() if k not in ("kind", "horizon", "num_steps", "config")} for r in rows]
    path = results.write(tmp_path / "old.json", {"task": "push", "horizon": 5}, old, {"a3": trace})
    assert [p.name for p in plots.plot_results(path)] == [p.name.replace("res", "old") for p in made]


def test_every_adaptive_strategy_is_drawn_and_option_names_make_plain_file_names(tmp_path, monkeypatch):
    names = ["a3", "a3-released", "a3:delta_scale=0.5", "a3:max_horizon=1", "a3:num_samples=16"]
    rows = [results.summarize(stats(wins=5), named("fixed:1"), task="push")]
    rows += [results.summarize(stats(wins=w), named(name), task="push") for w, name in enumerate(names, 3)]
    trace = {"env_ids": [0], "horizon": np.tile([3, 0, 0], (1, 10)), "phase": np.zeros((1, 30), int),
             "active": np.ones((1, 30), bool)}
    path = results.write(tmp_path / "res.json", {"task": "push", "horizon": 5}, rows,
                         {"a3:delta_scale=0.5": trace})
    legends = []
    monkeypatch.setattr(plots.plt, "close", lambda fig: legends.append(
        [t.get_text() for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]))
    made = plots.plot_results(path)
    assert all(any(text.startswith(name + " (") for text in legends[0]) for name in names)
    assert (tmp_path / "res_a3-delta_scale-0.5_episode.png") in made


def test_tables_take_provenance_from_the_results_files_not_the_building_machine(tmp_path):
    from a3_jax.eval.run import merged_meta, results_name, results_present

    rows = [{"strategy": "a3", "success_rate": 1.0}]
    for task, device, date in [("reach", "NVIDIA H100 80GB HBM3", "2026-01-02 10:00:00"),
                               ("push", "NVIDIA H200", "2026-01-01 09:00:00")]:
        meta = {"device": device, "platform": "gpu", "jax": "0.11.2", "a3_jax": "0.1.0", "episodes": 1000,
                "date": date}
        results.write(tmp_path / f"{results_name(task, ['a3'], None)}.json", meta, rows, None)
    per_task, info = results_present(tmp_path, ["a3"])
    assert list(per_task) == ["reach", "push"]  # registry order
    assert info["device"] == "NVIDIA H100 80GB HBM3 / NVIDIA H200" and info["platform"] == "gpu"
    assert info["episodes"] == "1000" and info["date"] == "2026-01-01 09:00:00 … 2026-01-02 10:00:00"
    assert info["tasks"]["push"]["device"] == "NVIDIA H200"
    assert merged_meta([{"date": "d"}])["date"] == "d"
    assert results_present(tmp_path / "none", ["a3"]) == ({}, {**merged_meta([]), "tasks": {}})
    # One file per strategy (parallel runs) joins into the task's rows; a task missing one is left out.
    for spec in ("a3", "fixed-grid"):
        results.write(tmp_path / "split" / f"{results_name('stack', [spec], None)}.json",
                      {"episodes": 10}, [{"strategy": spec}], None)
    results.write(tmp_path / "split" / f"{results_name('push', ['a3'], None)}.json", {}, rows, None)
    per_task, _ = results_present(tmp_path / "split", ["a3", "fixed-grid"])
    assert per_task == {"stack": [{"strategy": "a3"}, {"strategy": "fixed-grid"}]}


def test_a_table_joins_a_group_of_baselines_run_beside_the_main_file(tmp_path):
    from a3_jax.eval.run import results_name, results_paths, results_present

    def write(task, specs, rows, perturb=None, date="2026-01-01"):
        path = tmp_path / f"{results_name(task, specs, perturb)}.json"
        results.write(path, {"strategies": specs, "episodes": 4, "date": date}, rows, None)
        return path

    main = write("metaworld/reach-v3", ["fixed-grid", "a3"], [{"strategy": "fixed:1"}, {"strategy": "a3"}])
    group = write("metaworld/reach-v3", ["ensemble", "a3"], [{"strategy": "ensemble"}, {"strategy": "a3", "x": 1}],
                  date="2026-01-02")
    write("metaworld/reach-v3", ["autohorizon"], [{"strategy": "autohorizon"}], perturb="noise-0.02")
    assert results_paths(tmp_path, "metaworld/reach-v3", ["fixed-grid", "a3", "ensemble"]) == [main, group]
    per_task, info = results_present(tmp_path, ["fixed-grid", "a3", "ensemble"], ["metaworld/reach-v3"])
    assert per_task["metaworld/reach-v3"] == [{"strategy": "fixed:1"}, {"strategy": "a3"}, {"strategy": "ensemble"}]
    assert info["date"] == "2026-01-01 … 2026-01-02"  # both files' metas merged, not the first's alone
    # A method run with a policy of its own (MoH's model) is labelled with it; the others are not.
    results.write(tmp_path / f"{results_name('metaworld/reach-v3', ['moh'], None)}.json",
                  {"episodes": 4, "policy": "mt10_moh"}, [{"strategy": "moh"}], None)
    for path in (main, group):
        meta = results.read(path)["meta"]
        results.write(path, {**meta, "policy": "mt10"}, results.read(path)["rows"], None)
    rows = results_present(tmp_path, ["fixed-grid", "a3", "moh"], ["metaworld/reach-v3"])[0]["metaworld/reach-v3"]
    assert {"strategy": "moh", "policy": "mt10_moh"} in rows and {"strategy": "a3"} in rows
    # A strategy only a perturbed run has is missing: the task is left out, not joined across settings.
    assert results_present(tmp_path, ["a3", "autohorizon"], ["metaworld/reach-v3"])[0] == {}


def test_a_table_of_perturbed_runs_takes_only_that_perturbations_files(tmp_path):
    from a3_jax.eval.run import results_name, results_paths, results_present

    def write(specs, perturb=None, delay=0):
        path = tmp_path / f"{results_name('push', specs, perturb, delay)}.json"
        results.write(path, {"episodes": 4, "perturb": perturb or ""},
                      [{"strategy": s, "perturb": perturb} for s in specs], None)
        return path

    clean, noisy = write(["fixed-grid", "a3"]), write(["fixed-grid", "a3"], "noise:0.02")
    ensemble = write(["ensemble"], "noise:0.02")
    write(["ensemble"], "mask:0.3")
    write(["ensemble"], "noise:0.02", delay=2)  # a delayed run under the same perturbation is another setting
    assert results_paths(tmp_path, "push", ["fixed-grid", "a3", "ensemble"], "noise:0.02") == [noisy, ensemble]
    rows = results_present(tmp_path, ["fixed-grid", "a3", "ensemble"], perturb="noise:0.02")[0]["push"]
    assert [r["strategy"] for r in rows] == ["fixed-grid", "a3", "ensemble"]
    assert {r["perturb"] for r in rows} == {"noise:0.02"}
    assert results_paths(tmp_path, "push", ["a3"]) == [clean]  # unperturbed by default
    assert results_present(tmp_path, ["a3", "ensemble"])[0] == {}  # ensemble ran only under perturbations
    assert results_present(tmp_path, ["a3", "ensemble"], perturb="stale:3")[0] == {}


def test_reproducibility_counts_the_episodes_two_runs_disagree_on(tmp_path):
    module = benchmark_scripts.load("reproducibility")
    first = stats(wins=7)
    second = first._replace(success=np.array([1, 1, 1, 1, 1, 1, 0, 1, 0, 0], bool))  # episodes 6, 7 flipped
    paths = [results.write(tmp_path / f"run{i}.json", {"seed": 0}, [results.summarize(s, named("a3")),
                                                                    results.summarize(first, named("fixed:1"))])
             for i, s in enumerate([first, second])]
    table = module.compare([str(p) for p in paths])
    assert table["a3"] == {"episodes": 10, "success": [0.7, 0.7], "differing": [0, 2]}
    assert table["fixed:1"]["differing"] == [0, 0]
    short = results.write(tmp_path / "short.json", {}, [results.summarize(stats(n=8), named("a3"))])
    with pytest.raises(SystemExit, match="different numbers of episodes"):
        module.compare([str(paths[0]), str(short)])
    # A setting the second tree names otherwise is compared under the first file's name.
    spelled = results.write(tmp_path / "spelled.json", {}, [results.summarize(second, named("a3:mode_scale=decision"))])
    assert module.compare([str(paths[0]), str(spelled)], {"a3": "a3:mode_scale=decision"})["a3"]["differing"] == [0, 2]
    with pytest.raises(SystemExit, match="no strategy"):
        module.compare([str(paths[0]), str(spelled)])


def crowded_rows(h=10, perturb="noise:0.02"):
    """A fixed grid whose horizons l ≥ 4 land on one point (more labels than free offsets around
    it) and an A³ row landing exactly on fixed:3."""
    rows = []
    for l in range(1, h + 1):
        row = results.summarize(stats(n=64), strategies.parse(f"fixed:{l}", PointPolicy(horizon=h)),
                                task="push", perturb=perturb)
        rate = 0.9 - 0.05 * min(l, 4)
        rows.append({**row, "forward_calls": 50 / min(l, 4), "success_rate": rate, "ci95_low": rate - 0.05,
                     "ci95_high": rate + 0.05})
    a3 = results.summarize(stats(n=64), strategies.parse("a3", PointPolicy(horizon=h)), task="push",
                           perturb=perturb)
    keep = ("forward_calls", "success_rate", "ci95_low", "ci95_high")
    return rows + [{**a3, **{k: rows[2][k] for k in keep}}]


def drawn_figures(monkeypatch):
    """The figures `plots` closes, kept open for inspection (drawn, so extents are final)."""
    figures = []
    monkeypatch.setattr(plots.plt, "close", figures.append)
    return figures


def test_tradeoff_labels_do_not_overlap_and_the_a3_star_hides_no_fixed_point(tmp_path, monkeypatch):
    figures = drawn_figures(monkeypatch)
    plots.tradeoff(crowded_rows(), tmp_path / "t.png")
    fig = figures[0]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    ax = fig.axes[0]
    labels = [t for t in ax.texts if t.get_visible()]
    boxes = [t.get_window_extent(renderer) for t in labels]
    assert 3 <= len(labels) < 10 and labels[0].get_text() == "1"  # crowded: some are left out
    assert all(t.get_text() in {str(l) for l in range(1, 11)} for t in labels)
    assert not any(a.overlaps(b) for i, a in enumerate(boxes) for b in boxes[i + 1:])
    legend = ax.get_legend().get_window_extent(renderer)
    stars = [line for line in ax.lines if line.get_marker() == "*"]
    assert not any(box.overlaps(legend) or box.overlaps(stars[0].get_window_extent(renderer)) for box in boxes)
    frame = ax.get_window_extent(renderer)
    assert all(frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1 for b in boxes)
    dots = [line for line in ax.lines if line.get_marker() == "o"]
    assert len(stars) == 1 and len(dots) == 1
    assert stars[0].get_markerfacecolor() == "none" and dots[0].get_zorder() > stars[0].get_zorder()


def test_every_plot_title_names_task_perturbation_and_episodes(tmp_path, monkeypatch):
    rows = crowded_rows()
    t = 30
    trace = {"env_ids": [0, 1], "horizon": np.tile([3, 0, 0], (2, 10)),
             "phase": (np.arange(t) > 15)[None].repeat(2, 0).astype(int), "active": np.ones((2, t), bool)}
    meta = {"task": "push", "perturb": "noise:0.02", "episodes": 64, "horizon": 10}
    path = results.write(tmp_path / "res.json", meta, rows, {"a3": trace})
    figures = drawn_figures(monkeypatch)
    assert len(plots.plot_results(path)) == 3
    titles = [fig.axes[0].get_title() for fig in figures[:2]] + [figures[2]._suptitle.get_text()]
    for title in titles:
        assert "push" in title and "perturbation noise:0.02" in title and "64 episodes" in title, title
    assert "2 shown" in titles[2] and "a3" in titles[2]
    # The default titles, from the rows alone, say the same.
    figures.clear()
    plots.tradeoff(rows, tmp_path / "t.png")
    plots.horizon_histogram(rows, tmp_path / "h.png")
    assert all("push, perturbation noise:0.02, 64 episodes" in f.axes[0].get_title() for f in figures)
    assert plots.heading({"task": "reach", "perturb": "", "episodes": 8}) == "reach, no perturbation, 8 episodes"
    assert "perturbation not recorded" in plots.heading({"task": "reach"})


def test_episode_legend_lies_outside_the_data(tmp_path, monkeypatch):
    t = 40
    trace = {"env_ids": [0, 1, 2], "horizon": np.tile([10, 0, 0, 0], (3, 10)),
             "phase": (np.arange(t) < 20)[None].repeat(3, 0).astype(int), "active": np.ones((3, t), bool)}
    figures = drawn_figures(monkeypatch)
    plots.horizon_over_episode(trace, 10, tmp_path / "e.png", "title", labels=["push", "stack", "reach"])
    fig = figures[0]
    assert [ax.get_ylabel() for ax in fig.axes] == ["push\nl*", "stack\nl*", "reach\nl*"]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    legends = [ax.get_legend() for ax in fig.axes if ax.get_legend()]
    assert len(legends) == 1
    box = legends[0].get_window_extent(renderer)
    assert not any(box.overlaps(ax.get_window_extent(renderer)) for ax in fig.axes)
    assert box.x1 <= fig.bbox.x1  # and inside the figure


def test_paired_methods_join_runs_of_other_directories_and_refuse_other_episodes(tmp_path):
    from a3_jax.eval.run import paired_methods, results_name

    def write(directory, spec, rows, seed=1000, policy="mt10_moh"):
        results.write(tmp_path / directory / f"{results_name('metaworld/reach-v3', [spec], None)}.json",
                      {"task": "metaworld/reach-v3", "seed": seed, "episodes": 2, "policy": policy}, rows, None)

    write("model", "a3", [{"strategy": "a3", "outcomes": "11"}])
    write("model", "fixed-3", [{"strategy": "fixed:3", "outcomes": "10"}])
    write("rules", "moh", [{"strategy": "moh", "outcomes": "01"}])
    per_task, info = paired_methods([(tmp_path / "model", "a3"), (tmp_path / "rules", "moh"),
                                     (tmp_path / "model", "fixed:3")], ["metaworld/reach-v3"])
    assert [r["strategy"] for r in per_task["metaworld/reach-v3"]] == ["a3", "moh", "fixed:3"]
    assert {r["policy"] for r in per_task["metaworld/reach-v3"]} == {"mt10_moh"}
    assert info["episodes"] == "2"
    write("other_seed", "moh", [{"strategy": "moh", "outcomes": "00"}], seed=0)
    with pytest.raises(ValueError, match=r"reach-v3: the results files are not of the same episodes \(seed: model 1000, other_seed 0\)"):
        paired_methods([(tmp_path / "model", "a3"), (tmp_path / "other_seed", "moh")], ["metaworld/reach-v3"])
    assert paired_methods([(tmp_path / "model", "a3"), (tmp_path / "none", "moh")], ["metaworld/reach-v3"])[0] == {}


def test_paired_methods_pair_the_runs_of_one_perturbation(tmp_path):
    from a3_jax.eval.run import paired_methods, results_name

    def write(directory, specs, rows, perturb):
        meta = {"task": "push", "seed": 0, "episodes": 2, "perturb": perturb}
        results.write(tmp_path / directory / f"{results_name('push', specs, perturb)}.json", meta, rows, None)

    write("model", ["moh", "a3"], [{"strategy": "moh", "outcomes": "10"}, {"strategy": "a3", "outcomes": "11"}],
          "noise:0.005")
    write("model", ["moh", "a3"], [{"strategy": "moh", "outcomes": "00"}, {"strategy": "a3", "outcomes": "01"}], None)
    write("reference", ["a3"], [{"strategy": "a3", "outcomes": "01"}], "noise:0.005")
    methods = [(tmp_path / "reference", "a3"), (tmp_path / "model", "moh"), (tmp_path / "model", "a3")]
    per_task, info = paired_methods(methods, ["push"], "noise:0.005")
    assert [r["outcomes"] for r in per_task["push"]] == ["01", "10", "11"]
    assert info["tasks"]["push"]["perturb"] == "noise:0.005"
    assert paired_methods(methods, ["push"])[0] == {}  # the reference has no unperturbed run


def test_table_tasks_expand_mt10_and_split_lists():
    from a3_jax.eval.run import table_tasks

    assert table_tasks(None) is None and table_tasks("") is None
    assert table_tasks("push,stack") == ["push", "stack"]
    mt10 = table_tasks("mt10")
    assert len(mt10) == 10 and mt10[0] == "metaworld/reach-v3"


def test_a_table_refuses_to_join_files_of_different_episodes(tmp_path):
    from a3_jax.eval.run import results_name, results_present

    results.write(tmp_path / f"{results_name('push', ['fixed-grid', 'a3'], None)}.json",
                  {"episodes": 1000, "seed": 0}, [{"strategy": "a3"}], None)
    results.write(tmp_path / f"{results_name('push', ['ensemble'], None)}.json",
                  {"episodes": 2, "seed": 0}, [{"strategy": "ensemble"}], None)
    with pytest.raises(ValueError, match=r"push: the results files are not of the same episodes \(episodes: "
                                         r"push__fixed-grid\+a3.json 1000, push__ensemble.json 2\)"):
        results_present(tmp_path, ["a3", "ensemble"])
    assert list(results_present(tmp_path, ["a3"])[0]) == ["push"]  # one file alone is fine
