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

Expert (`expert_action`): the closed fingers go behind the block, on the line through its centre and
the goal (or a corner, for a two-leg route), descend, and push along that line.

Task-specific info: "goal" (3,), the goal of the block centre.
"""

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from a3_jax.envs import base, controllers, geometry, qpos, scene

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

    episode_length: int = 200

    TASK: ClassVar[str] = "push"
    XML: ClassVar[str] = "push.xml"
    OBS_DIM: ClassVar[int] = 22
    USE_YAW: ClassVar[bool] = False
    HAS_DYNAMIC: ClassVar[bool] = True

    def _init(self, key, data):
        k_block, k_yaw, k_goal, k_hand = jax.random.split(key, 4)
        block_xy = geometry.uniform(k_block, *BLOCK_REGION)
        goal_xy = geometry.sample_separated(k_goal, *GOAL_REGION, block_xy[None], MIN_SEPARATION)
        hand = geometry.uniform(k_hand, (-0.12, -0.12, 0.12), (0.12, 0.12, 0.22))
        data = qpos.set_hand(data, hand, jnp.zeros(()))
        yaw = geometry.uniform(k_yaw, -jnp.pi / 4, jnp.pi / 4)
        data = qpos.set_free_body(data, BLOCK_QPOS, BLOCK_DOF, jnp.append(block_xy, BLOCK_HALF), yaw)
        goal = jnp.append(goal_xy, BLOCK_HALF)
        data = data.replace(mocap_pos=data.mocap_pos.at[0].set(goal.at[2].set(0.0)))
        return data, {"goal": goal}

    def _obs(self, data, info):
        ee = qpos.hand_pos(data)
        block, quat = qpos.free_body(data, BLOCK_QPOS)
        goal = info["goal"]
        return jnp.concatenate([
            ee, qpos.finger_opening(data)[None], block, geometry.quat_rot6(quat), goal, block - ee, goal - block,
        ])

    def _success(self, data, info):
        block, _ = qpos.free_body(data, BLOCK_QPOS)
        on_goal = jnp.linalg.norm(block[:2] - info["goal"][:2]) < SUCCESS_XY
        return on_goal & (jnp.abs(block[2] - BLOCK_HALF) < 0.005)

    def _phase(self, data, info):
        ee = qpos.hand_pos(data)
        block, _ = qpos.free_body(data, BLOCK_QPOS)
        near = jnp.linalg.norm(ee[:2] - block[:2]) < BLOCK_HALF * jnp.sqrt(2.0) + 0.03
        return (near & (ee[2] < block[2] + BLOCK_HALF + 0.01)).astype(jnp.int32)

    def _metrics(self, data, info):
        block, _ = qpos.free_body(data, BLOCK_QPOS)
        return {"goal_distance": jnp.linalg.norm(block[:2] - info["goal"][:2])}

    def _disturb(self, data, info):
        block, _ = qpos.free_body(data, BLOCK_QPOS)
        old = info["goal"][:2]
        xy = geometry.sample_separated(
            info["disturb_key"], *GOAL_REGION, jnp.stack([block[:2], old]), jnp.array([MIN_SEPARATION, 0.1])
        )
        goal = jnp.append(xy, BLOCK_HALF)
        data = data.replace(mocap_pos=data.mocap_pos.at[0].set(goal.at[2].set(0.0)))
        return data, {**info, "goal": goal}

    def expert_action(self, state, mode):
        """Pushes the block toward the goal, straight (side 0) or in two legs, x first (side -1) or y first (+1).

        The pusher (closed fingers, yaw 0) goes to a pre-contact point behind the block on the line
        through the block's centre and the current sub-goal, at transit height if the block is in the
        way, descends, and pushes along that line while correcting its lateral offset.
        """
        data = state.data
        ee = qpos.hand_pos(data)
        block, quat = qpos.free_body(data, BLOCK_QPOS)
        goal = state.info["goal"]
        b, g = block[:2], goal[:2]
        legs = jnp.abs(g - b) > 0.04  # a two-leg push only when both legs are long enough
        corner = jnp.where(mode.side < 0, jnp.stack([g[0], b[1]]), jnp.stack([b[0], g[1]]))
        sub = jnp.where((mode.side != 0) & legs[0] & legs[1], corner, g)
        to_sub = sub - b
        remaining = jnp.linalg.norm(to_sub)
        u = to_sub / jnp.maximum(remaining, 1e-9)
        # support distances along u of the block (square, yawed) and of the pusher (two closed pads)
        rel_yaw = jnp.arctan2(u[1], u[0]) - geometry.quat_yaw(quat)
        block_support = BLOCK_HALF * (jnp.abs(jnp.cos(rel_yaw)) + jnp.abs(jnp.sin(rel_yaw)))
        pusher_support = scene.PAD_HALF_LENGTH * jnp.abs(u[0]) + 2 * scene.PAD_HALF_THICKNESS * jnp.abs(u[1])
        contact = block_support + pusher_support
        rel = ee[:2] - b
        along = rel @ u
        lateral = rel - along * u
        z_push = scene.WORKSPACE_LOW[2] + 0.001
        fast = mode.speed * self.xyz_scale
        # slow enough that the block slides rather than tips; slower before contact
        touching = along > -contact - 0.003
        push_speed = jnp.where(touching, 0.4, 0.25) * self.xyz_scale

        # ready to push: behind the block, on the line through its centre, low
        behind = (along < -contact + 0.012) & (along > -contact - 0.04) & (jnp.linalg.norm(lateral) < 0.015)
        low = ee[2] < 2 * BLOCK_HALF + 0.015
        ready = behind & (jnp.linalg.norm(lateral) < 0.008) & (ee[2] < z_push + 0.008)
        forward = u * jnp.clip(remaining, 0.004, push_speed)
        push_move = jnp.append(forward - lateral, z_push - ee[2])

        # otherwise go to the pre-contact point behind the block: over the top when the block is near
        # or in the way, then straight down
        pre = b - u * (contact + 0.01)
        transit = jnp.maximum(mode.transit, 2 * BLOCK_HALF + 0.03)
        at_pre = jnp.linalg.norm(ee[:2] - pre) < 0.004
        clear = BLOCK_HALF * jnp.sqrt(2.0) + scene.PAD_HALF_LENGTH + 2 * scene.PAD_HALF_THICKNESS
        seg = pre - ee[:2]
        t = jnp.clip(((b - ee[:2]) @ seg) / jnp.maximum(seg @ seg, 1e-9), 0.0, 1.0)
        in_way = (jnp.linalg.norm(ee[:2] + t * seg - b) < clear) & ~behind
        descend = controllers.toward(ee, jnp.append(pre, z_push), jnp.where(ee[2] > z_push + 0.03, fast, 0.5 * fast))
        rise = controllers.toward(ee, jnp.append(ee[:2], transit), fast)
        travel_z = jnp.where(in_way, transit, jnp.where(behind, z_push, ee[2]))
        travel = controllers.toward(ee, jnp.append(pre, travel_z), fast, jnp.where(low, 0.0, mode.arc))
        go = jnp.where(at_pre, descend, jnp.where(in_way & low, rise, travel))
        move = jnp.where(ready, push_move, go)
        return controllers.to_action(self, move, jnp.zeros(()), 1.0)
