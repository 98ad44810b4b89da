"""Demonstration data: batched expert rollouts (`collect`) and the on-disk format (`save`, `load`).

    env = a3_jax.envs.make("pick_place")
    ds = a3_jax.data.collect(env, a3_jax.envs.experts.make(env), 1000, key=0, out="data/pick_place")
    ds = a3_jax.data.load("data/pick_place")

The format is documented in `a3_jax.data.dataset` and docs/data.md.
"""

from a3_jax.data.collect import collect, episode_keys
from a3_jax.data.dataset import FORMAT, STD_FLOOR, Dataset, compute_stats, load, save, validate

__all__ = ["FORMAT", "STD_FLOOR", "Dataset", "collect", "compute_stats", "episode_keys", "load", "save", "validate"]
