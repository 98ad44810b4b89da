"""`benchmarks/decision_latency.py`: one measurement per (policy, strategy) a table's rows name."""

import json

import pytest

import benchmark_scripts
from a3_jax.eval import results
from a3_jax.eval.run import results_name


def _row(strategy: str, calls: float) -> dict:
    kind, _, l = strategy.partition(":")
    return {"strategy": strategy, "kind": kind, "horizon": int(l), "outcomes": "1" * 4, "episodes": 4,
            "success_rate": 1.0, "ci95_low": 0.5, "ci95_high": 1.0, "forward_calls": calls,
            "mean_horizon": float(l), "nfe_per_episode": 10 * calls}


def test_measures_each_policy_strategy_pair_once_on_the_bundled_policy(tmp_path):
    meta = {"device": "cpu", "platform": "cpu", "jax": "0.10", "date": "today", "episodes": 4,
            "default_horizon": 5, "policy": "push"}
    for task in ("push", "push_dynamic"):  # the dynamic variant runs push's policy: measured once
        results.write(tmp_path / f"{results_name(task, ['fixed-grid'], None)}.json", {**meta, "task": task},
                      [_row("fixed:1", 40.0), _row("fixed:2", 20.0)], None)
        results.write(tmp_path / f"{results_name(task, ['fixed:4'], None)}.json", {**meta, "task": task},
                      [_row("fixed:4", 10.0)], None)
    script = benchmark_scripts.load("decision_latency")
    found = script.pairs(tmp_path, ["fixed:4"], ["push", "push_dynamic"])
    assert found == {("push", "fixed:1"): "push", ("push", "fixed:2"): "push", ("push", "fixed:4"): "push"}
    assert script.main(["--out", str(tmp_path), "--specs", "fixed:4", "--tasks", "push,push_dynamic",
                        "--repeats", "2"]) == 0
    written = json.loads((tmp_path / "decision_latency.json").read_text())
    assert sorted(written["latency_s"]["push"]) == ["fixed:1", "fixed:2", "fixed:4"]
    assert all(0 < s < 10 for s in written["latency_s"]["push"].values())
    assert written["meta"]["repeats"] == 2 and written["meta"]["platform"] == "cpu"
    with pytest.raises(SystemExit, match="no task under"):
        script.main(["--out", str(tmp_path), "--specs", "ensemble", "--tasks", "push", "--repeats", "2"])
