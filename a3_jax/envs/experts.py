"""Scripted experts: pure JAX state-feedback controllers, multimodal across episodes.

    expert = a3_jax.envs.experts.make(env)        # env: any registered env (or a perturbed wrapper)
    action = expert(state, key)                   # (env.action_dim,) float32 in [-1, 1]

Each task defines its expert in its own module (`ManipulationEnv.expert_action(state, mode)`, written
with `a3_jax.envs.controllers`); `make` asks the env for it. An expert reads the privileged physics
state (`state.data`, `state.info`), never `state.obs`, so observation perturbations do not affect it.
It keeps no memory: each action is a function of the current state and of the episode's mode
(`controllers.episode_mode`, derived from `state.info["episode_key"]`), so demonstrations of one
episode are consistent while the modes differ across episodes. Being state feedback, the experts
react to the dynamic variants' displacements. `key` adds optional Gaussian action noise
(`noise` > 0) for perturbed demonstrations; with `noise=0` it is unused.
"""

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from a3_jax.envs import base, controllers


@dataclasses.dataclass(frozen=True)
class ScriptedExpert:
    """The scripted expert of one task: `expert(state, key) -> action`. Hashable (a static jit arg).

    Attributes:
      env: the (unwrapped) environment whose task it solves; gives the action layout and scales.
      noise: std of Gaussian noise added to the continuous action entries (action units), then
        clipped to [-1, 1]; 0 for clean demonstrations.
    """

    env: Any
    noise: float = 0.0

    def __post_init__(self):
        hook = getattr(type(self.env), "expert_action", base.ManipulationEnv.expert_action)
        if hook is base.ManipulationEnv.expert_action:
            raise ValueError(f"no expert for env {self.env.name!r}: {type(self.env).__name__} "
                             "defines no expert_action(state, mode)")
        if not self.noise >= 0:
            raise ValueError(f"expert noise must be >= 0, got {self.noise}")

    def __call__(self, state: base.State, key: jax.Array) -> jax.Array:
        """(unbatched state, PRNG key) -> (action_dim,) float32 action in [-1, 1]."""
        action = self.env.expert_action(state, controllers.episode_mode(state))
        if self.noise > 0:
            eps = self.noise * jax.random.normal(key, action.shape)
            action = jnp.clip(action + eps.at[-1].set(0.0), -1.0, 1.0)
        return action


def make(env, noise: float = 0.0) -> ScriptedExpert:
    """Returns the scripted expert of `env`'s task.

    Args:
      env: a registered environment or a wrapper around one (anything with `.unwrapped`).
      noise: std of Gaussian action noise (action units); 0 for clean demonstrations.

    Returns:
      `expert(state, key) -> (action_dim,) float32`, pure, jittable and hashable.

    Raises:
      ValueError: the task defines no `expert_action`, or `noise` < 0.
    """
    return ScriptedExpert(getattr(env, "unwrapped", env), float(noise))
