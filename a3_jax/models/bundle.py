"""Policy directories: a trained action expert saved for inference, and the bundled ones by name.

A policy directory holds

    policy.json     {"format": "a3_jax.policy/1", "model": ModelConfig fields, "checksums": {...},
                     optional "mode_scale" (A³'s calibrated ε/τ unit) and "default_horizon" (the
                     execution horizon fixed in advance), read into the policy object,
                     plus free-form metadata: "tasks" (task names in task-id order), "datasets", ...}
    arrays/         orbax arrays: {"variables": {"params", "obs_stats"}, "normalization": {mean, std}}
    training.json   (optional) how it was trained, written by whoever trained it

Only the inference weights (the EMA weights, by `a3_jax.train` convention) are stored, not the
optimiser state; `a3_jax.train.checkpoint` holds full training state. Bundled policies live in
`a3_jax/checkpoints/<name>/` and load with `load(name)`.
"""

import dataclasses
import importlib.resources
import pathlib
import shutil
from typing import Any

import jax

from a3_jax.models.config import ModelConfig
from a3_jax.models.policy import init_params, make_policy
from a3_jax.models.serialization import (CheckpointError, PathLike, abstract_tree, read_json,
                                         restore_tree, save_tree, tree_checksums, verify_checksums,
                                         write_json)
from a3_jax.policy import FlaxPolicy, Normalization, PolicyParams

FORMAT = "a3_jax.policy/1"
POLICY_JSON = "policy.json"
TRAINING_JSON = "training.json"
ARRAYS = "arrays"


def _to_tree(params: PolicyParams) -> dict:
    return {"variables": params.variables,
            "normalization": {"mean": params.normalization.mean, "std": params.normalization.std}}


def _from_tree(tree: dict) -> PolicyParams:
    norm = tree["normalization"]
    return PolicyParams(tree["variables"], Normalization(norm["mean"], norm["std"]))


def save_policy(directory: PathLike, config: ModelConfig, params: PolicyParams, *,
                overwrite: bool = False, **metadata: Any) -> pathlib.Path:
    """Writes `params` of the model `config` to `directory` (see the module doc for the layout).

    Args:
      directory: target directory (created).
      config: the complete `ModelConfig` the params belong to.
      params: `PolicyParams` of `make_policy(config)`.
      overwrite: replace an existing policy there; otherwise that is an error.
      **metadata: JSON-serialisable facts stored in policy.json (e.g. `tasks=[...]`).

    Returns:
      the directory, as a `pathlib.Path`.
    """
    directory = pathlib.Path(directory)
    config.validate()
    if (directory / POLICY_JSON).exists() or (directory / ARRAYS).exists():
        if not overwrite:
            raise FileExistsError(f"a policy already exists at {directory}; pass overwrite=True")
        shutil.rmtree(directory / ARRAYS, ignore_errors=True)
        (directory / POLICY_JSON).unlink(missing_ok=True)
    expected = jax.eval_shape(lambda: init_params(config, jax.random.key(0)))
    if jax.tree.structure(expected) != jax.tree.structure(params) or any(
            a.shape != b.shape for a, b in zip(jax.tree.leaves(expected), jax.tree.leaves(params))):
        raise ValueError("params do not match the model config")
    directory.mkdir(parents=True, exist_ok=True)
    tree = _to_tree(params)
    save_tree(directory / ARRAYS, tree)
    write_json(directory / POLICY_JSON, {"format": FORMAT, "model": config.to_dict(),
                                         "checksums": tree_checksums(tree), **metadata})
    return directory


def load_policy(directory: PathLike) -> tuple[FlaxPolicy, PolicyParams]:
    """Loads a policy directory written by `save_policy`.

    Returns:
      `(policy, params)`: a `FlowPolicy` and its `PolicyParams`, ready for `a3_jax.commit`.

    Raises:
      CheckpointError: missing, truncated or corrupted files, or a format this version cannot read.
    """
    directory = pathlib.Path(directory)
    meta = read_json(directory / POLICY_JSON, "policy metadata (policy.json)")
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise CheckpointError(f"{directory}: format {meta.get('format') if isinstance(meta, dict) else None!r}"
                              f" is not {FORMAT!r}")
    try:
        config = ModelConfig.from_dict(meta["model"]).validate()
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{directory}: invalid model config in policy.json: {error}") from error
    expected = jax.eval_shape(lambda: _to_tree(init_params(config, jax.random.key(0))))
    tree = restore_tree(directory / ARRAYS, abstract_tree(expected))
    verify_checksums(tree, meta.get("checksums", {}), directory)
    try:
        policy = dataclasses.replace(make_policy(config), mode_scale=meta.get("mode_scale"),
                                     default_horizon=meta.get("default_horizon"))
    except ValueError as error:
        raise CheckpointError(f"{directory}: invalid policy.json: {error}") from error
    return policy, _from_tree(tree)


def bundled_root() -> pathlib.Path:
    """The package directory of the bundled policies, `a3_jax/checkpoints/`."""
    return pathlib.Path(str(importlib.resources.files("a3_jax") / "checkpoints"))


def available() -> list[str]:
    """Names of the bundled policies."""
    root = bundled_root()
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if (p / POLICY_JSON).is_file())


def _resolve(name_or_dir: PathLike) -> pathlib.Path:
    path = pathlib.Path(name_or_dir)
    if (path / POLICY_JSON).is_file():
        return path
    if isinstance(name_or_dir, str) and "/" not in name_or_dir and (
            bundled_root() / name_or_dir / POLICY_JSON).is_file():
        return bundled_root() / name_or_dir
    raise CheckpointError(f"no policy named {str(name_or_dir)!r}: not a policy directory, and the "
                          f"bundled policies are {available() or 'none (train them with benchmarks/train_bundled.py)'}")


def load(name: str) -> tuple[FlaxPolicy, PolicyParams]:
    """Loads a bundled policy by name (e.g. `"push"`), or a policy directory by path.

    Returns:
      `(policy, params)`; `info(name)["tasks"]` lists the task names in task-id order.
    """
    return load_policy(_resolve(name))


def declare(name: str, **fields: Any) -> None:
    """Adds or replaces metadata fields (e.g. `mode_scale`, `default_horizon`) in a policy's policy.json.

    The arrays and their checksums are untouched; the fields are validated by loading the policy
    with them before anything is written.
    """
    path = _resolve(name) / POLICY_JSON
    meta = read_json(path, "policy metadata (policy.json)")
    meta.update(fields)
    config = ModelConfig.from_dict(meta["model"])
    try:
        dataclasses.replace(make_policy(config), mode_scale=meta.get("mode_scale"),
                            default_horizon=meta.get("default_horizon"))
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from error
    write_json(path, meta)


def info(name: str) -> dict:
    """policy.json of a bundled policy (or directory), with training.json under "training" if any."""
    directory = _resolve(name)
    meta = read_json(directory / POLICY_JSON, "policy metadata (policy.json)")
    if (directory / TRAINING_JSON).is_file():
        meta["training"] = read_json(directory / TRAINING_JSON, "training record")
    return meta
