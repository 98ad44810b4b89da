"""The long-running benchmark scripts show a progress bar and `--no-progress` silences it: each
hands the setting to the library call that runs its loop (or, for diagnose.py, draws its own bar
over the runs). Run through `a3 bench NAME`, the library call replaced by one that records its
arguments and stops the script."""

import importlib

import pytest

from a3_jax import cli


class Stopped(Exception):
    pass


CASES = [  # script, module and function it calls, its arguments, the keyword carrying the setting
    ("main_table", "a3_jax.eval.run", "evaluate_task", ["--tasks", "reach", "--episodes", "1"], "progress_bar"),
    ("ablation", "a3_jax.eval.run", "evaluate_task", ["--tasks", "reach", "--episodes", "1"], "progress_bar"),
    ("learning_curve", "a3_jax.eval.learning", "checkpoint_curve", ["--task", "reach", "--checkpoints", "c"],
     "progress_bar"),
    ("metaworld_table", "a3_jax.eval.metaworld", "evaluate_metaworld", ["--tasks", "reach-v3"], "progress_bar"),
    ("eval_throughput", "a3_jax.eval.throughput", "batch_throughput", ["--task", "reach"], "progress"),
    ("eval_scaling", "a3_jax.eval.throughput", "device_scaling", ["--task", "reach"], "progress"),
    ("env_throughput", "a3_jax.envs.throughput", "task_throughput", ["--tasks", "reach", "--cpu-steps", "0"],
     "progress"),
]


@pytest.mark.parametrize("flag, shown", [([], True), (["--no-progress"], False)])
@pytest.mark.parametrize("script, module, function, argv, keyword", CASES, ids=[c[0] for c in CASES])
def test_the_bar_follows_no_progress(script, module, function, argv, keyword, flag, shown, tmp_path,
                                     monkeypatch):
    def stop(*args, **kwargs):
        raise Stopped(kwargs[keyword])

    monkeypatch.setattr(importlib.import_module(module), function, stop)
    out = str(tmp_path / ("out.json" if script in ("learning_curve", "eval_throughput", "eval_scaling",
                                                   "env_throughput") else "out"))
    with pytest.raises(Stopped) as caught:
        cli.main(["bench", script, *argv, "--out", out, *flag])
    assert caught.value.args == (shown,)


@pytest.mark.parametrize("flag, shown", [([], True), (["--no-progress"], False)])
def test_diagnose_draws_its_bar_over_the_runs_unless_told_not_to(flag, shown, tmp_path, monkeypatch, capsys):
    from a3_jax.eval import diagnose

    def stop(*args, **kwargs):
        raise Stopped()

    monkeypatch.setattr(diagnose, "diagnose_task", stop)
    with pytest.raises(Stopped):
        cli.main(["bench", "diagnose", "--tasks", "reach", "push", "--out", str(tmp_path / "d.json"), *flag])
    assert ("diagnose:   0%" in capsys.readouterr().err) == shown


def test_metaworld_table_runs_each_group_once_per_task_and_skips_finished_ones(tmp_path, monkeypatch):
    """`--baselines` evaluates a second group of strategies on the same episodes, task by task, each
    into its own file; a (task, group) whose file exists is not run again (the run resumes)."""
    from a3_jax.eval import metaworld, results, tables
    from a3_jax.eval.run import results_name

    calls = []

    def record(tasks, specs, **kwargs):
        calls.append((tasks, specs, kwargs["episodes"], kwargs["seed"]))

    monkeypatch.setattr(metaworld, "evaluate_metaworld", record)
    done = tmp_path / f"{results_name('metaworld/reach-v3', ['fixed-grid', 'a3'], None)}.json"
    results.write(done, {"strategies": ["fixed-grid", "a3"]}, [{"strategy": "a3"}], None)
    def stop(*args, **kwargs):
        raise Stopped()

    monkeypatch.setattr(tables, "main_table", stop)
    with pytest.raises(Stopped):  # the table is built from what exists: here reach's one file
        cli.main(["bench", "metaworld_table", "--tasks", "reach-v3,push-v3", "--episodes", "7",
                  "--baselines", "ensemble,bid:weak=none", "--out", str(tmp_path), "--no-progress"])
    assert calls == [(["metaworld/push-v3"], ["fixed-grid", "a3"], 7, 1000),
                     (["metaworld/reach-v3"], ["ensemble", "bid:weak=none"], 7, 1000),
                     (["metaworld/push-v3"], ["ensemble", "bid:weak=none"], 7, 1000)]
