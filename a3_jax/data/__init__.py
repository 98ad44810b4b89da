"""Demonstration data: batched expert rollouts (`collect`) and the on-disk format (`save`, `load`).

    env = a3_jax.envs.make("pick_place")
    ds = a3_jax.data.collect(env, a3_jax.envs.experts.make(env), 1000, key=0, out="data/pick_place")
    ds = a3_jax.data.load("data/pick_place")

The format, its validation and its statistics live in `a3_jax.data.dataset` (docs/data.md); training
reads datasets through `as_dataset`. Importing this package does not import MuJoCo (`collect` does,
when called).
"""

from a3_jax.data.collect import collect, episode_keys
from a3_jax.data.dataset import (FORMAT, STD_FLOOR, Dataset, as_dataset, compute_stats, content_hash,
                                 identity, load, mean_std, save, stats_steps, validate)

__all__ = ["FORMAT", "STD_FLOOR", "Dataset", "as_dataset", "collect", "compute_stats", "content_hash",
           "episode_keys", "identity", "load", "mean_std", "save", "stats_steps", "validate"]
