"""Rotations about the vertical and randomised placements: the small geometry the tasks share.

Quaternions are MuJoCo's (w, x, y, z); angles in radians, lengths in metres.
"""

import jax
import jax.numpy as jnp


def yaw_quat(yaw: jax.Array) -> jax.Array:
    """(..., ) yaw (rad) -> (..., 4) quaternion (w, x, y, z) of a rotation about world z."""
    half = 0.5 * yaw
    zero = jnp.zeros_like(half)
    return jnp.stack([jnp.cos(half), zero, zero, jnp.sin(half)], axis=-1)


def quat_yaw(quat: jax.Array) -> jax.Array:
    """(..., 4) quaternion (w, x, y, z) -> (...,) yaw (rad) of its rotation's x axis about world z."""
    w, x, y, z = quat[..., 0], quat[..., 1], quat[..., 2], quat[..., 3]
    return jnp.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_rot6(quat: jax.Array) -> jax.Array:
    """(4,) unit quaternion (w, x, y, z) -> (6,) first two columns of its rotation matrix."""
    w, x, y, z = quat[0], quat[1], quat[2], quat[3]
    col0 = jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)])
    col1 = jnp.stack([2 * (x * y - w * z), 1 - 2 * (x * x + z * z), 2 * (y * z + w * x)])
    return jnp.concatenate([col0, col1])


def quat_up_z(quat: jax.Array) -> jax.Array:
    """(4,) quaternion -> () z component of the rotated body z axis (1 = upright)."""
    return 1.0 - 2.0 * (quat[1] * quat[1] + quat[2] * quat[2])


def wrap_quarter(angle: jax.Array) -> jax.Array:
    """Wraps an angle (rad) to [-pi/4, pi/4): the yaw of a square modulo its 90 degree symmetry."""
    quarter = 0.5 * jnp.pi
    return jnp.mod(angle + 0.5 * quarter, quarter) - 0.5 * quarter


def sample_separated(key: jax.Array, low, high, anchors: jax.Array, min_dist, num_candidates: int = 32):
    """Draws a uniform point in the box [low, high] at least `min_dist` from every anchor (static shapes).

    Draws `num_candidates` points and returns the first that satisfies the constraint (the one with
    the largest clearance if none does, which happens with negligible probability for the
    workspaces used here).

    Args:
      key: PRNG key.
      low, high: (D,) bounds (m).
      anchors: (N, D) points to keep away from (m).
      min_dist: minimum distance (m), a scalar or one per anchor (N,).
      num_candidates: candidates drawn.

    Returns:
      (D,) float32 point.
    """
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    cand = jax.random.uniform(key, (num_candidates, low.shape[0]), minval=low, maxval=high)
    # clearance: how far the tightest constraint is from being violated, per candidate
    gaps = jnp.linalg.norm(cand[:, None, :] - anchors[None, :, :], axis=-1) - jnp.asarray(min_dist)
    clearance = jnp.min(gaps, axis=1)
    ok = clearance >= 0
    index = jnp.where(jnp.any(ok), jnp.argmax(ok), jnp.argmax(clearance))
    return cand[index]


def uniform(key: jax.Array, low, high) -> jax.Array:
    """Uniform float32 draw in [low, high] (broadcast shapes)."""
    low, high = jnp.asarray(low, jnp.float32), jnp.asarray(high, jnp.float32)
    return jax.random.uniform(key, jnp.broadcast_shapes(low.shape, high.shape), minval=low, maxval=high)

