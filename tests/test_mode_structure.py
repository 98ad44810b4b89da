"""eval/mode_structure.py: cluster statistics on decisions whose answer is known, and one real run."""

import numpy as np
import pytest

from a3_jax.eval.mode_structure import along_expert, cluster_statistics


def test_cluster_statistics_on_known_decisions():
    labels = np.array([np.arange(8),                    # every sample alone: the draft is sample 0
                       [0, 0, 0, 0, 0, 5, 5, 5],        # 5 + 3, drafted from the 5
                       [0, 0, 2, 2, 2, 2, 2, 7]])       # an outlier drafted over a cluster of 5
    stats = cluster_statistics(labels, np.array([0, 1, 7]), np.array([1, 4, 2]))
    assert stats["decisions"] == 3 and stats["num_samples"] == 8
    assert stats["mean_clusters"] == pytest.approx((8 + 2 + 3) / 3)
    assert stats["all_singletons"] == pytest.approx(1 / 3)
    assert stats["singleton_over_cluster"] == pytest.approx(1 / 3)  # the first is no outlier: no cluster exists
    assert stats["dominant_size_hist"] == [2, 0, 0, 0, 1, 0, 0, 0]
    assert stats["mean_dominant_size"] == pytest.approx(7 / 3) and stats["mean_horizon"] == pytest.approx(7 / 3)
    empty = cluster_statistics(np.zeros((0, 4), int), np.zeros((0,), int), np.zeros((0,)))
    assert empty["decisions"] == 0 and empty["all_singletons"] is None
    with pytest.raises(ValueError, match="must share M"):
        cluster_statistics(labels, np.array([0, 1]), np.array([1, 4, 2]))


def test_along_expert_runs_the_bundled_policy_on_expert_states():
    stats = along_expert("reach", "a3", episodes=2, steps=4, every=2)
    assert stats["task"] == "reach" and stats["decisions"] == 4
    assert sum(stats["dominant_size_hist"]) == 4 and 1 <= stats["mean_horizon"] <= 10
    with pytest.raises(ValueError, match="not an A³ strategy"):
        along_expert("reach", "fixed:3", episodes=1, steps=1, every=1)
