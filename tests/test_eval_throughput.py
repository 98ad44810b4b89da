"""eval/throughput.py: the timed whole-episode rollouts of benchmarks/eval_throughput.py and
eval_scaling.py, on the toy point task (one CPU device)."""

import jax
import numpy as np
import pytest

from a3_jax import strategies
from a3_jax.eval import throughput
from a3_jax.eval.rollout import rollout
from a3_jax.eval.tasks import TaskSetup
from toy_env import PointPolicy, PointReach

POLICY = PointPolicy(horizon=5, scatter_from=2)
SETUP = TaskSetup(PointReach(episode_length=12), POLICY, None, None, "point")
VALUES = [strategies.Fixed(POLICY, 1), strategies.Fixed(POLICY, 3)]


def test_batch_throughput_times_every_strategy_and_size_and_reports_the_rollouts_own_counts():
    seen = []
    rows = throughput.batch_throughput(SETUP, VALUES, [2, 4], capacity=2, compile_workers=2, on_row=seen.append)
    assert seen == rows
    assert [(r["strategy"], r["num_envs"]) for r in rows] == [("fixed:1", 2), ("fixed:3", 2), ("fixed:1", 4),
                                                               ("fixed:3", 4)]
    for row in rows:
        assert row["sim_steps_per_s"] == pytest.approx(row["num_envs"] * 12 / row["wall_s"])
        assert row["executed_steps_per_s"] <= row["sim_steps_per_s"] and row["compile_s"] > 0
        assert row["waste"] == row["spent"] / row["needed"] >= 1
    out = rollout(SETUP.env, VALUES[1], None, jax.random.key(1), 4, capacity=2)  # the last timed run's episodes
    decisions = int(np.sum(out.stats.decisions))
    row = rows[-1]
    assert row["success_rate"] == pytest.approx(float(np.mean(out.stats.success)))
    assert row["mean_horizon"] == pytest.approx(float(np.sum(out.stats.horizon_sum)) / decisions)
    assert (row["spent"], row["needed"]) == (int(out.spent), int(out.needed))
    assert row["decisions_per_s"] == pytest.approx(decisions / row["wall_s"])
    assert rows[0]["mean_horizon"] == 1.0 and 1 < row["mean_horizon"] <= 3
    by = {(r["strategy"], r["num_envs"]): r for r in rows}
    assert by["fixed:3", 4]["memory_mib"] > by["fixed:3", 2]["memory_mib"] > 0  # more environments, more memory
    assert row["memory_mib_per_1000_envs"] == pytest.approx(row["memory_mib"] * 1000 / 4)


def test_peak_memory_counts_the_arguments_and_the_temporaries():
    x = jax.numpy.ones((256, 1024), jax.numpy.float32)  # 1 MiB
    keep = jax.jit(lambda v: v.sum()).lower(x).compile()
    grow = jax.jit(lambda v: (jax.numpy.tanh(v) @ v.T).sum() + jax.numpy.concatenate([v, v]).sum()).lower(x).compile()
    assert throughput.peak_memory_bytes(keep) >= 2 ** 20
    assert throughput.peak_memory_bytes(grow) > throughput.peak_memory_bytes(keep)


def test_merge_rows_replaces_what_was_measured_again_and_orders_by_size_then_strategy():
    old = [{"strategy": "a3", "num_envs": 4, "v": "old"}, {"strategy": "fixed:1", "num_envs": 4, "v": "old"},
           {"strategy": "bid:weak=none", "num_envs": 2, "v": "old"}]
    new = [{"strategy": "a3", "num_envs": 4, "v": "new"}, {"strategy": "a3", "num_envs": 2, "v": "new"}]
    merged = throughput.merge_rows(old, new, ["fixed:1", "a3"])
    assert [(r["strategy"], r["num_envs"], r["v"]) for r in merged] == [
        ("a3", 2, "new"), ("bid:weak=none", 2, "old"), ("fixed:1", 4, "old"), ("a3", 4, "new")]


def test_device_scaling_rows_per_strategy_mode_and_count_and_refuses_missing_devices():
    rows = throughput.device_scaling(SETUP, VALUES[:1], [1], total=4, per_device=2)
    assert [(r["strategy"], r["mode"], r["devices"], r["num_envs"]) for r in rows] == [
        ("fixed:1", "fixed_total", 1, 4), ("fixed:1", "fixed_per_device", 1, 2)]
    assert all(r["efficiency"] == 1.0 and "equal_to_fewer_devices" not in r for r in rows)
    assert rows[0]["env_steps_per_s"] == pytest.approx(4 * 12 / rows[0]["wall_s"])
    with pytest.raises(ValueError, match=r"device counts \[1, 2\]: only 1 devices here"):
        throughput.device_scaling(SETUP, VALUES[:1], [1, 2], total=4, per_device=2)
