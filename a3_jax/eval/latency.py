"""Per-decision latency of a strategy: one jitted `plan` call for one observation, median of repeats."""

import time

import jax
import numpy as np


def decision_latency(strategy, params, obs, key: jax.Array, repeats: int = 20) -> float:
    """Median wall time in seconds of `strategy.plan` at batch 1 (compiled, warmed up, synced).

    Each repeat uses a fresh key so no result is reused; `jax.block_until_ready` ends each timing.
    """
    plan = jax.jit(strategy.plan)
    state = strategy.init()
    keys = jax.random.split(key, repeats + 2)
    for k in keys[:2]:
        jax.block_until_ready(plan(params, obs, k, state))
    times = []
    for k in keys[2:]:
        start = time.perf_counter()
        jax.block_until_ready(plan(params, obs, k, state))
        times.append(time.perf_counter() - start)
    return float(np.median(times))
