"""`peg_insert`: grasp an upright square peg and insert it into a hole with 1 mm clearance per side.

The analogue of the paper's HangMug: free-space transport, then an alignment (position and yaw)
that decides success at contact. Scene: the shared free-floating gripper, a 24 x 24 x 80 mm peg
(0.1 kg, standing upright, random position and yaw) and a fixture with a 26 x 26 mm, 30 mm deep
square hole (walls are capsules, whose rounded rims act as a small chamfer; random position and yaw).
Contacts: the finger pads with the peg, the peg with the table and with each wall (the fingers
pass through the fixture; the grasp leaves them well above it).

Action: (dx, dy, dz, dyaw, gripper), see `a3_jax.envs.base`. A square peg fits the square hole only
within about 4.8 degrees of yaw alignment (modulo 90 degrees).

Observation (26,) float32, metres / unitless:
  [0:3] end-effector position, [3:5] (cos, sin) end-effector yaw, [5] finger opening,
  [6:9] peg centre, [9:15] peg orientation (first two rotation-matrix columns), [15:18] hole centre
  on the table, [18:20] (cos, sin) of 4 x hole yaw (the hole's 90 degree symmetry),
  [20:23] peg - end effector, [23:26] goal - peg.

Success: peg upright, its bottom less than 12 mm above the table (inserted at least 18 mm deep) and
its axis within 5 mm of the hole's centre. The peg need not be released.

Phase 1 (contact-critical): end effector within 5 cm of the peg's grasp point while the peg stands
on the table (grasping), or the peg within 4 cm of the hole axis and its bottom within 3 cm of the
fixture's top (inserting).

Dynamic variant (`peg_insert_dynamic`): once, at a random step in `disturb_window`, the fixture jumps
to a new random place (at least 12 cm from the peg, 8 cm from where it was) with a new random yaw.

Expert (`expert_action`): grasp the peg near its top, carry it over the hole, turn it into yaw
alignment, insert it, keep holding (`controllers.grasp_carry_place`).

Task-specific info: "goal" (3,), the peg centre when fully inserted; "hole_yaw" (), rad.
"""

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from a3_jax.envs import base, controllers, geometry, qpos, scene

PEG_HALF = 0.012  # m, half side of the square section
PEG_HALF_Z = 0.04  # m, half length
HOLE_HALF = 0.013  # m, half side of the hole (1 mm clearance each side)
HOLE_DEPTH = 0.03  # m
PEG_QPOS, PEG_DOF = 6, 6
REGION = (-0.15, -0.15), (0.15, 0.15)
MIN_SEPARATION = 0.14
SUCCESS_DEPTH = 0.012  # m, peg bottom height below which it counts as inserted
SUCCESS_XY = 0.005


def peg_bottom(data) -> jax.Array:
    """() height of the peg's bottom face above the table (m), assuming it is near upright."""
    peg, _ = qpos.free_body(data, PEG_QPOS)
    return peg[2] - PEG_HALF_Z


def _place_fixture(data, xy, yaw):
    return data.replace(
        mocap_pos=data.mocap_pos.at[0].set(jnp.append(xy, 0.0)),
        mocap_quat=data.mocap_quat.at[0].set(geometry.yaw_quat(yaw)),
    )


@dataclasses.dataclass(frozen=True)
class PegInsert(base.ManipulationEnv):
    """Insert a square peg into a tight square hole (see module docstring)."""

    episode_length: int = 120

    TASK: ClassVar[str] = "peg_insert"
    XML: ClassVar[str] = "peg_insert.xml"
    OBS_DIM: ClassVar[int] = 26
    USE_YAW: ClassVar[bool] = True
    HAS_DYNAMIC: ClassVar[bool] = True

    def _init(self, key, data):
        k_peg, k_hole, k_py, k_hy, k_hand, k_hyaw = jax.random.split(key, 6)
        peg_xy = geometry.uniform(k_peg, *REGION)
        hole_xy = geometry.sample_separated(k_hole, *REGION, peg_xy[None], MIN_SEPARATION)
        quarter = jnp.pi / 4
        hole_yaw = geometry.uniform(k_hy, -quarter, quarter)
        hand = geometry.uniform(k_hand, (-0.12, -0.12, 0.14), (0.12, 0.12, 0.22))
        data = qpos.set_hand(data, hand, geometry.uniform(k_hyaw, -0.3, 0.3))
        data = qpos.set_free_body(data, PEG_QPOS, PEG_DOF, jnp.append(peg_xy, PEG_HALF_Z), geometry.uniform(k_py, -quarter, quarter))
        data = _place_fixture(data, hole_xy, hole_yaw)
        return data, {"goal": jnp.append(hole_xy, PEG_HALF_Z), "hole_yaw": hole_yaw}

    def _obs(self, data, info):
        ee, yaw = qpos.hand_pos(data), qpos.hand_yaw(data)
        peg, quat = qpos.free_body(data, PEG_QPOS)
        goal, hole_yaw = info["goal"], info["hole_yaw"]
        hole = goal.at[2].set(0.0)
        return jnp.concatenate([
            ee, jnp.stack([jnp.cos(yaw), jnp.sin(yaw), qpos.finger_opening(data)]),
            peg, geometry.quat_rot6(quat), hole, jnp.stack([jnp.cos(4 * hole_yaw), jnp.sin(4 * hole_yaw)]),
            peg - ee, goal - peg,
        ])

    def _success(self, data, info):
        peg, quat = qpos.free_body(data, PEG_QPOS)
        inserted = peg_bottom(data) < SUCCESS_DEPTH
        centred = jnp.linalg.norm(peg[:2] - info["goal"][:2]) < SUCCESS_XY
        return inserted & centred & (geometry.quat_up_z(quat) > 0.95)

    def _phase(self, data, info):
        ee = qpos.hand_pos(data)
        peg, _ = qpos.free_body(data, PEG_QPOS)
        bottom = peg_bottom(data)
        grasp_point = peg + jnp.array([0.0, 0.0, PEG_HALF_Z - scene.PAD_HALF_HEIGHT])
        grasping = (jnp.linalg.norm(ee - grasp_point) < 0.05) & (bottom < 0.005)
        inserting = (jnp.linalg.norm(peg[:2] - info["goal"][:2]) < 0.04) & (bottom < HOLE_DEPTH + 0.03)
        return (grasping | inserting).astype(jnp.int32)

    def _metrics(self, data, info):
        peg, _ = qpos.free_body(data, PEG_QPOS)
        return {"goal_distance": jnp.linalg.norm(peg - info["goal"])}

    def _disturb(self, data, info):
        peg, _ = qpos.free_body(data, PEG_QPOS)
        k_xy, k_yaw = jax.random.split(info["disturb_key"])
        old = info["goal"][:2]
        xy = geometry.sample_separated(k_xy, *REGION, jnp.stack([peg[:2], old]), jnp.array([0.12, 0.08]))
        yaw = geometry.uniform(k_yaw, -jnp.pi / 4, jnp.pi / 4)
        data = _place_fixture(data, xy, yaw)
        return data, {**info, "goal": jnp.append(xy, PEG_HALF_Z), "hole_yaw": yaw}

    def expert_action(self, state, mode):
        """Grasps the peg near its top, carries it over the hole, turns it into alignment, inserts it (held)."""
        data = state.data
        peg, quat = qpos.free_body(data, PEG_QPOS)
        peg_yaw = geometry.quat_yaw(quat)
        misalign = geometry.wrap_quarter(state.info["hole_yaw"] - peg_yaw)
        top = peg[2] + PEG_HALF_Z
        obj = controllers.Grasp(
            pos=peg,
            yaw=geometry.wrap_quarter(peg_yaw),
            half_width=PEG_HALF,
            grasp_z=top - scene.PAD_HALF_HEIGHT - 0.002 + mode.grasp_dz,
            place=state.info["goal"],
            place_yaw=qpos.hand_yaw(data) + misalign,
            place_xy_tol=0.0015,
            lift=HOLE_DEPTH + 0.015,
            place_yaw_err=misalign,
            place_yaw_tol=0.02,
        )
        return controllers.grasp_carry_place(self, state, mode, obj, release=False)
