"""Batched episodes: `vmap` over episodes, `lax.scan` over the time limit, fixed shapes."""

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

from a3_jax.envs.base import State

Policy = Callable[[State, jax.Array], jax.Array]


class Rollout(NamedTuple):
    """A batch of episodes of fixed length T = env.episode_length.

    Attributes:
      obs: (B, T, obs_dim) float32, observation before each action.
      actions: (B, T, action_dim) float32, the policy's actions (as given, before the env sanitises).
      valid: (B, T) bool, the episode was not yet done before this action (steps after the end
        are computed by the absorbing env and must be ignored).
      phase: (B, T) int32, `info["phase"]` of the state each action was taken in.
      success: (B,) bool, success at the end of the episode.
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


def rollout(env, policy: Policy, keys: jax.Array) -> Rollout:
    """Runs one episode per key, to the time limit, with `policy(state, key) -> action`.

    Episode i is reset with `fold_in(keys[i], 0)` and the policy's per-step keys come from
    `fold_in(keys[i], 1)`, so an episode depends on its own key only (not on the batch).

    Args:
      env: an environment (`reset`, `step`, `episode_length`).
      policy: pure function of a single (unbatched) state and a PRNG key.
      keys: (B, 2) uint32 raw PRNG keys.

    Returns:
      A `Rollout` of B episodes. Jit it with `jax.jit(rollout, static_argnums=(0, 1))`.
    """

    def one(key):
        state = env.reset(jax.random.fold_in(key, 0))

        def body(carry, step_key):
            state = carry
            action = policy(state, step_key)
            next_state = env.step(state, action)
            out = (state.obs, action, ~state.done, state.info["phase"])
            return next_state, out

        step_keys = jax.random.split(jax.random.fold_in(key, 1), env.episode_length)
        final, (obs, actions, valid, phase) = jax.lax.scan(body, state, step_keys)
        return obs, actions, valid, phase, final

    obs, actions, valid, phase, final = jax.vmap(one)(keys)
    return Rollout(
        obs=obs,
        actions=actions,
        valid=valid,
        phase=phase,
        success=final.success,
        length=jnp.sum(valid, axis=1, dtype=jnp.int32),
        final=final,
    )
