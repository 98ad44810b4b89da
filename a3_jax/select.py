"""Stage 5: the committed horizon, the longest verified prefix (DESIGN §4.5, paper Eq. 10)."""

import jax
import jax.numpy as jnp

Array = jax.Array


def leading_run(passed: Array) -> Array:
    """Number of leading True entries of a `(H,)` bool array, () int32."""
    return jnp.sum(jnp.cumprod(passed.astype(jnp.int32))).astype(jnp.int32)


def committed_horizon(v_inv: Array, v_seq: Array, min_horizon: int, max_horizon: int) -> Array:
    """`l* = clip(max(1, leading run of V_inv ∧ V_seq), min_horizon, max_horizon)`.

    Prefix-closed: no action after the first failure is committed, however many pass later.

    Args:
      v_inv, v_seq: `(H,)` bool verification results.
      min_horizon, max_horizon: static bounds, `1 ≤ min_horizon ≤ max_horizon ≤ H`.

    Returns:
      () int32, l*.
    """
    if v_inv.dtype != jnp.bool_ or v_seq.dtype != jnp.bool_:
        raise TypeError(f"v_inv and v_seq must be bool, got {v_inv.dtype} and {v_seq.dtype}")
    if v_inv.shape != v_seq.shape or v_inv.ndim != 1:
        raise ValueError(f"v_inv and v_seq must both be (H,), got {v_inv.shape} and {v_seq.shape}")
    if not 1 <= min_horizon <= max_horizon <= v_inv.shape[0]:
        raise ValueError(f"need 1 ≤ min_horizon ({min_horizon}) ≤ max_horizon ({max_horizon}) "
                         f"≤ H ({v_inv.shape[0]})")
    l_star = jnp.maximum(1, leading_run(v_inv & v_seq))
    return jnp.clip(l_star, min_horizon, max_horizon).astype(jnp.int32)
