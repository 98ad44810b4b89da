"""Stage 1: K candidate chunks from K independent noises, in one batched pass (DESIGN §4.1).

The one sampler of the package: A³ draws its K candidates with it, and the fixed-horizon baseline
(`strategies.Fixed`) its single chunk with K = 1 (bit-identical to an unbatched draw from the same
key: the (1, H, A) noise is the (H, A) noise)."""

import jax

from a3_jax import flow
from a3_jax.spread import batch_map

Array = jax.Array


def sample_chunks(velocity_fn: flow.VelocityFn, key: Array, num_samples: int, horizon: int,
                  action_dim: int, num_steps: int, unroll: bool = False, devices: int = 1) -> Array:
    """Draws K chunks `A^(k)` from ε^(k) ~ N(0, I), vmapped over K with one shared context.

    Args:
      velocity_fn: `(x_t (H, A), t ()) -> (H, A)`, the policy's velocity on one fixed context.
      key: PRNG key for the K noises.
      num_samples: K ≥ 1 (static).
      horizon, action_dim: H and A (static).
      num_steps: Euler steps N (static).
      unroll: unroll the Euler loop (see `flow.sample`).
      devices: devices sharing the K samples (inside `spread.over_devices`; 1: plain vmap).

    Returns:
      `(K, H, A)` chunks, normalised action units.
    """
    noise = jax.random.normal(key, (num_samples, horizon, action_dim))
    return batch_map(lambda eps: flow.sample(velocity_fn, eps, num_steps, unroll), noise,
                     devices=devices)
