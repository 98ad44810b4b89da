"""The `a3` command: eval → results files → plot, several tasks in one call, and user errors.

Every mistake in what a user gives ends in exactly one stderr line, `a3: error: …`, naming the
flag, value or file, and exit status 2; `--debug` shows the traceback; a bug (an error raised
outside a3_jax, or of another type) keeps its traceback. Bad inputs tried, one test per class:
8 command lines argparse rejects, 10 non-positive sizes, 11 bad names (task, strategy, override,
perturbation, policy), 6 bad results files for `a3 plot`, 4 bad policy or dataset paths, 5
command-line combinations the CLI rejects itself, 2 bad names in a several-task `a3 eval` and 1
in a several-task `a3 demo`: 47 in all, run in-process through `main`; where a command would
write, the test checks nothing was.
"""

import importlib.util
import json
import re
import shutil

import numpy as np
import pytest

from a3_jax import cli
from a3_jax.eval import results, run
from a3_jax.models import bundle


def fails(argv: list[str], capsys, match: str) -> str:
    """Runs `a3 ARGV`, asserting exit status 2 and one stderr line `a3: error: …` matching `match`."""
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("a3: error: "), err
    assert re.search(match, err), err
    return err


def test_eval_then_plot(tmp_path, capsys):
    assert cli.main(["eval", "--task", "reach", "--strategy", "fixed-grid", "--episodes", "1",
                     "--out", str(tmp_path), "--no-timing"]) == 0
    printed = capsys.readouterr().out
    assert "fixed:10" in printed and "best fixed horizon" in printed
    path = tmp_path / "reach__fixed-grid.json"
    payload = json.loads(path.read_text())
    assert payload["format"] == "a3_jax.results/2" and payload["meta"]["policy"] == "reach"
    assert [r["strategy"] for r in payload["rows"]] == [f"fixed:{l}" for l in range(1, 11)]
    assert [(r["kind"], r["horizon"]) for r in payload["rows"]] == [("fixed", l) for l in range(1, 11)]
    assert len((tmp_path / "reach__fixed-grid.csv").read_text().splitlines()) == 11
    assert cli.main(["plot", str(path)]) == 0
    assert (tmp_path / "reach__fixed-grid_tradeoff.png").stat().st_size > 1000


def test_eval_runs_several_tasks_one_file_each_after_checking_every_name(tmp_path, capsys, monkeypatch):
    """`--task a,b` evaluates each task in turn (the evaluation itself is `evaluate_task`, tested
    above); every task, policy and strategy name is checked before the first task runs."""
    ran = []

    def evaluate_task(task, specs, **kwargs):
        ran.append((task, specs, kwargs["episodes"]))
        return tmp_path / f"{task}.json"

    monkeypatch.setattr(run, "evaluate_task", evaluate_task)
    assert cli.main(["eval", "--task", "reach,push", "--strategy", "a3,fixed:2", "--episodes", "3",
                     "--out", str(tmp_path)]) == 0
    assert ran == [("reach", ["a3", "fixed:2"], 3), ("push", ["a3", "fixed:2"], 3)]
    assert "reach.json" in capsys.readouterr().out
    ran.clear()
    fails(["eval", "--task", "reach,lift", "--out", str(tmp_path)], capsys, "unknown env 'lift'; valid names: reach")
    fails(["eval", "--task", "push,reach", "--strategy", "fixed:2,a3:K=3"], capsys, "FIELD one of num_samples")
    assert ran == []


def test_eval_under_delay_notes_the_cap_for_uncapped_a3_only(tmp_path, capsys, monkeypatch):
    """Under --delay, an A³ name without an end-position cap gets one stderr note pointing at
    `a3:max_horizon=L` (docs/eval.md, "Inference delay"); a capped or explicitly uncapped A³, other
    strategies, or no delay get none; the run itself is unchanged."""
    ran = []
    monkeypatch.setattr(run, "evaluate_task", lambda task, specs, **kwargs: ran.append((specs, kwargs["delay"]))
                        or tmp_path / f"{task}.json")
    for strategies, delay, noted in (("a3,fixed:5", "2", True), ("ablation", "1", True),
                                     ("a3-released,rtc:5", "4", True), ("a3:max_horizon=5,rtc:5", "2", False),
                                     ("a3:max_horizon=none", "2", False), ("fixed:5,rtc:5", "2", False),
                                     ("a3,fixed:5", "0", False)):
        assert cli.main(["eval", "--task", "pick_place", "--strategy", strategies, "--delay", delay,
                         "--out", str(tmp_path)]) == 0
        err = capsys.readouterr().err
        assert (cli.DELAY_NOTE in err) == noted, (strategies, delay, err)
        assert err.count("a3:max_horizon=L") == int(noted)
        assert ran.pop() == (strategies.split(","), int(delay))


def test_demo_runs_several_tasks_one_file_each_after_checking_every_name(tmp_path, capsys, monkeypatch):
    """`a3 demo --task a,b`: A³ and the grid on each task in turn, each file's plots drawn; a bad
    name among them stops the demo before the first task runs."""
    from a3_jax.eval import plots

    ran = []

    def evaluate_task(task, specs, **kwargs):
        ran.append((task, specs, kwargs["episodes"]))
        return tmp_path / f"{task}.json"

    monkeypatch.setattr(run, "evaluate_task", evaluate_task)
    monkeypatch.setattr(plots, "plot_results", lambda path: [path.with_suffix(".png")])
    assert cli.main(["demo", "--task", "reach,push", "--episodes", "3", "--out", str(tmp_path)]) == 0
    assert ran == [("reach", ["a3", "fixed-grid"], 3), ("push", ["a3", "fixed-grid"], 3)]
    printed = capsys.readouterr().out.split()
    assert [p for p in printed if p.endswith((".json", ".png"))] == [
        str(tmp_path / name) for name in ("reach.json", "reach.png", "push.json", "push.png")]
    ran.clear()
    fails(["demo", "--task", "push,lift", "--out", str(tmp_path)], capsys, "unknown env 'lift'")
    assert ran == []


@pytest.mark.parametrize("argv, match", [
    ([], "required: COMMAND"),
    (["lift"], "invalid choice: 'lift'"),
    (["eval"], "required: --task"),
    (["eval", "--task", "reach", "--episodes"], "--episodes: expected one argument"),
    (["eval", "--task", "reach", "--frobnicate"], "unrecognized arguments: --frobnicate"),
    (["collect", "--task", "lift", "--episodes", "2", "--out", "x"], "--task: invalid choice: 'lift'"),
    (["train", "--task", "reach", "--out", "x", "--preset", "huge"], "--preset: invalid choice: 'huge'"),
    (["demo", "--seed", "one"], "--seed: invalid int value: 'one'"),
])
def test_bad_command_lines_are_one_line_without_the_usage_block(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fails(argv, capsys, match + r".*\(see `a3.*--help`\)")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv, flag, value", [
    (["train", "--task", "reach", "--out", "x", "--steps", "0"], "--steps", "0"),
    (["train", "--task", "reach", "--out", "x", "--steps", "-5"], "--steps", "-5"),
    (["train", "--task", "reach", "--out", "x", "--episodes", "0"], "--episodes", "0"),
    (["train", "--task", "reach", "--out", "x", "--batch-size", "0"], "--batch-size", "0"),
    (["train", "--task", "reach", "--out", "x", "--horizon", "0"], "--horizon", "0"),
    (["eval", "--task", "reach", "--episodes", "0"], "--episodes", "0"),
    (["eval", "--task", "reach", "--capacity", "0"], "--capacity", "0"),
    (["demo", "--episodes", "0"], "--episodes", "0"),
    (["collect", "--task", "reach", "--episodes", "2", "--out", "x", "--chunk-size", "0"], "--chunk-size", "0"),
    (["collect", "--task", "reach", "--episodes", "2", "--out", "x", "--noise", "-0.1"], "--noise", "-0.1"),
])
def test_non_positive_sizes_are_rejected_not_replaced_by_defaults(argv, flag, value, capsys, tmp_path,
                                                                 monkeypatch):
    """`--steps 0` used to run the preset's 5000 steps (`steps or default`)."""
    monkeypatch.chdir(tmp_path)
    fails(argv, capsys, f"argument {flag}: must be ≥ (1|0), got {value}")
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("argv, match", [
    (["eval", "--task", "lift"], "unknown env 'lift'; valid names: reach, push"),
    (["eval", "--task", "reach", "--strategy", "greedy"], "unknown strategy 'greedy'; valid: a3"),
    (["eval", "--task", "reach", "--strategy", "a3:foo=1"], "bad A3Config option 'foo=1' .*FIELD one of num_samples"),
    (["eval", "--task", "reach", "--strategy", "fixed:11"], "1…10"),
    (["eval", "--task", "reach", "--strategy", "a3,fixed:3:num_steps=0"], "num_steps must be ≥ 1"),
    (["eval", "--task", "reach", "--strategy", "a3:num_steps=many"], "num_steps takes an int, got 'many'"),
    (["eval", "--task", "reach", "--strategy", "a3:inpainting=soft"], "inpainting must be one of"),
    (["eval", "--task", "reach", "--perturb", "blur:3"], "bad perturbation spec 'blur:3'"),
    (["eval", "--task", "reach", "--policy", "nothing-here"], "no policy named 'nothing-here'.*bundled policies are"),
    (["eval", "--task", "reach", "--policy", "push"], "policy 'push' was trained on \\['push'\\], not on 'reach'"),
    (["demo", "--task", "reach,lift"], "unknown env 'lift'; valid names: reach"),
])
def test_bad_names_are_one_line_before_anything_runs(argv, match, tmp_path, capsys):
    fails(argv + ["--out", str(tmp_path)], capsys, match)
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize("content, match", [
    (None, "results file not found"),
    ("", "results file is empty"),
    ('{"format": "a3_jax.results/1", "rows": [{"strat', "not valid JSON \\(truncated"),
    ("[1, 2]", "not an a3_jax results file \\(a JSON list"),
    ('{"format": "a3_jax.dataset/1"}', "not an a3_jax results file \\(format 'a3_jax.dataset/1'"),
    (b"\xff\xfe\x00binary", "not UTF-8 text"),
])
def test_plot_names_a_missing_empty_truncated_or_foreign_file(content, match, tmp_path, capsys):
    path = tmp_path / "run.json"
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif content is not None:
        path.write_text(content)
    fails(["plot", str(path)], capsys, re.escape(str(path)) + ": .*" + match)
    assert list(tmp_path.iterdir()) == ([path] if content is not None else [])


def truncated_policy(tmp_path, part: str):
    """A copy of the bundled reach policy with its policy.json or its largest array file halved."""
    directory = tmp_path / "policy"
    shutil.copytree(bundle.bundled_root() / "reach", directory)
    files = [directory / "policy.json"] if part == "json" else [
        p for p in (directory / "arrays").rglob("*") if p.is_file() and p.parent.name == "d"]
    target = max(files, key=lambda p: p.stat().st_size)
    target.write_bytes(target.read_bytes()[: target.stat().st_size // 2])
    return directory


@pytest.mark.parametrize("kind, match", [
    ("missing", "no policy named '.*nowhere'"),
    ("json", "policy metadata .* is not valid JSON"),
    ("arrays", "cannot read the arrays at .*truncated, corrupted"),
    ("data", "is not a dataset directory"),
])
def test_bad_policy_and_dataset_paths_are_one_line(kind, match, tmp_path, capsys):
    if kind == "data":
        argv = ["train", "--out", str(tmp_path / "run"), "--task", "reach", "--data", str(tmp_path / "nodata")]
    else:
        policy = tmp_path / "nowhere" if kind == "missing" else truncated_policy(tmp_path, kind)
        argv = ["eval", "--task", "reach", "--policy", str(policy), "--out", str(tmp_path / "out")]
    err = fails(argv, capsys, match)
    assert len(err) < 400  # orbax's kilobytes of detail stay behind --debug
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("argv, match", [
    (["train", "--task", "reach,push", "--out", "x"], "--task takes one task, got 'reach,push'; .*--tasks reach,push"),
    (["train", "--task", "reach", "--tasks", "push", "--out", "x"], "--task or --tasks, not both"),
    (["train", "--out", "x"], "name the task\\(s\\)"),
    (["bench", "nosuch"], "unknown benchmark 'nosuch'; valid: .*main_table"),
    (["bench", "nosuch", "--debug"], "unknown benchmark 'nosuch'"),  # REMAINDER: --debug is its argument
])
def test_combinations_the_cli_rejects_itself(argv, match, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fails(argv, capsys, match)
    assert not list(tmp_path.iterdir())


def test_debug_shows_the_traceback_before_or_after_the_command(tmp_path, capsys):
    empty = tmp_path / "empty.json"
    empty.write_text("")
    for argv in (["--debug", "plot", str(empty)], ["plot", str(empty), "--debug"]):
        with pytest.raises(ValueError, match="results file is empty"):
            cli.main(argv)
    assert capsys.readouterr().err == ""


def test_bugs_keep_their_traceback(tmp_path, capsys, monkeypatch):
    """A ValueError raised inside a dependency, or an error of another type, is not a user error."""
    path = tmp_path / "r.json"
    results.write(path, {"episodes": 1}, [], None)
    monkeypatch.setattr(results, "read", lambda p: np.zeros(3).reshape(2))
    with pytest.raises(ValueError, match="cannot reshape"):
        cli.main(["plot", str(path)])

    def broken(p):
        raise KeyError("rows")

    monkeypatch.setattr(results, "read", broken)
    with pytest.raises(KeyError):
        cli.main(["plot", str(path)])
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("flag, shown", [([], True), (["--no-progress"], False)])
def test_train_no_progress_silences_the_collection_bar_too(flag, shown, tmp_path, monkeypatch):
    """`a3 train` without --data collects first; its bar follows --no-progress (it used not to)."""
    from a3_jax import data

    class Collected(Exception):
        pass

    def collect(env, expert, num_episodes, key, out=None, **kwargs):
        raise Collected(kwargs["progress"])

    monkeypatch.setattr(data, "collect", collect)
    with pytest.raises(Collected) as caught:
        cli.main(["train", "--task", "reach", "--out", str(tmp_path), "--preset", "tiny", *flag])
    assert caught.value.args == (shown,)


@pytest.mark.slow
def test_demo_runs_and_writes_results(tmp_path):
    assert cli.main(["demo", "--episodes", "4", "--out", str(tmp_path)]) == 0
    assert list(tmp_path.glob("*.json")) and list(tmp_path.glob("*_tradeoff.png"))


def test_bench_lists_and_runs_the_benchmark_scripts(tmp_path, capsys):
    assert cli.main(["bench"]) == 0
    listing = capsys.readouterr().out
    assert "main_table" in listing and "The main table: every task" in listing
    # A cheap one end to end: two identical results files agree on every episode.
    for name in ("a", "b"):
        results.write(tmp_path / f"{name}.json", {"episodes": 4},
                      [{"strategy": "a3", "success_rate": 0.5, "outcomes": "1010"}], None)
    assert cli.main(["bench", "reproducibility", str(tmp_path / "a.json"), str(tmp_path / "b.json"),
                 "--out", str(tmp_path / "r.json")]) == 0
    assert "differing from the first run: 0" in capsys.readouterr().out
    assert (tmp_path / "r.json").is_file()


@pytest.mark.skipif(importlib.util.find_spec("metaworld") is not None, reason="MetaWorld is installed here")
@pytest.mark.parametrize("task", ["metaworld/reach-v3", "mt10"])
def test_collect_metaworld_without_it_names_its_own_environment(task, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fails(["collect", "--task", task, "--episodes", "1", "--out", "x"], capsys,
          r"MetaWorld is not installed here.*\.venv-metaworld/bin/pip install -e '\.\[metaworld\]'")
    assert not list(tmp_path.iterdir())


def test_collect_refuses_metaworld_flags_for_the_suite_and_bad_metaworld_names(capsys, tmp_path,
                                                                              monkeypatch):
    monkeypatch.chdir(tmp_path)
    fails(["collect", "--task", "reach", "--episodes", "1", "--out", "x", "--workers", "2"], capsys,
          "--workers, --envs and --post-success-steps are for MetaWorld tasks")
    fails(["collect", "--task", "metaworld/", "--episodes", "1", "--out", "x"], capsys,
          "is not a MetaWorld task")
    assert not list(tmp_path.iterdir())


@pytest.mark.skipif(importlib.util.find_spec("metaworld") is not None, reason="MetaWorld is installed here")
def test_eval_metaworld_without_it_names_its_own_environment(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fails(["eval", "--task", "metaworld/reach-v3", "--episodes", "1"], capsys,
          r"MetaWorld is not installed here.*\.venv-metaworld/bin/pip install -e '\.\[metaworld\]'")
    assert not list(tmp_path.iterdir())


def test_eval_keeps_the_two_suites_and_their_flags_apart(capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    fails(["eval", "--task", "reach,mt10", "--episodes", "1"], capsys,
          "MetaWorld tasks and the MJX suite's run in different environments")
    fails(["eval", "--task", "reach", "--episodes", "1", "--workers", "2"], capsys,
          "--workers is for MetaWorld tasks")
    fails(["eval", "--task", "mt10", "--episodes", "1", "--perturb", "noise:0.1"], capsys,
          "--perturb is for the MJX suite's tasks, not MetaWorld's")
    assert not list(tmp_path.iterdir())
