"""The action expert as a `FlowPolicy`: construction, parameter initialisation, observations.

`make_policy(config)` wraps `ActionExpert` in the core's `FlaxPolicy` adapter (hashable, so it is a
static jit argument), with the optional capabilities the config trains: `attention` always,
`horizon_velocities` with `ModelConfig.horizons`, `discrete_actions` with `ModelConfig.action_bins`. Its params are a `PolicyParams`:

    PolicyParams(
        variables={"params": <trainable weights>,
                   "obs_stats": {"mean": (num_tasks, obs_dim), "std": (num_tasks, obs_dim)}},
        normalization=Normalization(mean=(A,), std=(A,)))

Observations are dicts `{"state": (obs_dim,) float32, "task": () int32}`; a model that declares
`pad_obs` (a multi-task model whose tasks' states differ in length) also takes shorter states and
zero-pads them. The state is raw: the policy normalises it with its task's statistics.
"""

import dataclasses
import functools
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from a3_jax.models.config import ModelConfig
from a3_jax.models.transformer import OBS_STATS, ActionExpert, cast_weights
from a3_jax.policy import FlaxPolicy, Normalization, PolicyParams

Array = jax.Array


def make_policy(config: ModelConfig) -> FlaxPolicy:
    """The `FlowPolicy` for `config` (complete: action_dim, obs_dim, num_tasks set)."""
    config.validate()
    return FlaxPolicy(ActionExpert(config), horizon=config.horizon, action_dim=config.action_dim,
                      attention_method="attention",
                      horizons_method="horizon_velocities" if config.horizons else None,
                      discrete_method="discrete_actions" if config.action_bins else None)


def _expert(policy: FlaxPolicy, what: str) -> ActionExpert:
    """`policy`'s `ActionExpert` module; a `ValueError` saying `what` needs one otherwise."""
    module = getattr(policy, "module", None)
    if not isinstance(module, ActionExpert):
        raise ValueError(f"{what} needs a FlaxPolicy of the reference action expert (its ModelConfig), "
                         f"got {type(policy).__name__}")
    return module


def with_compute(policy: FlaxPolicy, *, dtype: str | None = None, unroll_depth: bool | None = None,
                 attention: str | None = None, fused_blocks: bool | None = None) -> FlaxPolicy:
    """`policy` (the reference action expert's) computed differently, the same parameters (stored
    float32), mode scale, default horizon and capabilities: in `dtype` (one of `ModelConfig`'s
    `DTYPES`), with its blocks compiled as straight-line code (`unroll_depth=True`: on an H200 the
    large preset's `commit` took 6.74 ms instead of 8.49 at the same compile time,
    docs/performance.md), with another attention kernel (`attention`, one of `ATTENTIONS`,
    e.g. `"cudnn"` on an NVIDIA GPU), and/or with the batched velocity's blocks as Pallas kernels
    (`fused_blocks=True`, `a3_jax.models.fused`; inference only). None keeps the policy's own setting.

    Raises:
      ValueError: `policy` is not one of the reference action expert, or `dtype` or `attention` is
        unknown (or cuDNN attention with a float32 dtype).
    """
    module = _expert(policy, "another computation")
    changes = {name: value for name, value in (("dtype", dtype), ("unroll_depth", unroll_depth),
                                               ("attention", attention), ("fused_blocks", fused_blocks))
               if value is not None}
    config = dataclasses.replace(module.config, **changes)
    config.validate()
    return dataclasses.replace(policy, module=module.clone(config=config))


def compute_params(policy: FlaxPolicy, params: PolicyParams) -> PolicyParams:
    """`params` for inference with `policy` (the reference action expert's): the weights the model
    casts to its computation dtype before use (`transformer.CAST_BEFORE_USE`) stored in that dtype.
    Same outputs, bit for bit; call it once after loading a bfloat16 policy, outside the jitted loop,
    and every decision reads half-width weights instead of converting float32 ones at each Euler step
    (those converts were the largest kernels of the large preset's `commit` on an H200,
    docs/performance.md). Keep the float32 params for training. Identity for a float32 policy.

    Raises:
      ValueError: `policy` is not one of the reference action expert.
    """
    module = _expert(policy, "compute_params")
    return with_weights(params, cast_weights(module.config, params.variables["params"]))


def make_obs(state: Any, task: Any = 0) -> dict:
    """The observation dict the policy reads: `{"state": (d,) float32, "task": () int32}`."""
    return {"state": jnp.asarray(state, jnp.float32), "task": jnp.asarray(task, jnp.int32)}


def init_params(config: ModelConfig, key: Array, normalization: Normalization | None = None,
                obs_mean: Any = None, obs_std: Any = None) -> PolicyParams:
    """Fresh parameters for `config`, with the given normalisation statistics.

    Args:
      config: a complete `ModelConfig`.
      key: PRNG key for the weights.
      normalization: action statistics, `(A,)` each; identity if None.
      obs_mean, obs_std: `(num_tasks, obs_dim)` observation statistics; zeros / ones if None.

    Returns:
      `PolicyParams` (float32 weights).
    """
    config.validate()
    variables = _init_variables(config, key)
    params = PolicyParams(dict(variables), normalization or Normalization.identity(config.action_dim))
    shape = (config.num_tasks, config.obs_dim)
    return with_obs_stats(params,
                          np.zeros(shape, np.float32) if obs_mean is None else obs_mean,
                          np.ones(shape, np.float32) if obs_std is None else obs_std)


@functools.partial(jax.jit, static_argnums=0)
def _init_variables(config: ModelConfig, key: Array) -> dict:
    obs = make_obs(jnp.zeros((config.obs_dim,)), 0)
    x_t = jnp.zeros((config.horizon, config.action_dim), jnp.float32)
    return ActionExpert(config).init(key, obs, x_t, jnp.float32(0.5))


def with_obs_stats(params: PolicyParams, obs_mean: Any, obs_std: Any) -> PolicyParams:
    """`params` with its observation statistics replaced: `obs_mean`, `obs_std` `(num_tasks, obs_dim)`,
    raw observation units, the shapes already there."""
    stats = params.variables[OBS_STATS]
    mean, std = jnp.asarray(obs_mean, jnp.float32), jnp.asarray(obs_std, jnp.float32)
    if mean.shape != stats["mean"].shape or std.shape != stats["std"].shape:
        raise ValueError(f"obs stats must be {stats['mean'].shape}, got {mean.shape}, {std.shape}")
    variables = {**params.variables, OBS_STATS: {"mean": mean, "std": std}}
    return PolicyParams(variables, params.normalization)


def with_weights(params: PolicyParams, weights: Any) -> PolicyParams:
    """`params` with its trainable weights (`variables["params"]`) replaced."""
    return PolicyParams({**params.variables, "params": weights}, params.normalization)


def num_parameters(params: PolicyParams) -> int:
    """Number of trainable scalars."""
    return sum(int(np.prod(x.shape)) for x in jax.tree.leaves(params.variables["params"]))
