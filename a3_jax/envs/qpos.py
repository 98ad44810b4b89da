"""Reading and placing the hand and free bodies in `mjx.Data` (the qpos layout every task shares).

The hand's joints come first (`scene.HAND_JOINTS`); a free body's qpos is (x, y, z, quaternion wxyz)
at its joint's qpos address, its qvel 6 entries at its dof address.
"""

import jax
import jax.numpy as jnp
from mujoco import mjx

from a3_jax.envs.geometry import yaw_quat
from a3_jax.envs.scene import FINGER_OPEN


def hand_pos(data: mjx.Data) -> jax.Array:
    """(3,) end-effector (grasp point) position, m."""
    return data.qpos[0:3]


def hand_yaw(data: mjx.Data) -> jax.Array:
    """() end-effector yaw, rad."""
    return data.qpos[3]


def finger_opening(data: mjx.Data) -> jax.Array:
    """() distance between the finger pads' inner faces, m."""
    return data.qpos[4] + data.qpos[5]


def gripper_closing(data: mjx.Data) -> jax.Array:
    """() bool, the last gripper command was 'close'."""
    return data.ctrl[0] < 0.5 * FINGER_OPEN


def set_hand(data: mjx.Data, pos: jax.Array, yaw: jax.Array, opening: float = 2 * FINGER_OPEN) -> mjx.Data:
    """Places the hand at `pos` (3,) m with `yaw` rad and the fingers at `opening` m, at rest."""
    qpos = data.qpos.at[0:3].set(pos).at[3].set(yaw).at[4:6].set(0.5 * opening)
    return data.replace(
        qpos=qpos, qvel=jnp.zeros_like(data.qvel), ctrl=jnp.full_like(data.ctrl, FINGER_OPEN)
    )


def free_body(data: mjx.Data, qpos_adr: int) -> tuple[jax.Array, jax.Array]:
    """(3,) position and (4,) quaternion of the free joint whose qpos starts at `qpos_adr`."""
    return data.qpos[qpos_adr : qpos_adr + 3], data.qpos[qpos_adr + 3 : qpos_adr + 7]


def set_free_body(data: mjx.Data, qpos_adr: int, dof_adr: int, pos: jax.Array, yaw: jax.Array) -> mjx.Data:
    """Places a free body upright at `pos` (3,) with `yaw`, at rest."""
    qpos = data.qpos.at[qpos_adr : qpos_adr + 3].set(pos).at[qpos_adr + 3 : qpos_adr + 7].set(yaw_quat(yaw))
    qvel = data.qvel.at[dof_adr : dof_adr + 6].set(0.0)
    return data.replace(qpos=qpos, qvel=qvel)
