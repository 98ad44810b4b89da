"""The data order: which samples each training step sees, as a pure function of (key, step).

The sample stream is the concatenation of epoch permutations, `perm_e = permutation(fold_in(key, e),
S)`, and step `s` takes stream positions `[s·B, (s + 1)·B)`. So every epoch visits every sample
exactly once (no sample is dropped, batches straddle epoch boundaries), and the batch at a step
depends on nothing but the key and the step number: a run resumed from a checkpoint at step s sees
the same batches as one that never stopped.
"""

import jax
import jax.numpy as jnp

Array = jax.Array


def batch_indices(key: Array, first_step: Array, num_steps: int, batch_size: int,
                  num_samples: int) -> Array:
    """Sample ids for the steps `first_step … first_step + num_steps − 1`.

    Each call computes only the (few) epoch permutations its steps touch, so a `lax.scan` over
    `num_steps` steps needs one call, not one permutation per step.

    Args:
      key: PRNG key of the data order.
      first_step: `()` int, the first step (may be traced).
      num_steps, batch_size, num_samples: static ints (steps, B, S); `B · S < 2³¹`.

    Returns:
      `(num_steps, batch_size)` int32 in `[0, num_samples)`.
    """
    if num_samples < 1:
        raise ValueError("no samples to draw batches from")
    if batch_size * num_samples >= 2**31:
        raise ValueError(f"batch_size · num_samples = {batch_size * num_samples} overflows int32")
    first_step = jnp.asarray(first_step, jnp.int32)
    # first_step · B = epoch0 · S + offset0, without forming the (possibly huge) product.
    whole, part = first_step // num_samples, first_step % num_samples
    epoch0 = whole * batch_size + (part * batch_size) // num_samples
    offset0 = (part * batch_size) % num_samples
    count = num_steps * batch_size
    num_epochs = (num_samples - 1 + count - 1) // num_samples + 1   # static bound on epochs touched
    perms = jax.vmap(lambda e: jax.random.permutation(jax.random.fold_in(key, epoch0 + e),
                                                      num_samples))(jnp.arange(num_epochs))
    position = offset0 + jnp.arange(count, dtype=jnp.int32)
    ids = perms[position // num_samples, position % num_samples]
    return ids.reshape(num_steps, batch_size).astype(jnp.int32)
