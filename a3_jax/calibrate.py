"""Calibration of A³'s mode scale: the unit of ε and τ, measured once per policy on its own data.

The scale is the median, over observations and samples, of the mean per-step squared distance D̄
from each of K samples to its nearest other sample (`cluster.nearest_neighbour_scale`): how far
apart the policy's samples typically are when they agree. With ε = 2 and τ = 4 in that unit
(`A3Config` defaults), samples as close as the policy usually is share a mode, and a sample
several times further from all others stays alone, whatever the action units, H or P.
"""

from typing import Any

import jax
import jax.numpy as jnp

from a3_jax import cluster
from a3_jax.commit import unit_free_states
from a3_jax.config import A3Config
from a3_jax.policy import FlowPolicy, normalization
from a3_jax.sample import sample_chunks

Array = jax.Array


def decision_distances(policy: FlowPolicy, params: Any, obs: Any, key: Array,
                       config: A3Config = A3Config()) -> Array:
    """The `(K, K)` symmetrised per-step distance D̄ between K fresh samples for one observation."""
    ctx = policy.encode(params, obs)
    chunks = sample_chunks(lambda x, t: policy.velocity(params, ctx, x, t), key, config.num_samples,
                           policy.horizon, policy.action_dim, config.num_steps)
    states = unit_free_states(chunks, normalization(policy, params), config)
    return cluster.symmetric_mean_distance(cluster.time_aligned_distance(states, config.window))


def mode_scale(policy: FlowPolicy, params: Any, observations: Any, key: Array,
               config: A3Config = A3Config(), batch: int = 64) -> float:
    """The policy's mode scale from a batch of observations (a pytree with a leading axis N).

    Args:
      policy, params: the `FlowPolicy` and its parameters.
      observations: N observations stacked on axis 0, in the form `policy.encode` takes.
      key: PRNG key for the samples.
      config: K, num_steps, window, distance_scale and gripper dims of the decisions it calibrates.
      batch: observations per jitted call.

    Returns:
      the scale, a positive float in D̄ units (σ² per step).
    """
    if config.num_samples < 2:
        raise ValueError("calibrating a mode scale needs num_samples ≥ 2")
    n = jax.tree.leaves(observations)[0].shape[0]
    if n < 1:
        raise ValueError("calibrating a mode scale needs at least one observation")
    distances = jax.jit(jax.vmap(lambda o, k: decision_distances(policy, params, o, k, config)))
    keys = jax.random.split(key, n)
    parts = [distances(jax.tree.map(lambda x: x[i:i + batch], observations), keys[i:i + batch])
             for i in range(0, n, batch)]
    return max(float(cluster.nearest_neighbour_scale(jnp.concatenate(parts))), cluster.SCALE_FLOOR)
