"""Policy directories: a trained action expert saved for inference, and the bundled ones by name.

A policy directory holds

    policy.json     {"format": "a3_jax.policy/2", "model": ModelConfig fields, "checksums": {...},
                     optional "mode_scale" (A³'s calibrated ε/τ unit) and "default_horizon" (the
                     execution horizon fixed in advance), read into the policy object,
                     plus free-form metadata: "tasks" (task names in task-id order), "datasets", ...,
                     and "sha256", the seal of the file itself (`a3_jax.integrity`)}
    arrays/         orbax arrays: {"variables": {"params", "obs_stats"}, "normalization": {mean, std}}
    training.json   (optional) how it was trained, written by whoever trained it

Only the inference weights (the EMA weights, by `a3_jax.train` convention) are stored, not the
optimiser state; `a3_jax.train.checkpoint` holds full training state. Bundled policies live in
`a3_jax/checkpoints/<name>/` and load with `load(name)`. Loading checks the format, the seal of
policy.json (format /2; /1 files, written before the seal, are read without) and every array's
SHA-256; `seal` upgrades a /1 directory in place after checking its arrays.
"""

import dataclasses
import importlib.resources
import pathlib
import shutil
from typing import Any

import jax
import numpy as np

from a3_jax import integrity
from a3_jax.models.config import ModelConfig
from a3_jax.models.policy import init_params, make_policy
from a3_jax.models.serialization import (CheckpointError, PathLike, abstract_tree, read_json,
                                         restore_tree, save_tree, tree_checksums, verify_checksums,
                                         write_json)
from a3_jax.policy import FlaxPolicy, Normalization, PolicyParams

FORMAT = "a3_jax.policy/2"
READS = (FORMAT, "a3_jax.policy/1")
"""Formats `load_policy` accepts: /2 is /1 with policy.json sealed by its own SHA-256."""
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
    meta = _read_meta(directory)
    try:
        config = ModelConfig.from_dict(meta["model"]).validate()
    except (KeyError, TypeError, ValueError) as error:
        raise CheckpointError(f"{directory}: invalid model config in policy.json: {error}") from error
    expected = jax.eval_shape(lambda: _to_tree(init_params(config, jax.random.key(0))))
    tree = restore_tree(directory / ARRAYS, abstract_tree(expected))
    verify_checksums(tree, meta.get("checksums", {}), directory)
    # Uncommitted (free to move): a jitted call may place them, e.g. on an `a3_jax.spread` mesh.
    tree = jax.tree.map(lambda x: jax.device_put(np.asarray(x)), tree)
    try:
        policy = dataclasses.replace(make_policy(config), mode_scale=meta.get("mode_scale"),
                                     default_horizon=meta.get("default_horizon"))
    except ValueError as error:
        raise CheckpointError(f"{directory}: invalid policy.json: {error}") from error
    return policy, _from_tree(tree)


def _read_meta(directory: pathlib.Path) -> dict:
    """policy.json, of a format of `READS`, its seal checked (required from /2 on) and removed."""
    path = directory / POLICY_JSON
    try:
        meta = integrity.read_object(path, "policy metadata (policy.json)", READS)
        return integrity.check_seal(meta, path) if meta["format"] == FORMAT else meta
    except integrity.FileError as error:
        raise CheckpointError(str(error)) from None


def seal(name_or_dir: PathLike) -> pathlib.Path:
    """Upgrades a policy directory written before policy.json was sealed (format /1) to /2, in place.

    The one-off for existing directories (new ones are sealed by `save_policy` and `declare`): the
    policy is loaded first, so its arrays are checked against their stored SHA-256s, then
    policy.json (and training.json, if present) is rewritten with its seal. Sealing a sealed
    directory rewrites it unchanged. Returns the directory.
    """
    directory = _resolve(name_or_dir)
    load_policy(directory)
    meta = _read_meta(directory)
    write_json(directory / POLICY_JSON, {**meta, "format": FORMAT})
    if (directory / TRAINING_JSON).is_file():
        write_json(directory / TRAINING_JSON, read_json(directory / TRAINING_JSON, "training record"))
    return directory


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
    with them before anything is written, and policy.json is sealed again (format /2).
    """
    path = _resolve(name) / POLICY_JSON
    meta = {**_read_meta(path.parent), **fields, "format": FORMAT}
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
