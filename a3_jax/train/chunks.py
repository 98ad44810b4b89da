"""Training samples: every step of every successful episode, with the action chunk that follows it.

A sample is a row `r` (a time step) of an episode whose last row is `e`; its chunk is
`actions[r : r + H]`, positions past `e` padded by repeating `actions[e]` and given weight 0 in the
loss. Only row indices are stored per sample (`row`, `end`), never the `H`-times larger chunks, so
the whole dataset lives on the device and a batch is a gather.

Observations are stored raw (zero-padded to the model's `obs_dim`): the policy normalises them itself
with per-task statistics, exactly as at inference. Actions are stored normalised,
`â = (a − mean) / std`, with one set of statistics shared by all tasks (a policy has one action
normalisation, and A³ reads its std as the acceptance threshold δ). Both come from
`a3_jax.data.mean_std` over the successful episodes' steps, std floored at `a3_jax.data.STD_FLOOR`
(the floor the dataset's own `meta["stats"]` has): one statistics function for the whole package.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from a3_jax.data.dataset import Dataset, mean_std, stats_steps
from a3_jax.policy import Normalization

Array = jax.Array


@struct.dataclass
class ChunkData:
    """Device arrays of one split. Rows are shared by the splits; samples index into them.

    Attributes:
      obs: `(T, obs_dim)` float32, raw observations zero-padded to the model's obs_dim.
      actions: `(T, A)` float32, normalised actions.
      task: `(T,)` int32 task id of each row.
      row: `(S,)` int32, the row of each sample (the decision step).
      end: `(S,)` int32, the last row of that sample's episode.
    """

    obs: Array
    actions: Array
    task: Array
    row: Array
    end: Array

    @property
    def num_samples(self) -> int:
        return int(self.row.shape[0])


class Prepared(NamedTuple):
    """Both splits plus the statistics the policy must store."""

    train: ChunkData
    val: ChunkData
    normalization: Normalization  # (A,) action statistics, shared by all tasks
    obs_mean: np.ndarray          # (num_tasks, obs_dim) float32
    obs_std: np.ndarray           # (num_tasks, obs_dim) float32
    val_episodes: tuple           # per task, the held-out episode ids


def pooled_action_stats(datasets: list[Dataset]) -> Normalization:
    """One action normalisation for all datasets: `mean_std` of the union of their statistics steps
    (the successful episodes' steps, `a3_jax.data.stats_steps`), std floored at `STD_FLOOR`.

    For one dataset this is its `meta["stats"]` action entries (as `a3_jax.data.collect` writes them).
    """
    steps = [d.actions[stats_steps(d.episode_length, d.success)] for d in datasets]
    mean, std = mean_std(np.concatenate(steps))
    return Normalization(jnp.asarray(mean, jnp.float32), jnp.asarray(std, jnp.float32))


def split_episodes(key: Array, num_episodes: int, val_fraction: float) -> np.ndarray:
    """A boolean `(E,)` mask of validation episodes, chosen by a permutation from `key`.

    `round(val_fraction · E)` episodes, at least one when `val_fraction > 0` and `E >= 2`, and never
    all of them.
    """
    num_val = int(round(val_fraction * num_episodes))
    if val_fraction > 0 and num_episodes >= 2:
        num_val = max(num_val, 1)
    num_val = min(num_val, num_episodes - 1)
    mask = np.zeros((num_episodes,), bool)
    if num_val > 0:
        mask[np.asarray(jax.random.permutation(key, num_episodes))[:num_val]] = True
    return mask


def prepare(datasets: list[Dataset], key: Array, obs_dim: int, val_fraction: float) -> Prepared:
    """Builds the train and validation `ChunkData` of several datasets (dataset i = task id i).

    Args:
      datasets: one `Dataset` per task, equal action_dim; only successful episodes are used.
      key: PRNG key for the episode split (one fold per dataset).
      obs_dim: the model's obs_dim (>= every dataset's); observations are zero-padded to it.
      val_fraction: fraction of each dataset's successful episodes held out.

    Returns:
      `Prepared` with device arrays and the statistics the policy stores.
    """
    action_dims = {d.actions.shape[1] for d in datasets}
    if len(action_dims) != 1:
        raise ValueError(f"all datasets must share action_dim for one policy, got "
                         f"{[(d.task, d.actions.shape[1]) for d in datasets]}")
    normalization = pooled_action_stats(datasets)
    mean_a, std_a = np.asarray(normalization.mean), np.asarray(normalization.std)
    obs_mean = np.zeros((len(datasets), obs_dim), np.float32)
    obs_std = np.ones((len(datasets), obs_dim), np.float32)
    parts = {"obs": [], "actions": [], "task": []}
    index = {"train": ([], []), "val": ([], [])}
    val_episodes, offset = [], 0
    for task, demos in enumerate(datasets):
        d = demos.obs.shape[1]
        if d > obs_dim:
            raise ValueError(f"{demos.task}: obs_dim {d} exceeds the model's {obs_dim}")
        # Floored like the actions: a dimension constant in the data (a fixed goal height) must not
        # turn test-time perturbations of it into huge normalised inputs.
        obs_mean[task, :d], obs_std[task, :d] = mean_std(
            demos.obs[stats_steps(demos.episode_length, demos.success)])
        episodes = np.flatnonzero(demos.success)
        if episodes.size == 0:
            raise ValueError(f"{demos.task}: no successful episodes to train on")
        is_val = split_episodes(jax.random.fold_in(key, task), episodes.size, val_fraction)
        val_episodes.append(tuple(int(e) for e in episodes[is_val]))
        for episode, held_out in zip(episodes, is_val):
            start, length = int(demos.episode_start[episode]), int(demos.episode_length[episode])
            rows = slice(start, start + length)
            parts["obs"].append(np.pad(demos.obs[rows], ((0, 0), (0, obs_dim - d))))
            parts["actions"].append(((demos.actions[rows] - mean_a) / std_a).astype(np.float32))
            parts["task"].append(np.full((length,), task, np.int32))
            split_rows, split_ends = index["val" if held_out else "train"]
            split_rows.append(np.arange(offset, offset + length, dtype=np.int32))
            split_ends.append(np.full((length,), offset + length - 1, np.int32))
            offset += length
    rows = {name: jnp.asarray(np.concatenate(values)) for name, values in parts.items()}

    def split(name):
        row, end = index[name]
        cat = (lambda xs: np.concatenate(xs)) if row else (lambda xs: np.zeros((0,), np.int32))
        return ChunkData(rows["obs"], rows["actions"], rows["task"],
                         jnp.asarray(cat(row)), jnp.asarray(cat(end)))

    return Prepared(split("train"), split("val"), normalization, obs_mean, obs_std,
                    tuple(val_episodes))


def chunk_batch(data: ChunkData, samples: Array, horizon: int) -> tuple[dict, Array, Array]:
    """The training batch of samples `samples` (B,) int32: observations, chunks and loss weights.

    Returns:
      obs: `{"state": (B, obs_dim), "task": (B,)}` raw observations;
      actions: `(B, H, A)` normalised chunks, past-the-end positions repeat the episode's last action;
      weights: `(B, H, 1)` float32, 1 inside the episode, 0 on padding.
    """
    row, end = data.row[samples], data.end[samples]
    position = row[:, None] + jnp.arange(horizon, dtype=row.dtype)[None, :]     # (B, H)
    inside = position <= end[:, None]
    actions = data.actions[jnp.minimum(position, end[:, None])]
    obs = {"state": data.obs[row], "task": data.task[row]}
    return obs, actions, inside[..., None].astype(jnp.float32)
