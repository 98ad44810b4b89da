"""The demonstration-dataset interface training reads: arrays plus a meta dict.

Training depends only on this small interface, so any dataset object with these attributes works
(`a3_jax.data.Dataset` among them); a path is read from the on-disk format `a3_jax.dataset/1`:

    DIR/episodes.npz   obs (T, obs_dim) float32   the observation before each action
                       actions (T, A) float32     delta end-effector command + gripper (last dims)
                       episode_start (E,) int64, episode_length (E,) int64, success (E,) bool
    DIR/meta.json      {"format": "a3_jax.dataset/1", "task", "num_episodes", "seed", "obs_dim",
                        "action_dim", "gripper_dims", "stats": {"action_mean", "action_std",
                        "obs_mean", "obs_std"}, ...}
"""

import hashlib
import json
import os
import pathlib
from typing import Any, NamedTuple

import numpy as np

DATASET_FORMAT = "a3_jax.dataset/1"
ARRAY_FIELDS = ("obs", "actions", "episode_start", "episode_length", "success")


class Demos(NamedTuple):
    """A demonstration dataset as host arrays (rows are time steps, episodes are row ranges)."""

    obs: np.ndarray             # (T, obs_dim) float32
    actions: np.ndarray         # (T, A) float32
    episode_start: np.ndarray   # (E,) int64, first row of each episode
    episode_length: np.ndarray  # (E,) int64
    success: np.ndarray         # (E,) bool
    meta: dict

    @property
    def task(self) -> str:
        return str(self.meta.get("task", "task"))

    @property
    def num_episodes(self) -> int:
        return int(self.episode_start.shape[0])

    @property
    def gripper_dims(self) -> int:
        return int(self.meta.get("gripper_dims", 1))


def read_demos(path: str | os.PathLike) -> Demos:
    """Reads a dataset directory in the `a3_jax.dataset/1` format (no pickle)."""
    path = pathlib.Path(path)
    if not (path / "episodes.npz").is_file() or not (path / "meta.json").is_file():
        raise FileNotFoundError(f"{path} is not a dataset directory (needs episodes.npz, meta.json)")
    meta = json.loads((path / "meta.json").read_text())
    if meta.get("format", DATASET_FORMAT) != DATASET_FORMAT:
        raise ValueError(f"{path}: dataset format {meta.get('format')!r} is not {DATASET_FORMAT!r}")
    with np.load(path / "episodes.npz", allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in ARRAY_FIELDS}
    return validate(Demos(**arrays, meta=meta))


def write_demos(path: str | os.PathLike, demos: Demos) -> None:
    """Writes `demos` in the `a3_jax.dataset/1` format (used by tests and synthetic data)."""
    path = pathlib.Path(path)
    path.mkdir(parents=True, exist_ok=True)
    np.savez(path / "episodes.npz", **{name: getattr(demos, name) for name in ARRAY_FIELDS})
    (path / "meta.json").write_text(json.dumps({"format": DATASET_FORMAT, **demos.meta}, indent=2))


def as_demos(data: Any) -> Demos:
    """A `Demos` from a path, a `Demos`, or any object with the five arrays and `meta`."""
    if isinstance(data, (str, os.PathLike)):
        return read_demos(data)
    if isinstance(data, Demos):
        return validate(data)
    missing = [name for name in (*ARRAY_FIELDS, "meta") if not hasattr(data, name)]
    if missing:
        raise TypeError(f"{type(data).__name__} is not a demonstration dataset: lacks {missing}")
    return validate(Demos(*(np.asarray(getattr(data, name)) for name in ARRAY_FIELDS),
                          meta=dict(data.meta)))


def validate(demos: Demos) -> Demos:
    """Checks shapes, dtypes and episode bounds; returns the dataset with canonical dtypes."""
    obs = np.asarray(demos.obs, np.float32)
    actions = np.asarray(demos.actions, np.float32)
    start = np.asarray(demos.episode_start, np.int64)
    length = np.asarray(demos.episode_length, np.int64)
    success = np.asarray(demos.success, bool)
    name = demos.meta.get("task", "dataset")
    if obs.ndim != 2 or actions.ndim != 2 or obs.shape[0] != actions.shape[0]:
        raise ValueError(f"{name}: obs (T, obs_dim) and actions (T, A) must share T; got "
                         f"{obs.shape}, {actions.shape}")
    if not (start.ndim == length.ndim == success.ndim == 1
            and start.shape == length.shape == success.shape):
        raise ValueError(f"{name}: episode_start, episode_length, success must all be (E,)")
    if np.any(length < 1) or np.any(start < 0) or np.any(start + length > obs.shape[0]):
        raise ValueError(f"{name}: episodes must have length >= 1 and lie within the {obs.shape[0]} rows")
    if not (np.all(np.isfinite(obs)) and np.all(np.isfinite(actions))):
        raise ValueError(f"{name}: obs and actions must be finite")
    return Demos(obs, actions, start, length, success, dict(demos.meta))


def content_hash(demos: Demos) -> str:
    """SHA-256 of the arrays (not the meta): the dataset's identity in checkpoints."""
    digest = hashlib.sha256()
    for name in ARRAY_FIELDS:
        array = np.ascontiguousarray(getattr(demos, name))
        digest.update(f"{name}{array.dtype.str}{array.shape}".encode())
        digest.update(array.tobytes())
    return digest.hexdigest()


def identity(demos: Demos) -> dict:
    """What a checkpoint records about the data it was trained on."""
    return {"task": demos.task, "num_episodes": demos.num_episodes,
            "num_successful": int(demos.success.sum()), "seed": demos.meta.get("seed"),
            "content_hash": content_hash(demos)}


def successful_rows(demos: Demos) -> np.ndarray:
    """Row indices of all successful episodes, `(N,)` int64."""
    starts, lengths = demos.episode_start[demos.success], demos.episode_length[demos.success]
    if starts.size == 0:
        return np.zeros((0,), np.int64)
    return np.concatenate([np.arange(s, s + n) for s, n in zip(starts, lengths)])


def statistics(demos: Demos) -> dict[str, np.ndarray]:
    """Per-dimension mean and std of actions and observations, float32 `(A,)` / `(obs_dim,)`.

    The dataset's own `meta["stats"]` when present (the statistics it was published with),
    otherwise computed over the rows of successful episodes.
    """
    stats = demos.meta.get("stats")
    if stats:
        out = {key: np.asarray(stats[key], np.float32)
               for key in ("action_mean", "action_std", "obs_mean", "obs_std")}
    else:
        rows = successful_rows(demos)
        if rows.size == 0:
            raise ValueError(f"{demos.task}: no successful episodes to compute statistics from")
        out = {"action_mean": demos.actions[rows].mean(0), "action_std": demos.actions[rows].std(0),
               "obs_mean": demos.obs[rows].mean(0), "obs_std": demos.obs[rows].std(0)}
    if out["action_mean"].shape != demos.actions.shape[1:] or out["obs_mean"].shape != demos.obs.shape[1:]:
        raise ValueError(f"{demos.task}: stats shapes do not match the arrays")
    return {key: np.asarray(value, np.float32) for key, value in out.items()}
