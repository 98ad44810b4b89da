"""Demonstration datasets on disk: the `a3_jax.dataset/1` format, its statistics, `save` and `load`.

A dataset directory holds exactly two files (docs/data.md is the reference):

  episodes.npz   obs (T_total, obs_dim) float32      observation before each action
                 actions (T_total, action_dim) float32
                 episode_start (E,) int64             index of each episode's first step
                 episode_length (E,) int64            its number of steps
                 success (E,) bool
  meta.json      {"format": "a3_jax.dataset/1", "task", "num_episodes", "seed", "obs_dim",
                  "action_dim", "gripper_dims", "action_scale", "episode_length", "control_dt",
                  "stats": {"action_mean", "action_std", "obs_mean", "obs_std"},
                  "expert_success_rate", ...}

Episodes are stored back to back, each up to and including the step whose action ended it (success
or time limit); nothing after an episode's end is stored. Statistics are per dimension over the steps
of the successful episodes (all episodes if none succeeded), std floored at `STD_FLOOR`. No pickle:
`load` reads with `allow_pickle=False`; `save` writes into a temporary directory beside the target
and renames it into place, so an interrupted write leaves no partial dataset.
"""

import json
import os
import shutil
import tempfile
from typing import Any, NamedTuple

import numpy as np

FORMAT = "a3_jax.dataset/1"
STD_FLOOR = 1e-2  # floor of every std in the stats, in the data's units (m, action units, ...)
ARRAYS = ("obs", "actions", "episode_start", "episode_length", "success")


class Dataset(NamedTuple):
    """Expert demonstrations, episodes concatenated along the first axis.

    Attributes:
      obs: (T_total, obs_dim) float32, observation before each action.
      actions: (T_total, action_dim) float32, actions in env units ([-1, 1] per entry).
      episode_start: (E,) int64, first step of each episode.
      episode_length: (E,) int64, steps of each episode.
      success: (E,) bool.
      meta: the `meta.json` dict (task, dims, action_scale, control_dt, stats, ...).
    """

    obs: np.ndarray
    actions: np.ndarray
    episode_start: np.ndarray
    episode_length: np.ndarray
    success: np.ndarray
    meta: dict[str, Any]

    @property
    def num_episodes(self) -> int:
        return int(self.episode_length.shape[0])

    def episode(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(obs, actions) of episode i, shapes (L_i, obs_dim), (L_i, action_dim)."""
        lo = int(self.episode_start[i])
        hi = lo + int(self.episode_length[i])
        return self.obs[lo:hi], self.actions[lo:hi]


def compute_stats(obs: np.ndarray, actions: np.ndarray, episode_start, episode_length, success) -> dict:
    """Per-dimension mean and std (floored at `STD_FLOOR`) over the successful episodes' steps.

    Falls back to all episodes when none succeeded.

    Returns:
      {"action_mean", "action_std", "obs_mean", "obs_std"}: lists of floats.
    """
    steps = np.repeat(np.asarray(success, bool), np.asarray(episode_length, np.int64))
    if not steps.any():
        steps = np.ones_like(steps)
    stats = {}
    for name, x in (("action", actions), ("obs", obs)):
        x = np.asarray(x, np.float64)[steps]
        stats[f"{name}_mean"] = x.mean(axis=0).tolist()
        stats[f"{name}_std"] = np.maximum(x.std(axis=0), STD_FLOOR).tolist()
    return stats


def validate(dataset: Dataset) -> None:
    """Checks shapes, dtypes and episode bookkeeping; raises ValueError on any inconsistency."""
    obs, actions = dataset.obs, dataset.actions
    start, length, success = dataset.episode_start, dataset.episode_length, dataset.success
    meta = dataset.meta
    problems = []
    if meta.get("format") != FORMAT:
        problems.append(f"format {meta.get('format')!r} is not {FORMAT!r}")
    if obs.dtype != np.float32 or actions.dtype != np.float32:
        problems.append(f"obs/actions must be float32, got {obs.dtype}/{actions.dtype}")
    if start.dtype != np.int64 or length.dtype != np.int64 or success.dtype != np.bool_:
        problems.append("episode_start/episode_length must be int64 and success bool")
    if obs.ndim != 2 or actions.ndim != 2 or obs.shape[0] != actions.shape[0]:
        problems.append(f"obs {obs.shape} and actions {actions.shape} must be (T_total, dim)")
    if not (start.shape == length.shape == success.shape) or start.ndim != 1:
        problems.append("episode_start, episode_length, success must be (E,)")
    elif start.size and (start[0] != 0 or np.any(start[1:] != np.cumsum(length)[:-1])
                         or length.sum() != obs.shape[0] or np.any(length < 1)):
        problems.append("episodes must be contiguous, non-empty and cover all steps")
    if obs.ndim == 2 and meta.get("obs_dim") != obs.shape[1]:
        problems.append(f"meta obs_dim {meta.get('obs_dim')} != {obs.shape[1]}")
    if actions.ndim == 2 and meta.get("action_dim") != actions.shape[1]:
        problems.append(f"meta action_dim {meta.get('action_dim')} != {actions.shape[1]}")
    if meta.get("num_episodes") != start.shape[0]:
        problems.append(f"meta num_episodes {meta.get('num_episodes')} != {start.shape[0]}")
    if problems:
        raise ValueError("invalid dataset: " + "; ".join(problems))


def save(dataset: Dataset, path: str, overwrite: bool = False) -> str:
    """Writes `dataset` to directory `path` atomically (temporary directory, then rename).

    Args:
      dataset: a valid `Dataset`.
      path: target directory; must not exist unless `overwrite`.
      overwrite: replace an existing directory at `path`.

    Returns:
      The absolute path written.
    """
    validate(dataset)
    path = os.path.abspath(path)
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True (CLI: --overwrite) to replace it")
    parent = os.path.dirname(path)
    os.makedirs(parent, exist_ok=True)
    tmp = tempfile.mkdtemp(prefix=f".{os.path.basename(path)}.tmp-", dir=parent)
    try:
        with open(os.path.join(tmp, "episodes.npz"), "wb") as f:
            np.savez_compressed(f, **{name: getattr(dataset, name) for name in ARRAYS})
        with open(os.path.join(tmp, "meta.json"), "w") as f:
            json.dump(dataset.meta, f, indent=1)
            f.write("\n")
        os.chmod(tmp, 0o755)  # mkdtemp makes it private; a dataset is meant to be shared
        if os.path.exists(path):
            old = tempfile.mkdtemp(prefix=f".{os.path.basename(path)}.old-", dir=parent)
            os.rename(path, os.path.join(old, "data"))
            os.rename(tmp, path)
            shutil.rmtree(old)
        else:
            os.rename(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def load(path: str) -> Dataset:
    """Reads a dataset directory written by `save` (or `a3 collect`); validates it."""
    with open(os.path.join(path, "meta.json")) as f:
        meta = json.load(f)
    with np.load(os.path.join(path, "episodes.npz"), allow_pickle=False) as npz:
        missing = sorted(set(ARRAYS) - set(npz.files))
        if missing:
            raise ValueError(f"{path}/episodes.npz lacks {missing}")
        arrays = {name: npz[name] for name in ARRAYS}
    dataset = Dataset(meta=meta, **arrays)
    validate(dataset)
    return dataset
