"""Batched expert rollouts to a demonstration `Dataset` (`a3 collect` calls this)."""

import math
import os
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

import a3_jax
from a3_jax.data.dataset import FORMAT, Dataset, compute_stats, save


def episode_keys(key: jax.Array, first: int, count: int) -> jax.Array:
    """(count, 2) keys of episodes first .. first + count - 1: `fold_in(key, i)` (batch-independent)."""
    return jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(first, first + count, dtype=jnp.uint32))


def collect(
    env,
    expert: Callable,
    num_episodes: int,
    key,
    out: str | None = None,
    *,
    chunk_size: int = 256,
    progress: bool = True,
    overwrite: bool = False,
    extra_meta: dict | None = None,
) -> Dataset:
    """Runs `expert` on `num_episodes` episodes of `env`, batched, and returns (and optionally saves) them.

    Episodes run in chunks of `chunk_size` (`a3_jax.envs.play.play_compiled`: a compiled `vmap` +
    `lax.scan` over the time limit; the last chunk is padded and the padding discarded). Episode i
    uses the key `fold_in(key, i)`, so the dataset depends only on the key (or seed) and
    `num_episodes`, not on `chunk_size`. An episode's steps are its `valid` ones (`Episodes.length`
    of them: up to and including the step that ended it); its success is the absorbing final
    state's (`a3_jax.absorbing`).

    Args:
      env: an environment (e.g. `a3_jax.envs.make("pick_place")`, possibly perturbed).
      expert: `expert(state, key) -> action`, e.g. `a3_jax.envs.experts.make(env)`.
      num_episodes: E >= 1.
      key: an int seed or a raw (2,) uint32 PRNG key.
      out: if given, the dataset directory to write (see `a3_jax.data.dataset`).
      chunk_size: episodes per compiled batch.
      progress: show a tqdm progress bar.
      overwrite: replace an existing `out`.
      extra_meta: further JSON-serialisable entries for `meta.json` (e.g. the expert's noise).

    Returns:
      The `Dataset` (all episodes, successful or not; stats over the successful ones).
    """
    from a3_jax.envs.play import play_compiled  # MuJoCo is an extra; the format needs none

    if num_episodes < 1 or chunk_size < 1:
        raise ValueError(f"num_episodes and chunk_size must be >= 1, got {num_episodes}, {chunk_size}")
    if out is not None and os.path.exists(out) and not overwrite:
        raise FileExistsError(f"{out} exists; pass overwrite=True (CLI: --overwrite) to replace it")
    seed = None
    if isinstance(key, (int, np.integer)):
        seed = int(key)
        key = jax.random.PRNGKey(seed)
    batch = min(chunk_size, num_episodes)
    obs, actions, lengths, success = [], [], [], []
    with tqdm(total=num_episodes, desc=f"collect {getattr(env, 'name', 'env')}", unit="ep", disable=not progress) as bar:
        for c in range(math.ceil(num_episodes / batch)):
            first = c * batch
            count = min(batch, num_episodes - first)
            result = jax.device_get(play_compiled(env, expert, episode_keys(key, first, batch)))
            for i in range(count):
                n = int(result.length[i])
                obs.append(np.asarray(result.obs[i, :n], np.float32))
                actions.append(np.asarray(result.actions[i, :n], np.float32))
                lengths.append(n)
                success.append(bool(result.success[i]))
            bar.update(count)
    episode_length = np.asarray(lengths, np.int64)
    episode_start = np.concatenate([[0], np.cumsum(episode_length)[:-1]]).astype(np.int64)
    obs = np.concatenate(obs)
    actions = np.concatenate(actions)
    success = np.asarray(success, bool)
    meta = {
        "format": FORMAT,
        "task": env.name,
        "num_episodes": int(num_episodes),
        "seed": seed,
        "obs_dim": int(env.obs_dim),
        "action_dim": int(env.action_dim),
        "gripper_dims": int(env.gripper_dims),
        "action_scale": [float(s) for s in env.action_scale],
        "episode_length": int(env.episode_length),
        "control_dt": float(env.control_dt),
        "stats": compute_stats(obs, actions, episode_start, episode_length, success),
        "expert_success_rate": float(success.mean()),
        "a3_jax_version": a3_jax.__version__,
        "jax_version": jax.__version__,
        **(extra_meta or {}),
    }
    dataset = Dataset(obs, actions, episode_start, episode_length, success, meta)
    if out is not None:
        save(dataset, out, overwrite=overwrite)
    return dataset
