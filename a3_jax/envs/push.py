"""`push`: push a block across the table into a goal region (no grasping).

Scene: the shared free-floating gripper (used closed, as a pusher), a 5 cm block (0.2 kg, random
position and yaw, table friction 0.5 so it slides rather than tips) and a goal disc (visual only).
Contacts: each finger pad with the block, the block with the table.

Action: (dx, dy, dz, gripper), see `a3_jax.envs.base`.

Observation (22,) float32, metres / unitless:
  [0:3] end-effector position, [3] finger opening, [4:7] block position, [7:13] block orientation
  (first two columns of its rotation matrix), [13:16] goal (block centre on the goal),
  [16:19] block - end effector, [19:22] goal - block.

Success: block centre within 2.5 cm of the goal in x-y, resting on the table.

Phase 1 (contact-critical): end effector within reach of the block (x-y distance below the block's
half diagonal + 3 cm) and below the block's top + 1 cm, i.e. pushing or about to.

Dynamic variant (`push_dynamic`): once, at a random step in `disturb_window`, the goal jumps to a
new random place at least 10 cm from the old goal and 12 cm from the block.

Task-specific info: "goal" (3,), the goal of the block centre.
"""

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from a3_jax.envs import base, geometry

BLOCK_HALF = 0.025  # m
BLOCK_QPOS = 6
BLOCK_DOF = 6
BLOCK_REGION = (-0.12, -0.12), (0.12, 0.12)
GOAL_REGION = (-0.16, -0.16), (0.16, 0.16)
SUCCESS_XY = 0.025
MIN_SEPARATION = 0.12


@dataclasses.dataclass(frozen=True)
class Push(base.ManipulationEnv):
    """Push a block to a goal region (see module docstring)."""

    name: str = "push"
    episode_length: int = 200

    XML: ClassVar[str] = "push.xml"
    OBS_DIM: ClassVar[int] = 22
    USE_YAW: ClassVar[bool] = False

    def _init(self, key, data):
        k_block, k_yaw, k_goal, k_hand = jax.random.split(key, 4)
        block_xy = geometry.uniform(k_block, *BLOCK_REGION)
        goal_xy = geometry.sample_separated(k_goal, *GOAL_REGION, block_xy[None], MIN_SEPARATION)
        hand = geometry.uniform(k_hand, (-0.12, -0.12, 0.12), (0.12, 0.12, 0.22))
        data = base.set_hand(data, hand, jnp.zeros(()))
        yaw = geometry.uniform(k_yaw, -jnp.pi / 4, jnp.pi / 4)
        data = base.set_free_body(data, BLOCK_QPOS, BLOCK_DOF, jnp.append(block_xy, BLOCK_HALF), yaw)
        goal = jnp.append(goal_xy, BLOCK_HALF)
        data = data.replace(mocap_pos=data.mocap_pos.at[0].set(goal.at[2].set(0.0)))
        return data, {"goal": goal}

    def _obs(self, data, info):
        ee = base.hand_pos(data)
        block, quat = base.free_body(data, BLOCK_QPOS)
        goal = info["goal"]
        return jnp.concatenate([
            ee, base.finger_opening(data)[None], block, geometry.quat_rot6(quat), goal, block - ee, goal - block,
        ])

    def _success(self, data, info):
        block, _ = base.free_body(data, BLOCK_QPOS)
        on_goal = jnp.linalg.norm(block[:2] - info["goal"][:2]) < SUCCESS_XY
        return on_goal & (jnp.abs(block[2] - BLOCK_HALF) < 0.005)

    def _phase(self, data, info):
        ee = base.hand_pos(data)
        block, _ = base.free_body(data, BLOCK_QPOS)
        near = jnp.linalg.norm(ee[:2] - block[:2]) < BLOCK_HALF * jnp.sqrt(2.0) + 0.03
        return (near & (ee[2] < block[2] + BLOCK_HALF + 0.01)).astype(jnp.int32)

    def _metrics(self, data, info):
        block, _ = base.free_body(data, BLOCK_QPOS)
        return {"goal_distance": jnp.linalg.norm(block[:2] - info["goal"][:2])}

    def _disturb(self, data, info):
        block, _ = base.free_body(data, BLOCK_QPOS)
        old = info["goal"][:2]
        xy = geometry.sample_separated(
            info["disturb_key"], *GOAL_REGION, jnp.stack([block[:2], old]), jnp.array([MIN_SEPARATION, 0.1])
        )
        goal = jnp.append(xy, BLOCK_HALF)
        data = data.replace(mocap_pos=data.mocap_pos.at[0].set(goal.at[2].set(0.0)))
        return data, {**info, "goal": goal}
