"""The reference flow-matching action expert (a π0-style transformer) and its bundled checkpoints."""

from a3_jax.models.bundle import available, info, load, load_policy, save_policy
from a3_jax.models.config import ATTENTIONS, PRESETS, ModelConfig, preset
from a3_jax.models.policy import (compute_params, init_params, make_obs, make_policy, num_parameters,
                                  with_compute, with_obs_stats, with_weights)
from a3_jax.models.transformer import ActionExpert, Context, time_embedding

__all__ = [
    "ATTENTIONS", "ActionExpert", "Context", "ModelConfig", "PRESETS", "available", "compute_params",
    "info", "init_params", "load", "load_policy", "make_obs", "make_policy", "num_parameters", "preset",
    "save_policy", "time_embedding", "with_compute", "with_obs_stats", "with_weights",
]
