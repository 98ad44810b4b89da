"""Stage 2: induced trajectory states `ŝ_{t+j} = G(s_t, a_t … a_{t+j−1})` (DESIGN §4.2, paper Eq. 4).

A³ measures agreement between samples in the space of the states their actions lead to, not in raw
action space, because small per-step differences of delta actions compound. The induced states are
relative to the current state `s_t` (taken as the origin), which cancels in every comparison.
"""

import jax
import jax.numpy as jnp

Array = jax.Array

ROTATIONS = ("none", "so3")


def _check(actions: Array, gripper_dims: int, rotation: str) -> None:
    if not jnp.issubdtype(actions.dtype, jnp.floating):
        raise TypeError(f"actions must be floating point, got {actions.dtype}")
    if actions.ndim != 3:
        raise ValueError(f"actions must be (K, H, A), got shape {actions.shape}")
    continuous = actions.shape[-1] - gripper_dims
    if not 0 <= gripper_dims < actions.shape[-1]:
        raise ValueError(f"gripper_dims={gripper_dims} must be in [0, A={actions.shape[-1]})")
    if rotation not in ROTATIONS:
        raise ValueError(f"rotation must be one of {ROTATIONS}, got {rotation!r}")
    if rotation == "so3" and continuous != 6:
        raise ValueError(f"rotation='so3' needs 6 continuous dims (xyz + rotation vector), got {continuous}")


def _hat(w: Array) -> Array:
    """The skew-symmetric matrix of a rotation vector, (..., 3) -> (..., 3, 3)."""
    x, y, z = w[..., 0], w[..., 1], w[..., 2]
    zero = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([zero, -z, y], -1),
                      jnp.stack([z, zero, -x], -1),
                      jnp.stack([-y, x, zero], -1)], -2)


def so3_exp(w: Array) -> Array:
    """Rodrigues' formula: rotation vector (..., 3) radians -> rotation matrix (..., 3, 3)."""
    theta2 = jnp.sum(w * w, axis=-1)[..., None, None]
    theta = jnp.sqrt(theta2)
    small = theta2 < 1e-8
    safe = jnp.where(small, 1.0, theta)
    a = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(safe) / safe)
    b = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(safe)) / (safe * safe))
    k = _hat(w)
    return jnp.eye(3, dtype=w.dtype) + a * k + b * (k @ k)


def so3_log(r: Array) -> Array:
    """Rotation matrix (..., 3, 3) -> rotation vector (..., 3) radians (angle in [0, π))."""
    cos = jnp.clip((jnp.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = jnp.arccos(cos)
    vee = jnp.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                     r[..., 1, 0] - r[..., 0, 1]], -1)
    sin = jnp.sin(theta)
    small = (sin < 1e-6)[..., None]
    scale = jnp.where(small, 0.5, theta[..., None] / (2.0 * jnp.where(small, 1.0, sin[..., None])))
    return scale * vee


def _compose_rotations(rotvecs: Array) -> Array:
    """Cumulative world-frame composition `R_j = Exp(ω_j) · R_{j−1}`, (K, H, 3) -> (K, H, 3)."""

    def step(r, w):
        r = so3_exp(w) @ r
        return r, so3_log(r)

    eye = jnp.broadcast_to(jnp.eye(3, dtype=rotvecs.dtype), rotvecs.shape[:1] + (3, 3))
    _, logs = jax.lax.scan(step, eye, jnp.swapaxes(rotvecs, 0, 1))
    return jnp.swapaxes(logs, 0, 1)


def induced_states(actions: Array, *, gripper_dims: int = 1, rotation: str = "none",
                   absolute: bool = False) -> Array:
    """Induced states of K chunks, gripper dims excluded.

    Args:
      actions: `(K, H, A)` float, denormalised execution units (e.g. metres, radians per step).
      gripper_dims: the last `gripper_dims` dims are binary gripper commands and are dropped.
      rotation: `"none"`: every continuous dim is integrated by summation (translations, and a
        single yaw angle, which commutes); `"so3"`: continuous dims are `(dx, dy, dz, ωx, ωy, ωz)`,
        translations summed and rotation vectors composed on SO(3) in the world frame,
        `R_j = Exp(ω_j)·R_{j−1}`, reported as `Log(R_j)`.
      absolute: the actions are absolute targets; the induced state is the action itself.

    Returns:
      `(K, H, P)`, P = A − gripper_dims; row j is the state after executing actions 0 … j.
    """
    _check(actions, gripper_dims, rotation)
    continuous = actions[..., : actions.shape[-1] - gripper_dims]
    if absolute:
        return continuous
    if rotation == "none":
        return jnp.cumsum(continuous, axis=1)
    return jnp.concatenate([jnp.cumsum(continuous[..., :3], axis=1),
                            _compose_rotations(continuous[..., 3:])], axis=-1)
