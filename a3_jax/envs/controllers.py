"""The building blocks of the scripted experts: the per-episode mode and shared motion controllers.

Each task's expert (`expert_action(state, mode)` in its module) is written with these. The mode makes
demonstrations multimodal across episodes while each episode stays consistent; it is a function of
`state.info["episode_key"]` (drawn at reset) only:

  - speed: a per-episode speed factor for free-space motion,
  - via points: the path curves to the left, right, or goes straight (a lateral component that
    fades near the goal), and the transit height differs,
  - grasp yaw: which pair of opposite block faces is grasped (0, +90 or -90 degrees),
  - grasp height offset,
  - push route: straight to the goal, or in two legs (x first or y first).

Units: displacements in m, yaws in rad, actions in [-1, 1] (`to_action` divides by the env's scales).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from a3_jax.envs import geometry, qpos, scene
from a3_jax.envs.base import State

_MODE_SALT = 0x5EED  # folded into the episode key so expert modes are independent of the env's draws


class Mode(NamedTuple):
    """Per-episode choices of an expert (all () float32)."""

    speed: jax.Array  # fraction of the maximum step for free-space motion
    arc: jax.Array  # lateral bend of free-space paths: -1 left, 0 straight, +1 right (times ARC)
    transit: jax.Array  # transit height above the table, m
    grasp_turn: jax.Array  # extra grasp yaw, multiple of pi/2: -1, 0 or +1
    grasp_dz: jax.Array  # grasp height offset, m
    side: jax.Array  # push route: 0 straight, -1 x leg first, +1 y leg first (reach: gripper state)


ARC = 0.8  # lateral component of the path direction, relative to the goal direction


def episode_mode(state: State) -> Mode:
    """Draws the expert's mode for this episode from `state.info["episode_key"]` (deterministic)."""
    keys = jax.random.split(jax.random.fold_in(state.info["episode_key"], _MODE_SALT), 6)
    return Mode(
        speed=jax.random.uniform(keys[0], (), minval=0.55, maxval=1.0),
        arc=jax.random.randint(keys[1], (), -1, 2).astype(jnp.float32),
        transit=jnp.where(jax.random.bernoulli(keys[2]), 0.14, 0.09).astype(jnp.float32),
        grasp_turn=jax.random.randint(keys[3], (), -1, 2).astype(jnp.float32),
        grasp_dz=jax.random.uniform(keys[4], (), minval=-0.003, maxval=0.006),
        side=jax.random.randint(keys[5], (), -1, 2).astype(jnp.float32),
    )


# ---------------------------------------------------------------------------------------- motions
def toward(ee: jax.Array, target: jax.Array, max_step: jax.Array, arc: jax.Array = 0.0) -> jax.Array:
    """(3,) displacement (m) from `ee` toward `target`, at most `max_step` long.

    With `arc` != 0 the direction gets a horizontal component perpendicular to the goal direction,
    fading to zero within 5 cm of the target, so the path bends to one side (a via-point mode).
    """
    delta = target - ee
    dist = jnp.linalg.norm(delta)
    unit = delta / jnp.maximum(dist, 1e-9)
    horiz = jnp.linalg.norm(delta[:2])
    perp = jnp.stack([-delta[1], delta[0], 0.0]) / jnp.maximum(horiz, 1e-9)
    fade = jnp.clip((horiz - 0.05) / 0.1, 0.0, 1.0)
    direction = unit + arc * ARC * fade * perp
    direction = direction / jnp.maximum(jnp.linalg.norm(direction), 1e-9)
    return direction * jnp.minimum(dist, max_step)


def to_action(env, move: jax.Array, yaw_move: jax.Array, grip: jax.Array) -> jax.Array:
    """Assembles an action in [-1, 1] from a displacement (m), a yaw change (rad) and +-1 grip."""
    xyz = move / env.xyz_scale
    parts = [xyz]
    if env.USE_YAW:
        parts.append((yaw_move / env.yaw_scale)[None])
    parts.append(jnp.asarray(grip, jnp.float32)[None])
    return jnp.clip(jnp.concatenate(parts), -1.0, 1.0).astype(jnp.float32)


def yaw_step(env, yaw: jax.Array, target: jax.Array, speed: jax.Array) -> jax.Array:
    """() yaw change (rad) from `yaw` toward `target`, at most `speed` times the env's yaw step."""
    return jnp.clip(target - yaw, -speed * env.yaw_scale, speed * env.yaw_scale)


# ------------------------------------------------------------------------------ grasp, carry, place
class Grasp(NamedTuple):
    """What a grasp-carry-place controller needs about the object (world frame)."""

    pos: jax.Array  # (3,) object centre, m
    yaw: jax.Array  # () object yaw, rad
    half_width: float  # half width of the grasped faces, m
    grasp_z: jax.Array  # () end-effector height at which to grasp, m
    place: jax.Array  # (3,) where the object centre must go, m
    place_yaw: jax.Array  # () end-effector yaw to hold while carrying / placing, rad
    place_xy_tol: float  # m, how well aligned before descending
    lift: float  # m, height of the object's bottom above the table before moving sideways
    place_yaw_err: jax.Array | float = 0.0  # rad, object-yaw misalignment at the place target
    place_yaw_tol: float = float("inf")  # rad, required alignment before descending


def place_block(env, state: State, mode: Mode, qpos_adr: int, half_width: float, place: jax.Array,
                place_xy_tol: float, lift: float) -> jax.Array:
    """Grasps the free block at `qpos_adr` (yaw taken modulo a quarter turn), carries it to `place`
    (its centre, m) holding the hand's yaw, sets it down and releases it: `grasp_carry_place`."""
    pos, quat = qpos.free_body(state.data, qpos_adr)
    obj = Grasp(pos=pos, yaw=geometry.wrap_quarter(geometry.quat_yaw(quat)), half_width=half_width,
                grasp_z=jnp.maximum(pos[2] + mode.grasp_dz, scene.WORKSPACE_LOW[2]), place=place,
                place_yaw=qpos.hand_yaw(state.data), place_xy_tol=place_xy_tol, lift=lift)
    return grasp_carry_place(env, state, mode, obj, release=True)


def grasp_carry_place(env, state: State, mode: Mode, obj: Grasp, release: bool) -> jax.Array:
    """State-feedback grasp -> lift -> carry -> descend -> (release) controller.

    The stage is read from the state: holding = fingers commanded closed and stopped on the object
    with the object between them; placed = object centre at `place` (within tolerance).
    """
    data = state.data
    ee, yaw = qpos.hand_pos(data), qpos.hand_yaw(data)
    opening, closing = qpos.finger_opening(data), qpos.gripper_closing(data)
    width = 2.0 * obj.half_width
    fast = mode.speed * env.xyz_scale
    slow = 0.4 * env.xyz_scale

    grasp_yaw = obj.yaw + mode.grasp_turn * (0.5 * jnp.pi)
    yaw_err = jnp.abs(grasp_yaw - yaw)
    in_hand = (jnp.linalg.norm(obj.pos[:2] - ee[:2]) < obj.half_width) & (jnp.abs(ee[2] - obj.grasp_z) < 0.012)
    holding = closing & in_hand & (opening < width + 0.0015) & (opening > width - 0.01)

    # Not holding: approach above the object, descend, close.
    grasp_point = jnp.stack([obj.pos[0], obj.pos[1], obj.grasp_z])
    xy_err = jnp.linalg.norm(ee[:2] - obj.pos[:2])
    above = jnp.stack([obj.pos[0], obj.pos[1], jnp.maximum(mode.transit, obj.grasp_z + 0.04)])
    low = ee[2] < obj.grasp_z + 0.03
    wide = opening > width + 0.02
    at_grasp = (xy_err < 0.004) & (ee[2] - obj.grasp_z < 0.004) & (yaw_err < 0.03)
    descend = (xy_err < 0.008) & (yaw_err < 0.06) & wide
    rise = low & (xy_err > 0.012)  # low but not over the object: go up before moving sideways
    approach_target = jnp.where(rise, jnp.stack([ee[0], ee[1], mode.transit]), above)
    approach = toward(ee, approach_target, fast, jnp.where(rise, 0.0, mode.arc))
    descend_move = toward(ee, grasp_point, jnp.where(ee[2] - obj.grasp_z > 0.03, fast, slow))
    # closing on nothing (missed, or the object slipped): open and back off upward
    missed = closing & ~(at_grasp | holding)
    move_free = jnp.where(descend, descend_move, approach)
    move_free = jnp.where(at_grasp | (closing & ~missed), jnp.zeros(3), move_free)
    move_free = jnp.where(missed, jnp.array([0.0, 0.0, 0.5]) * slow, move_free)
    grip_free = jnp.where(at_grasp | (closing & ~missed), 1.0, -1.0)
    yaw_free = yaw_step(env, yaw, grasp_yaw, 1.0)

    # Holding: lift, carry over the place target, descend, release.
    offset = ee - obj.pos  # object-to-hand vector, kept while carrying
    place_xy_err = jnp.linalg.norm(obj.pos[:2] - obj.place[:2])
    lifted = obj.pos[2] - obj.half_width > obj.lift - 0.005
    carry_height = jnp.maximum(mode.transit, obj.place[2] + obj.lift + offset[2])
    over = jnp.concatenate([obj.place[:2] + offset[:2], carry_height[None]])
    lift_target = jnp.stack([ee[0], ee[1], carry_height])
    aligned = (place_xy_err < obj.place_xy_tol) & (jnp.abs(obj.place_yaw_err) < obj.place_yaw_tol)
    down_target = obj.place + offset
    place_height = obj.pos[2] - obj.place[2]
    descend_speed = jnp.where(place_height > 0.03, fast, slow)
    carry = jnp.where(lifted, toward(ee, over, fast, mode.arc), toward(ee, lift_target, slow))
    move_held = jnp.where(aligned & (lifted | (place_height < 0.03)), toward(ee, down_target, descend_speed), carry)
    placed = aligned & (jnp.abs(place_height) < 0.004)
    yaw_held = yaw_step(env, yaw, obj.place_yaw, 0.5)

    # Placed: release (if the task wants it) and back off upward.
    if release:
        move_placed = jnp.where(closing, jnp.zeros(3), jnp.array([0.0, 0.0, 1.0]) * slow)
        grip_placed = -1.0
    else:
        move_placed = jnp.zeros(3)
        grip_placed = 1.0
    placed_now = placed & (holding | (~closing & (jnp.linalg.norm(obj.pos[:2] - ee[:2]) < 0.03)))

    move = jnp.where(holding, move_held, move_free)
    yaw_move = jnp.where(holding, yaw_held, yaw_free)
    grip = jnp.where(holding, 1.0, grip_free)
    move = jnp.where(placed_now, move_placed, move)
    yaw_move = jnp.where(placed_now, 0.0, yaw_move)
    grip = jnp.where(placed_now, grip_placed, grip)
    return to_action(env, move, yaw_move, grip)
