"""`reach`: move the end effector to a goal point in free space (the sanity task; no contacts).

Scene: the shared free-floating gripper and a goal marker (visual only).

Action: (dx, dy, dz, gripper), see `a3_jax.envs.base`; the gripper has no effect on success.

Observation (10,) float32, metres: [0:3] end-effector position, [3] finger opening, [4:7] goal,
[7:10] goal - end effector.

Success: end effector within 1 cm of the goal. Phase: always 0 (free space). No dynamic variant.

Expert (`expert_action`): a straight or bent path to the goal at the episode's speed.

Task-specific info: "goal" (3,), the goal point.
"""

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from a3_jax.envs import base, controllers, geometry, qpos

GOAL_LOW = (-0.2, -0.2, 0.05)
GOAL_HIGH = (0.2, 0.2, 0.25)
SUCCESS_DIST = 0.01  # m
MIN_DIST = 0.1  # m, goal to initial end effector


@dataclasses.dataclass(frozen=True)
class Reach(base.ManipulationEnv):
    """Reach a random goal point (see module docstring)."""

    episode_length: int = 50

    TASK: ClassVar[str] = "reach"
    XML: ClassVar[str] = "reach.xml"
    OBS_DIM: ClassVar[int] = 10
    USE_YAW: ClassVar[bool] = False

    def _init(self, key, data):
        k_goal, k_hand = jax.random.split(key)
        hand = geometry.uniform(k_hand, (-0.15, -0.15, 0.08), (0.15, 0.15, 0.22))
        # at least 10 cm away, so every episode is a real reach
        goal = geometry.sample_separated(k_goal, GOAL_LOW, GOAL_HIGH, hand[None], MIN_DIST)
        data = qpos.set_hand(data, hand, jnp.zeros(()))
        data = data.replace(mocap_pos=data.mocap_pos.at[0].set(goal))
        return data, {"goal": goal}

    def _obs(self, data, info):
        ee, goal = qpos.hand_pos(data), info["goal"]
        return jnp.concatenate([ee, qpos.finger_opening(data)[None], goal, goal - ee])

    def _success(self, data, info):
        return jnp.linalg.norm(qpos.hand_pos(data) - info["goal"]) < SUCCESS_DIST

    def _phase(self, data, info):
        return jnp.zeros((), jnp.int32)

    def _metrics(self, data, info):
        return {"goal_distance": jnp.linalg.norm(qpos.hand_pos(data) - info["goal"])}

    def expert_action(self, state, mode):
        """Straight or bent path to the goal at the episode's speed; the gripper state is a mode too."""
        ee = qpos.hand_pos(state.data)
        move = controllers.toward(ee, state.info["goal"], mode.speed * self.xyz_scale, mode.arc)
        return controllers.to_action(self, move, jnp.zeros(()), jnp.where(mode.side > 0, 1.0, -1.0))
