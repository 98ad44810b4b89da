"""Open-loop play: a per-step policy (a scripted expert, random actions) acts on a batch of episodes.

`vmap` over episodes, `lax.scan` over the time limit, fixed shapes; no action chunks, no commitment
(that is `a3_jax.eval.rollout`). `play(env, policy, keys)` is one pure function (jit it whole, or
call it inside a larger jitted program). `play_compiled(env, policy, keys)` computes the same thing
from the host with two compiled pieces,
the batched reset and the batched episode scan; a task and its `_dynamic` variant then share the
compiled scan (their step programs are identical; only their resets differ), which JAX's persistent
compilation cache, where enabled, turns into one compilation instead of two.
"""

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from a3_jax.envs.base import State

Policy = Callable[[State, jax.Array], jax.Array]


class Episodes(NamedTuple):
    """A batch of B played episodes of fixed length T = env.episode_length.

    Attributes:
      obs: (B, T, obs_dim) float32, observation before each action.
      actions: (B, T, action_dim) float32, the policy's actions (as given, before the env sanitises).
      valid: (B, T) bool, the episode was not yet done before this action; steps after the end
        are computed by the absorbing env (`a3_jax.absorbing`) and must be ignored.
      phase: (B, T) int32, `info["phase"]` of the state each action was taken in.
      success: (B,) bool, success at the end of the episode (the final state's, latched by the
        absorbing env).
      length: (B,) int32, number of valid steps (actions until success or the time limit).
      final: the final `State`, batched.
    """

    obs: jax.Array
    actions: jax.Array
    valid: jax.Array
    phase: jax.Array
    success: jax.Array
    length: jax.Array
    final: State


def reset_keys(keys: jax.Array) -> jax.Array:
    """(B, 2) episode keys -> (B, 2) reset keys: `fold_in(key, 0)`."""
    return jax.vmap(lambda k: jax.random.fold_in(k, 0))(keys)


def _scan(env, policy: Policy, states: State, keys: jax.Array) -> Episodes:
    """Steps B reset states to the time limit; policy keys are `split(fold_in(key, 1), T)`."""

    def one(state, key):
        def body(state, step_key):
            action = policy(state, step_key)
            out = (state.obs, action, ~state.done, state.info["phase"])
            return env.step(state, action), out

        step_keys = jax.random.split(jax.random.fold_in(key, 1), env.episode_length)
        return jax.lax.scan(body, state, step_keys)

    final, (obs, actions, valid, phase) = jax.vmap(one)(states, keys)
    return Episodes(obs, actions, valid, phase, final.success, jnp.sum(valid, axis=1, dtype=jnp.int32), final)


def play(env, policy: Policy, keys: jax.Array) -> Episodes:
    """Runs one episode per key, to the time limit, with `policy(state, key) -> action`.

    Episode i is reset with `fold_in(keys[i], 0)` and the policy's per-step keys come from
    `fold_in(keys[i], 1)`, so an episode depends on its own key only (not on the batch).

    Args:
      env: an environment (`reset`, `step`, `episode_length`), hashable.
      policy: pure function of a single (unbatched) state and a PRNG key, hashable.
      keys: (B, 2) uint32 raw PRNG keys.

    Returns:
      `Episodes`, B of them.
    """
    states = jax.vmap(env.reset)(reset_keys(keys))
    return _scan(env, policy, states, keys)


@functools.partial(jax.jit, static_argnums=0)
def _reset_jit(env, keys):
    return jax.vmap(env.reset)(reset_keys(keys))


_scan_jit = jax.jit(_scan, static_argnums=(0, 1))


def play_compiled(env, policy: Policy, keys: jax.Array) -> Episodes:
    """`play` from the host, as two compiled programs (batched reset, batched episode scan)."""
    return _scan_jit(env, policy, _reset_jit(env, keys), keys)


def play_stats(env, policy: Policy, num_episodes: int, key: jax.Array, chunk_size: int = 4096) -> dict:
    """Success rate and episode lengths of `policy` on `num_episodes` episodes (host loop over chunks).

    Episode i uses the key `fold_in(key, i)`; the last chunk is padded to `chunk_size` (one compile)
    and the padding discarded.

    Returns:
      {"episodes", "success_rate", "mean_length", "p95_length", "max_length", "mean_length_success",
       "seconds" (wall time, compile included)}; lengths in control steps.
    """
    import math
    import time

    import numpy as np

    batch = min(chunk_size, num_episodes)
    success, length = [], []
    start = time.perf_counter()
    for c in range(math.ceil(num_episodes / batch)):
        first = c * batch
        count = min(batch, num_episodes - first)
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(first, first + batch, dtype=jnp.uint32))
        result = play_compiled(env, policy, keys)
        success.append(np.asarray(result.success)[:count])
        length.append(np.asarray(result.length)[:count])
    success, length = np.concatenate(success), np.concatenate(length)
    return {
        "episodes": int(num_episodes),
        "success_rate": float(success.mean()),
        "mean_length": float(length.mean()),
        "p95_length": float(np.percentile(length, 95)),
        "max_length": int(length.max()),
        "mean_length_success": float(length[success].mean()) if success.any() else None,
        "seconds": time.perf_counter() - start,
    }
