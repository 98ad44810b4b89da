"""Training throughput: samples per second of `train_steps` for a model and batch size."""

import time
from typing import Any

import jax
import numpy as np

from a3_jax.models.config import ModelConfig
from a3_jax.models.policy import init_params, make_policy
from a3_jax.train.chunks import prepare
from a3_jax.train.config import TrainConfig
from a3_jax.train.fit import resolve_model
from a3_jax.train.state import create_state
from a3_jax.train.step import train_steps
from a3_jax.train.synthetic import linear_demos


def measure(model: ModelConfig, batch_size: int, *, steps_per_call: int = 20, repeats: int = 3,
            obs_dim: int = 24, seed: int = 0) -> dict[str, Any]:
    """Times `repeats` calls of `steps_per_call` optimiser steps on synthetic demonstrations.

    The first call (compilation) is timed separately; the reported rate is the median over the
    timed calls, each synchronised with `block_until_ready`.

    Returns:
      `{"batch_size", "num_parameters", "compile_s", "step_ms", "samples_per_second", ...}`.
    """
    demos = linear_demos(jax.random.key(seed), 64, 100, obs_dim=obs_dim)
    model = resolve_model(model, [demos])
    config = TrainConfig(model=model, steps=10**6, batch_size=batch_size,
                         steps_per_call=steps_per_call, eval_every=steps_per_call,
                         checkpoint_every=steps_per_call).validate()
    data = prepare([demos], jax.random.key(seed), model.obs_dim, 0.0)
    fresh = init_params(model, jax.random.key(seed), data.normalization, data.obs_mean,
                        data.obs_std)
    state = create_state(config, fresh.variables["params"], jax.random.key(seed))
    policy, obs_stats = make_policy(model), fresh.variables["obs_stats"]

    def call(state):
        state, out = train_steps(state, data.train, obs_stats, policy=policy, config=config,
                                 num_steps=steps_per_call)
        jax.block_until_ready(out["loss"])
        return state, out

    tic = time.perf_counter()
    state, out = call(state)
    compile_s = time.perf_counter() - tic
    seconds = []
    for _ in range(repeats):
        tic = time.perf_counter()
        state, out = call(state)
        seconds.append(time.perf_counter() - tic)
    per_call = float(np.median(seconds))
    return {"batch_size": batch_size, "num_parameters": int(state.params.shape[0]),
            "horizon": model.horizon, "width": model.width, "depth": model.depth,
            "dtype": model.dtype, "steps_per_call": steps_per_call, "repeats": repeats,
            "compile_and_first_call_s": compile_s, "step_ms": 1e3 * per_call / steps_per_call,
            "samples_per_second": steps_per_call * batch_size / per_call,
            "final_loss": float(np.asarray(out["loss"])[-1])}
