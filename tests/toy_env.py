"""A tiny pure-JAX point-reaching environment with the suite's interface, for harness tests."""

import dataclasses
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp


@flax.struct.dataclass
class PointState:
    data: Any
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    success: jax.Array
    info: dict
    metrics: dict


@dataclasses.dataclass(frozen=True)
class PointReach:
    """A 2-D point moves by `action[:2] · action_scale`; success within `tolerance` of the goal.

    Observation `(4,)`: position, goal. Action `(3,)`: dx, dy, and an unused gripper command.
    Phase 1 (contact-critical) within `4·tolerance` of the goal.
    """

    episode_length: int = 20
    tolerance: float = 0.05
    speed: float = 0.1
    obs_dim: int = 4
    action_dim: int = 3
    name: str = "point_reach"

    @property
    def action_scale(self):
        return (self.speed, self.speed, 1.0)

    def _obs(self, pos, goal):
        return jnp.concatenate([pos, goal])

    def reset(self, key):
        k_pos, k_goal = jax.random.split(key)
        pos = jax.random.uniform(k_pos, (2,), minval=-1, maxval=1)
        goal = jax.random.uniform(k_goal, (2,), minval=-1, maxval=1)
        return self._finish(pos, goal, jnp.int32(0))

    def _finish(self, pos, goal, step):
        dist = jnp.linalg.norm(pos - goal)
        success = dist < self.tolerance
        done = success | (step >= self.episode_length)
        info = {"step": step, "phase": (dist < 4 * self.tolerance).astype(jnp.int32), "goal": goal}
        return PointState(pos, self._obs(pos, goal), -dist, done, success, info, {})

    def step(self, state, action):
        pos = state.data + jnp.clip(action[:2], -1, 1) * self.speed
        return self._finish(pos, state.info["goal"], state.info["step"] + 1)


def expert_action(obs, speed=0.1):
    """Straight to the goal at full speed, (3,)."""
    delta = (obs[2:] - obs[:2]) / speed
    return jnp.concatenate([jnp.clip(delta, -1, 1), jnp.ones(1)])


@dataclasses.dataclass(frozen=True)
class PointPolicy:
    """A flow policy that plans the straight path to the goal of `PointReach`.

    Its target chunk moves at full speed toward the goal and stops there; positions ≥
    `scatter_from` keep their noise (zero velocity field), so A³ commits about `scatter_from`.
    `stall=True` plans zero motion (episodes then always run to the time limit).
    """

    horizon: int = 5
    action_dim: int = 3
    speed: float = 0.1
    scatter_from: int | None = None
    stall: bool = False

    def encode(self, params, obs):
        def step(remaining, _):
            a = jnp.clip(remaining / self.speed, -1, 1)
            return remaining - a * self.speed, a

        _, moves = jax.lax.scan(step, obs[2:] - obs[:2], None, length=self.horizon)
        moves = jnp.zeros_like(moves) if self.stall else moves
        return jnp.concatenate([moves, jnp.ones((self.horizon, 1))], axis=1)

    def velocity(self, params, ctx, x_t, t):
        v = (x_t - ctx) / t
        if self.scatter_from is None:
            return v
        return jnp.where(jnp.arange(self.horizon)[:, None] >= self.scatter_from, 0.0, v)
