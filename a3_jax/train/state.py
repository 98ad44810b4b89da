"""`TrainState` and the optimiser: AdamW with warmup + cosine schedule, clipping, and an EMA.

The trainable weights are kept as one flat float32 vector (`ravel_weights`; `unravel_weights` gives
the module's tree back). The optimiser, the clipping and the EMA then are a handful of vector ops
instead of a few per parameter tensor, which cuts XLA compile time several-fold on CPU and kernel
launches on GPU, and the checkpoint holds a few large arrays.
"""

import functools
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from a3_jax.models.config import ModelConfig
from a3_jax.models.policy import init_params
from a3_jax.train.config import TrainConfig

Array = jax.Array


@struct.dataclass
class TrainState:
    """Everything a training run carries from step to step; one pytree, checkpointed whole.

    Attributes:
      step: `()` int32, optimiser steps taken.
      params: `(N,)` float32, the trainable weights raveled (`unravel_weights` for the tree).
      ema_params: `(N,)` float32, their exponential moving average (the weights `fit` returns).
      opt_state: optax state of `make_optimizer(config)` over the flat vector.
      rng: `(2,)` uint32 raw PRNG key of the run; per-step keys are derived by `fold_in(·, step)`,
        so the state at step s determines everything after it.
    """

    step: Array
    params: Array
    ema_params: Array
    opt_state: Any
    rng: Array


class WeightsLayout(NamedTuple):
    """How the flat weight vector maps to the module's `variables["params"]` tree."""

    treedef: Any
    shapes: tuple[tuple[int, ...], ...]

    @property
    def size(self) -> int:
        return int(sum(np.prod(s, dtype=np.int64) for s in self.shapes))


@functools.lru_cache(maxsize=None)
def weights_layout(config: ModelConfig) -> WeightsLayout:
    """The layout of the trainable weights of a model `config` (computed abstractly, no init)."""
    tree = jax.eval_shape(lambda: init_params(config, jax.random.key(0))).variables["params"]
    leaves, treedef = jax.tree.flatten(tree)
    return WeightsLayout(treedef, tuple(tuple(x.shape) for x in leaves))


def ravel_weights(weights: Any) -> Array:
    """The weights tree as one `(N,)` float32 vector, leaves in `jax.tree.flatten` order."""
    return jnp.concatenate([jnp.ravel(x).astype(jnp.float32) for x in jax.tree.leaves(weights)])


def unravel_weights(flat: Array, layout: WeightsLayout) -> Any:
    """Inverse of `ravel_weights`."""
    if flat.shape != (layout.size,):
        raise ValueError(f"flat weights must be ({layout.size},), got {flat.shape}")
    sizes = [int(np.prod(s, dtype=np.int64)) for s in layout.shapes]
    offsets = np.cumsum([0] + sizes)
    leaves = [flat[o:o + n].reshape(s) for o, n, s in zip(offsets, sizes, layout.shapes)]
    return jax.tree.unflatten(layout.treedef, leaves)


def learning_rate_schedule(config: TrainConfig) -> optax.Schedule:
    """Linear warmup from 0 to the peak, then cosine decay to `end_learning_rate_fraction` of it."""
    warmup = min(config.warmup_steps, config.steps - 1)
    return optax.warmup_cosine_decay_schedule(
        init_value=0.0, peak_value=config.learning_rate, warmup_steps=warmup,
        decay_steps=max(config.steps, warmup + 1),
        end_value=config.learning_rate * config.end_learning_rate_fraction)


def make_optimizer(config: TrainConfig) -> optax.GradientTransformation:
    """Global-norm clipping, then AdamW (decoupled weight decay on all weights) on the schedule."""
    return optax.chain(
        optax.clip_by_global_norm(config.clip_norm),
        optax.adamw(learning_rate_schedule(config), b1=config.adam_b1, b2=config.adam_b2,
                    weight_decay=config.weight_decay))


def create_state(config: TrainConfig, weights: Any, key: Array) -> TrainState:
    """The state at step 0: `weights` (a tree) as initial weights and EMA, a fresh optimiser state.

    `key` may be a typed or a raw key; the state stores its raw `(2,)` uint32 data.
    """
    if jnp.issubdtype(key.dtype, jax.dtypes.prng_key):
        key = jax.random.key_data(key)
    return _create_state(config, weights, key)


@functools.partial(jax.jit, static_argnums=0)
def _create_state(config: TrainConfig, weights: Any, key: Array) -> TrainState:
    flat = ravel_weights(weights)
    return TrainState(step=jnp.zeros((), jnp.int32), params=flat, ema_params=flat,
                      opt_state=make_optimizer(config).init(flat),
                      rng=jnp.asarray(key, jnp.uint32))


def ema_update(ema: Array, params: Array, step: Array, decay: float) -> Array:
    """`ema ← d·ema + (1 − d)·params` with `d = min(decay, (1 + step) / (10 + step))`."""
    d = jnp.minimum(decay, (1.0 + step) / (10.0 + step))
    return d * ema + (1.0 - d) * params
