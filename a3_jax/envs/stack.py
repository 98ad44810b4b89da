"""`stack`: pick up block A and place it on block B, centred within 1 cm (a tight placement).

Scene: the shared free-floating gripper and two 4 cm blocks (0.1 kg each, random positions and
yaws, at least 10 cm apart). Contacts: the finger pads with block A only (the fingers pass through
block B; nothing in the task needs them to touch it), A with B, each block with the table.

Action: (dx, dy, dz, dyaw, gripper), see `a3_jax.envs.base`.

Observation (30,) float32, metres / unitless:
  [0:3] end-effector position, [3:5] (cos, sin) end-effector yaw, [5] finger opening,
  [6:9] block A position, [9:15] block A orientation (first two rotation-matrix columns),
  [15:18] block B position, [18:24] block B orientation, [24:27] A - end effector, [27:30] B - A.

Success: A's centre within 1 cm of B's in x-y and 4 cm (+- 5 mm) above it, A upright, B still on
the table, and A released (gripper commanded open, opening > block width + 8 mm).

Phase 1 (contact-critical): end effector within 5 cm of A while A is within 3 cm of the table
(grasping) or within 5 cm of B's axis and 3 cm of its resting height on B (placing).

Dynamic variant (`stack_dynamic`): once, at a random step in `disturb_window`, block B is lifted
away and set down (at rest, new random yaw) at a random place at least 10 cm from A and 8 cm from
where it was.

Expert (`expert_action`): grasp A, lift it, carry it over B, set it down centred, release
(`controllers.grasp_carry_place`).

Task-specific info: "goal" (3,), where A's centre must go: B's position + 4 cm up, updated every step.
"""

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from a3_jax.envs import base, controllers, geometry, qpos

BLOCK_HALF = 0.02  # m, both blocks
A_QPOS, A_DOF = 6, 6
B_QPOS, B_DOF = 13, 12
REGION = (-0.15, -0.15), (0.15, 0.15)
SUCCESS_XY = 0.01
MIN_SEPARATION = 0.1


def goal_of(data) -> jax.Array:
    """(3,) where block A's centre must be: on top of block B."""
    b, _ = qpos.free_body(data, B_QPOS)
    return b + jnp.array([0.0, 0.0, 2 * BLOCK_HALF])


@dataclasses.dataclass(frozen=True)
class Stack(base.ManipulationEnv):
    """Stack block A on block B (see module docstring)."""

    episode_length: int = 120

    TASK: ClassVar[str] = "stack"
    XML: ClassVar[str] = "stack.xml"
    OBS_DIM: ClassVar[int] = 30
    USE_YAW: ClassVar[bool] = True
    HAS_DYNAMIC: ClassVar[bool] = True

    def _init(self, key, data):
        k_a, k_b, k_ya, k_yb, k_hand, k_hyaw = jax.random.split(key, 6)
        a_xy = geometry.uniform(k_a, *REGION)
        b_xy = geometry.sample_separated(k_b, *REGION, a_xy[None], MIN_SEPARATION)
        hand = geometry.uniform(k_hand, (-0.12, -0.12, 0.12), (0.12, 0.12, 0.22))
        data = qpos.set_hand(data, hand, geometry.uniform(k_hyaw, -0.3, 0.3))
        quarter = jnp.pi / 4
        data = qpos.set_free_body(data, A_QPOS, A_DOF, jnp.append(a_xy, BLOCK_HALF), geometry.uniform(k_ya, -quarter, quarter))
        data = qpos.set_free_body(data, B_QPOS, B_DOF, jnp.append(b_xy, BLOCK_HALF), geometry.uniform(k_yb, -quarter, quarter))
        return data, {"goal": goal_of(data)}

    def _update_info(self, data, info):
        return {**info, "goal": goal_of(data)}

    def _obs(self, data, info):
        ee, yaw = qpos.hand_pos(data), qpos.hand_yaw(data)
        a, qa = qpos.free_body(data, A_QPOS)
        b, qb = qpos.free_body(data, B_QPOS)
        return jnp.concatenate([
            ee, jnp.stack([jnp.cos(yaw), jnp.sin(yaw), qpos.finger_opening(data)]),
            a, geometry.quat_rot6(qa), b, geometry.quat_rot6(qb), a - ee, b - a,
        ])

    def _success(self, data, info):
        a, qa = qpos.free_body(data, A_QPOS)
        b, _ = qpos.free_body(data, B_QPOS)
        centred = jnp.linalg.norm(a[:2] - b[:2]) < SUCCESS_XY
        on_top = jnp.abs(a[2] - b[2] - 2 * BLOCK_HALF) < 0.005
        b_down = jnp.abs(b[2] - BLOCK_HALF) < 0.005
        upright = geometry.quat_up_z(qa) > 0.95
        released = ~qpos.gripper_closing(data) & (qpos.finger_opening(data) > 2 * BLOCK_HALF + 0.008)
        return centred & on_top & b_down & upright & released

    def _phase(self, data, info):
        ee = qpos.hand_pos(data)
        a, _ = qpos.free_body(data, A_QPOS)
        b, _ = qpos.free_body(data, B_QPOS)
        near = jnp.linalg.norm(ee - a) < 0.05
        grasping = a[2] < BLOCK_HALF + 0.03
        placing = (jnp.linalg.norm(a[:2] - b[:2]) < 0.05) & (a[2] < b[2] + 2 * BLOCK_HALF + 0.03)
        return (near & (grasping | placing)).astype(jnp.int32)

    def _metrics(self, data, info):
        a, _ = qpos.free_body(data, A_QPOS)
        return {"goal_distance": jnp.linalg.norm(a - goal_of(data))}

    def _disturb(self, data, info):
        a, _ = qpos.free_body(data, A_QPOS)
        b, _ = qpos.free_body(data, B_QPOS)
        k_xy, k_yaw = jax.random.split(info["disturb_key"])
        xy = geometry.sample_separated(k_xy, *REGION, jnp.stack([a[:2], b[:2]]), jnp.array([MIN_SEPARATION, 0.08]))
        yaw = geometry.uniform(k_yaw, -jnp.pi / 4, jnp.pi / 4)
        data = qpos.set_free_body(data, B_QPOS, B_DOF, jnp.append(xy, BLOCK_HALF), yaw)
        return data, {**info, "goal": goal_of(data)}

    def expert_action(self, state, mode):
        """Grasps block A, carries it over B, sets it down centred on B and releases it."""
        return controllers.place_block(self, state, mode, A_QPOS, BLOCK_HALF, goal_of(state.data),
                                       place_xy_tol=0.003, lift=0.05)
