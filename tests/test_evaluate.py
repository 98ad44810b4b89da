"""eval/evaluate.py: strategies evaluated on the same episodes, the grid in one rollout."""

import jax
import pytest

from a3_jax.eval.evaluate import best_fixed, evaluate
from toy_env import PointPolicy, PointReach


def test_grid_rows_match_separate_fixed_runs_on_the_same_episodes():
    env, policy = PointReach(episode_length=12), PointPolicy(horizon=4)
    lines = []
    rows, traces, timings = evaluate(env, policy, None, ["fixed-grid", "fixed:2", "a3"], episodes=6,
                                     key=jax.random.key(0), time_decisions=False, trace_envs=2,
                                     fields={"task": "point"}, progress=lines.append)
    names = [r["strategy"] for r in rows]
    assert names == ["fixed:1", "fixed:2", "fixed:3", "fixed:4", "fixed:2", "a3"]
    grid_2, alone_2 = rows[1], rows[4]
    for field in ("success_rate", "forward_calls", "mean_steps", "mean_horizon"):
        assert grid_2[field] == alone_2[field], field
    assert all(r["episodes"] == 6 and r["task"] == "point" for r in rows)
    assert set(traces) == {"fixed:2", "a3"} and traces["a3"]["horizon"].shape == (2, 12)
    assert rows[-1]["waste"] >= 1.0 and len(lines) == 3 and set(timings) == {"fixed-grid", "fixed:2", "a3"}
    # Shorter horizons replan more often.
    calls = [r["forward_calls"] for r in rows[:4]]
    assert calls == sorted(calls, reverse=True)
    assert best_fixed(rows)["strategy"].startswith("fixed:")


def test_latency_is_measured_and_gives_inference_time():
    env, policy = PointReach(episode_length=8), PointPolicy(horizon=4)
    rows, _, _ = evaluate(env, policy, None, ["fixed:4"], episodes=2, key=jax.random.key(1),
                          progress=lambda line: None)
    assert rows[0]["latency_ms"] > 0
    assert rows[0]["inference_s_per_episode"] == pytest.approx(
        rows[0]["latency_ms"] / 1e3 * rows[0]["forward_calls"])
