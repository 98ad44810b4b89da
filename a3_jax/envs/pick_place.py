"""`pick_place`: grasp a block, lift it, carry it and put it down on a target region of the table.

Scene: the shared free-floating gripper, a 4 cm block (0.1 kg, random position and yaw) and a target
disc (visual only). Contacts: each finger pad with the block, the block with the table.

Action: (dx, dy, dz, dyaw, gripper), see `a3_jax.envs.base`.

Observation (24,) float32, metres / unitless:
  [0:3] end-effector position, [3:5] (cos, sin) end-effector yaw, [5] finger opening,
  [6:9] block position, [9:15] block orientation (first two columns of its rotation matrix),
  [15:18] goal (block centre resting on the target), [18:21] block - end effector,
  [21:24] goal - block.

Success: block centre within 2 cm of the target in x-y, resting on the table (centre height within
5 mm of its half size), upright, and released (gripper commanded open, opening > block width + 8 mm).

Phase 1 (contact-critical): end effector within 5 cm of the block while the block is within 3 cm of
the table (grasping it, or placing it).

Dynamic variant (`pick_place_dynamic`): once, at a random step in `disturb_window`, the target jumps
to a new random place at least 10 cm from the old target and from the block.

Expert (`expert_action`): grasp, lift, carry over the target, put down, release
(`controllers.grasp_carry_place`).

Task-specific info: "goal" (3,), the target of the block centre.
"""

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from a3_jax.envs import base, controllers, geometry, qpos

BOX_HALF = 0.02  # m
BOX_QPOS = 6  # qpos address of the block's free joint
BOX_DOF = 6
REGION_LOW = (-0.15, -0.15)
REGION_HIGH = (0.15, 0.15)
SUCCESS_XY = 0.02
MIN_SEPARATION = 0.12  # m, block to target at reset


@dataclasses.dataclass(frozen=True)
class PickPlace(base.ManipulationEnv):
    """Pick-and-place of one block onto a target region (see module docstring)."""

    episode_length: int = 120

    TASK: ClassVar[str] = "pick_place"
    XML: ClassVar[str] = "pick_place.xml"
    OBS_DIM: ClassVar[int] = 24
    USE_YAW: ClassVar[bool] = True
    HAS_DYNAMIC: ClassVar[bool] = True

    def _init(self, key, data):
        k_box, k_yaw, k_goal, k_hand, k_hyaw = jax.random.split(key, 5)
        box_xy = geometry.uniform(k_box, REGION_LOW, REGION_HIGH)
        goal_xy = geometry.sample_separated(k_goal, REGION_LOW, REGION_HIGH, box_xy[None], MIN_SEPARATION)
        hand = geometry.uniform(k_hand, (-0.12, -0.12, 0.12), (0.12, 0.12, 0.22))
        data = qpos.set_hand(data, hand, geometry.uniform(k_hyaw, -0.3, 0.3))
        box_yaw = geometry.uniform(k_yaw, -jnp.pi / 4, jnp.pi / 4)
        data = qpos.set_free_body(data, BOX_QPOS, BOX_DOF, jnp.append(box_xy, BOX_HALF), box_yaw)
        goal = jnp.append(goal_xy, BOX_HALF)
        data = data.replace(mocap_pos=data.mocap_pos.at[0].set(goal.at[2].set(0.0)))
        return data, {"goal": goal}

    def _obs(self, data, info):
        ee, yaw = qpos.hand_pos(data), qpos.hand_yaw(data)
        box, quat = qpos.free_body(data, BOX_QPOS)
        goal = info["goal"]
        return jnp.concatenate([
            ee, jnp.stack([jnp.cos(yaw), jnp.sin(yaw), qpos.finger_opening(data)]),
            box, geometry.quat_rot6(quat), goal, box - ee, goal - box,
        ])

    def _success(self, data, info):
        box, quat = qpos.free_body(data, BOX_QPOS)
        on_target = jnp.linalg.norm(box[:2] - info["goal"][:2]) < SUCCESS_XY
        resting = jnp.abs(box[2] - BOX_HALF) < 0.005
        upright = geometry.quat_up_z(quat) > 0.95
        released = ~qpos.gripper_closing(data) & (qpos.finger_opening(data) > 2 * BOX_HALF + 0.008)
        return on_target & resting & upright & released

    def _phase(self, data, info):
        box, _ = qpos.free_body(data, BOX_QPOS)
        near = jnp.linalg.norm(qpos.hand_pos(data) - box) < 0.05
        return (near & (box[2] < BOX_HALF + 0.03)).astype(jnp.int32)

    def _metrics(self, data, info):
        box, _ = qpos.free_body(data, BOX_QPOS)
        return {"goal_distance": jnp.linalg.norm(box - info["goal"])}

    def _disturb(self, data, info):
        box, _ = qpos.free_body(data, BOX_QPOS)
        anchors = jnp.stack([box[:2], info["goal"][:2]])
        xy = geometry.sample_separated(info["disturb_key"], REGION_LOW, REGION_HIGH, anchors, 0.1)
        goal = jnp.append(xy, BOX_HALF)
        data = data.replace(mocap_pos=data.mocap_pos.at[0].set(goal.at[2].set(0.0)))
        return data, {**info, "goal": goal}

    def expert_action(self, state, mode):
        """Grasps the block, carries it over the target, puts it down and releases it."""
        return controllers.place_block(self, state, mode, BOX_QPOS, BOX_HALF, state.info["goal"],
                                       place_xy_tol=0.006, lift=0.03)
