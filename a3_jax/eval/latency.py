"""Per-decision latency of a strategy: one jitted `plan` call for one observation, median of repeats."""

import time

import jax
import jax.numpy as jnp
import numpy as np

from a3_jax.frozen import Frozen

LATENCY_JSON = "decision_latency.json"
"""The file of a results folder holding its methods' decision latencies, measured apart from its
untimed runs: `benchmarks/decision_latency.py` writes it, `benchmarks/baselines.py` reads it."""


def decision_latency(strategy, params, obs, key: jax.Array, repeats: int = 20, delay: int = 0) -> float:
    """Median wall time in seconds of `strategy.plan` at batch 1 (compiled, warmed up, synced).

    Each repeat uses a fresh key so no result is reused; `jax.block_until_ready` ends each timing.
    `delay` d > 0: `strategy.plan_delayed` with d frozen actions and an overlap (zeros), the decision
    under delay.
    """
    plan = jax.jit(strategy.plan)
    if delay:
        h, a = strategy.policy.horizon, strategy.policy.action_dim
        frozen = Frozen(jnp.zeros((delay, a), jnp.float32), jnp.bool_(True), jnp.zeros((h, a), jnp.float32),
                        jnp.int32(h))
        plan = jax.jit(lambda p, o, k, s: strategy.plan_delayed(p, o, k, s, frozen))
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
