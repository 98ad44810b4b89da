"""Scripted experts: pure JAX state-feedback controllers, multimodal across episodes.

    expert = a3_jax.envs.experts.make(env)        # env: any registered env (or a perturbed wrapper)
    action = expert(state, key)                   # (env.action_dim,) float32 in [-1, 1]

An expert reads the privileged physics state (`state.data`, `state.info`), never `state.obs`, so
observation perturbations do not affect it. It keeps no memory: each action is a function of the
current state and of a per-episode *mode* derived from `state.info["episode_key"]` (drawn at reset),
so demonstrations of one episode are consistent while the modes differ across episodes:

  - speed: a per-episode speed factor for free-space motion,
  - via points: the path curves to the left, right, or goes straight (a lateral component that
    fades near the goal), and the transit height differs,
  - grasp yaw: which pair of opposite block faces is grasped (0, +90 or -90 degrees),
  - grasp height offset,
  - push route: straight to the goal, or in two legs (x first or y first).

Being state feedback, the experts react to the dynamic variants' displacements. `key` adds
optional Gaussian action noise (`noise` > 0) for perturbed demonstrations; with `noise=0` it is unused.
"""

import dataclasses
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from a3_jax.envs import base, geometry, peg_insert, pick_place, push, stack

Expert = Callable[[base.State, jax.Array], jax.Array]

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


def episode_mode(state: base.State) -> Mode:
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
def _toward(ee: jax.Array, target: jax.Array, max_step: jax.Array, arc: jax.Array = 0.0) -> jax.Array:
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


def _action(env, move: jax.Array, yaw_move: jax.Array, grip: jax.Array) -> jax.Array:
    """Assembles an action in [-1, 1] from a displacement (m), a yaw change (rad) and +-1 grip."""
    xyz = move / env.xyz_scale
    parts = [xyz]
    if env.USE_YAW:
        parts.append((yaw_move / env.yaw_scale)[None])
    parts.append(jnp.asarray(grip, jnp.float32)[None])
    return jnp.clip(jnp.concatenate(parts), -1.0, 1.0).astype(jnp.float32)


def _yaw_step(env, yaw: jax.Array, target: jax.Array, speed: jax.Array) -> jax.Array:
    return jnp.clip(target - yaw, -speed * env.yaw_scale, speed * env.yaw_scale)


# ------------------------------------------------------------------------------ grasp, carry, place
class _Grasp(NamedTuple):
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


def _grasp_carry_place(env, state: base.State, mode: Mode, obj: _Grasp, release: bool) -> jax.Array:
    """State-feedback grasp -> lift -> carry -> descend -> (release) controller.

    The stage is read from the state: holding = fingers commanded closed and stopped on the object
    with the object between them; placed = object centre at `place` (within tolerance).
    """
    data = state.data
    ee, yaw = base.hand_pos(data), base.hand_yaw(data)
    opening, closing = base.finger_opening(data), base.gripper_closing(data)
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
    approach = _toward(ee, approach_target, fast, jnp.where(rise, 0.0, mode.arc))
    descend_move = _toward(ee, grasp_point, jnp.where(ee[2] - obj.grasp_z > 0.03, fast, slow))
    # closing on nothing (missed, or the object slipped): open and back off upward
    missed = closing & ~(at_grasp | holding)
    move_free = jnp.where(descend, descend_move, approach)
    move_free = jnp.where(at_grasp | (closing & ~missed), jnp.zeros(3), move_free)
    move_free = jnp.where(missed, jnp.array([0.0, 0.0, 0.5]) * slow, move_free)
    grip_free = jnp.where(at_grasp | (closing & ~missed), 1.0, -1.0)
    yaw_free = _yaw_step(env, yaw, grasp_yaw, 1.0)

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
    carry = jnp.where(lifted, _toward(ee, over, fast, mode.arc), _toward(ee, lift_target, slow))
    move_held = jnp.where(aligned & (lifted | (place_height < 0.03)), _toward(ee, down_target, descend_speed), carry)
    placed = aligned & (jnp.abs(place_height) < 0.004)
    yaw_held = _yaw_step(env, yaw, obj.place_yaw, 0.5)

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
    return _action(env, move, yaw_move, grip)


# ----------------------------------------------------------------------------------------- experts
def _pick_place(env, state: base.State, mode: Mode) -> jax.Array:
    box, quat = base.free_body(state.data, pick_place.BOX_QPOS)
    obj = _Grasp(
        pos=box,
        yaw=geometry.wrap_quarter(geometry.quat_yaw(quat)),
        half_width=pick_place.BOX_HALF,
        grasp_z=jnp.maximum(box[2] + mode.grasp_dz, base.WORKSPACE_LOW[2]),
        place=state.info["goal"],
        place_yaw=base.hand_yaw(state.data),
        place_xy_tol=0.006,
        lift=0.03,
    )
    return _grasp_carry_place(env, state, mode, obj, release=True)


def _stack(env, state: base.State, mode: Mode) -> jax.Array:
    a, quat = base.free_body(state.data, stack.A_QPOS)
    obj = _Grasp(
        pos=a,
        yaw=geometry.wrap_quarter(geometry.quat_yaw(quat)),
        half_width=stack.BLOCK_HALF,
        grasp_z=jnp.maximum(a[2] + mode.grasp_dz, base.WORKSPACE_LOW[2]),
        place=stack.goal_of(state.data),
        place_yaw=base.hand_yaw(state.data),
        place_xy_tol=0.003,
        lift=0.05,
    )
    return _grasp_carry_place(env, state, mode, obj, release=True)


def _peg_insert(env, state: base.State, mode: Mode) -> jax.Array:
    data = state.data
    peg, quat = base.free_body(data, peg_insert.PEG_QPOS)
    peg_yaw = geometry.quat_yaw(quat)
    misalign = geometry.wrap_quarter(state.info["hole_yaw"] - peg_yaw)
    top = peg[2] + peg_insert.PEG_HALF_Z
    obj = _Grasp(
        pos=peg,
        yaw=geometry.wrap_quarter(peg_yaw),
        half_width=peg_insert.PEG_HALF,
        grasp_z=top - base.PAD_HALF_HEIGHT - 0.002 + mode.grasp_dz,
        place=state.info["goal"],
        place_yaw=base.hand_yaw(data) + misalign,
        place_xy_tol=0.0015,
        lift=peg_insert.HOLE_DEPTH + 0.015,
        place_yaw_err=misalign,
        place_yaw_tol=0.02,
    )
    return _grasp_carry_place(env, state, mode, obj, release=False)


def _reach(env, state: base.State, mode: Mode) -> jax.Array:
    ee = base.hand_pos(state.data)
    move = _toward(ee, state.info["goal"], mode.speed * env.xyz_scale, mode.arc)
    return _action(env, move, jnp.zeros(()), jnp.where(mode.side > 0, 1.0, -1.0))


def _push(env, state: base.State, mode: Mode) -> jax.Array:
    """Pushes the block toward the goal, straight (side 0) or in two legs, x first (side -1) or y first (+1).

    The pusher (closed fingers, yaw 0) goes to a pre-contact point behind the block on the line
    through the block's centre and the current sub-goal, at transit height if the block is in the
    way, descends, and pushes along that line while correcting its lateral offset.
    """
    data = state.data
    ee = base.hand_pos(data)
    block, quat = base.free_body(data, push.BLOCK_QPOS)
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
    block_support = push.BLOCK_HALF * (jnp.abs(jnp.cos(rel_yaw)) + jnp.abs(jnp.sin(rel_yaw)))
    pusher_support = base.PAD_HALF_LENGTH * jnp.abs(u[0]) + 2 * base.PAD_HALF_THICKNESS * jnp.abs(u[1])
    contact = block_support + pusher_support
    rel = ee[:2] - b
    along = rel @ u
    lateral = rel - along * u
    z_push = base.WORKSPACE_LOW[2] + 0.001
    fast = mode.speed * env.xyz_scale
    # slow enough that the block slides rather than tips; slower before contact
    touching = along > -contact - 0.003
    push_speed = jnp.where(touching, 0.4, 0.25) * env.xyz_scale

    # ready to push: behind the block, on the line through its centre, low
    behind = (along < -contact + 0.012) & (along > -contact - 0.04) & (jnp.linalg.norm(lateral) < 0.015)
    low = ee[2] < 2 * push.BLOCK_HALF + 0.015
    ready = behind & (jnp.linalg.norm(lateral) < 0.008) & (ee[2] < z_push + 0.008)
    forward = u * jnp.clip(remaining, 0.004, push_speed)
    push_move = jnp.append(forward - lateral, z_push - ee[2])

    # otherwise go to the pre-contact point behind the block: over the top when the block is near
    # or in the way, then straight down
    pre = b - u * (contact + 0.01)
    transit = jnp.maximum(mode.transit, 2 * push.BLOCK_HALF + 0.03)
    at_pre = jnp.linalg.norm(ee[:2] - pre) < 0.004
    clear = push.BLOCK_HALF * jnp.sqrt(2.0) + base.PAD_HALF_LENGTH + 2 * base.PAD_HALF_THICKNESS
    seg = pre - ee[:2]
    t = jnp.clip(((b - ee[:2]) @ seg) / jnp.maximum(seg @ seg, 1e-9), 0.0, 1.0)
    in_way = (jnp.linalg.norm(ee[:2] + t * seg - b) < clear) & ~behind
    descend = _toward(ee, jnp.append(pre, z_push), jnp.where(ee[2] > z_push + 0.03, fast, 0.5 * fast))
    rise = _toward(ee, jnp.append(ee[:2], transit), fast)
    travel_z = jnp.where(in_way, transit, jnp.where(behind, z_push, ee[2]))
    travel = _toward(ee, jnp.append(pre, travel_z), fast, jnp.where(low, 0.0, mode.arc))
    go = jnp.where(at_pre, descend, jnp.where(in_way & low, rise, travel))
    move = jnp.where(ready, push_move, go)
    return _action(env, move, jnp.zeros(()), 1.0)


_EXPERTS = {
    "reach": _reach,
    "push": _push,
    "pick_place": _pick_place,
    "stack": _stack,
    "peg_insert": _peg_insert,
}


def base_task(name: str) -> str:
    """The nominal task of a registered name (`pick_place_dynamic` -> `pick_place`)."""
    return name.removesuffix("_dynamic")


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
        if base_task(self.env.name) not in _EXPERTS:
            raise ValueError(f"no expert for env {self.env.name!r}; experts exist for: {', '.join(sorted(_EXPERTS))}")
        if not self.noise >= 0:
            raise ValueError(f"expert noise must be >= 0, got {self.noise}")

    def __call__(self, state: base.State, key: jax.Array) -> jax.Array:
        """(unbatched state, PRNG key) -> (action_dim,) float32 action in [-1, 1]."""
        action = _EXPERTS[base_task(self.env.name)](self.env, state, episode_mode(state))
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
    """
    return ScriptedExpert(getattr(env, "unwrapped", env), float(noise))
