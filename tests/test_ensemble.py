"""strategies/ensemble.py: ACT's temporal ensembling against a NumPy transcription, on a policy whose
chunks are known exactly, and in both harnesses."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import strategies
from a3_jax.eval.host import JaxVectorEnv, run_host
from a3_jax.eval.rollout import rollout
from a3_jax.strategies import TemporalEnsemble
from a3_jax.strategies.ensemble import ensembled_action
from toy_env import PointPolicy, PointReach
from toy_policies import RampPolicy


def np_temporal_ensemble(chunks, m):
    """ACT's rule written out: at step t, every chunk predicted at t' ∈ (t − H, t] holds
    `chunks[t'][t − t']`; those predictions, oldest first, are averaged with `exp(−m·i)` / Σ."""
    h = chunks.shape[1]
    out = []
    for t in range(len(chunks)):
        preds = [chunks[tp][t - tp] for tp in range(max(0, t - h + 1), t + 1)]  # oldest first
        w = np.exp(-m * np.arange(len(preds)))
        out.append(np.sum(w[:, None] * np.array(preds), axis=0) / w.sum())
    return np.array(out)


@pytest.mark.parametrize("m", [0.01, 0.0, 0.7, -0.5])
def test_ensembled_actions_match_numpy_on_chunks_known_exactly(m):
    """RampPolicy's chunk at decision t (obs = 100·t) is `100·t + j` at position j, so the action
    executed at step t is a known weighted mean of `100·(t − s) + s`, s = 0 … min(t, H − 1)."""
    h, steps = 4, 9
    strategy = TemporalEnsemble(RampPolicy(horizon=h, action_dim=2), m=m, num_steps=3)
    plan = jax.jit(strategy.plan)
    state, executed = strategy.init(), []
    for t in range(steps):
        commitment, state = plan(None, jnp.full((1,), 100.0 * t), jax.random.key(t), state)
        assert int(commitment.horizon) == 1 and bool(commitment.mask[0]) and not bool(commitment.mask[1:].any())
        assert int(commitment.info.nfe) == 3
        executed.append(np.asarray(commitment.actions[0]))
    chunks = np.array([[[100.0 * t + j] * 2 for j in range(h)] for t in range(steps)])
    np.testing.assert_allclose(np.array(executed), np_temporal_ensemble(chunks, m), rtol=1e-5, atol=1e-3)
    # The first step has one prediction; with m = 0 step 5 averages 500, 401, 302, 203.
    np.testing.assert_allclose(executed[0], [0.0, 0.0], atol=1e-4)
    if m == 0.0:
        np.testing.assert_allclose(executed[5], [351.5, 351.5], rtol=1e-6)


def test_ensembled_action_weights_oldest_first_and_skips_empty_rows():
    chunks = jnp.zeros((3, 3, 1)).at[0, 0].set(1.0).at[1, 1].set(2.0).at[2, 2].set(3.0)
    both = jnp.array([True, True, False])  # rows 0 (newest) and 1 hold chunks; row 2 is empty
    np.testing.assert_allclose(ensembled_action(chunks, both, 0.0), [1.5])
    np.testing.assert_allclose(ensembled_action(chunks, both, 50.0), [2.0], atol=1e-6)  # the oldest
    np.testing.assert_allclose(ensembled_action(chunks, both, -50.0), [1.0], atol=1e-6)  # the newest
    w = np.exp(-0.3 * np.arange(3))  # i = 0 for row 2 (oldest), 2 for row 0
    np.testing.assert_allclose(ensembled_action(chunks, jnp.ones(3, bool), 0.3),
                               [(w[0] * 3 + w[1] * 2 + w[2] * 1) / w.sum()], rtol=1e-6)
    np.testing.assert_allclose(ensembled_action(chunks, jnp.array([True, False, False]), 0.3), [1.0])


def test_ensemble_queries_every_step_in_both_harnesses_with_the_same_decisions():
    env = PointReach(episode_length=8)
    strategy = strategies.parse("ensemble:m=0.1:num_steps=3", PointPolicy(horizon=4, scatter_from=2))
    key = jax.random.key(2)
    jitted = rollout(env, strategy, None, key, 2)
    np.testing.assert_array_equal(jitted.stats.decisions, jitted.stats.steps)  # one query a step
    np.testing.assert_array_equal(jitted.stats.horizon_counts[:, 0], jitted.stats.decisions)
    np.testing.assert_array_equal(jitted.stats.nfe, 3 * jitted.stats.decisions)
    host = run_host(JaxVectorEnv(env, key, 2), strategy, None, key, env.episode_length)
    for name, a, b in zip(jitted.stats._fields, jitted.stats, host.stats):
        np.testing.assert_array_equal(np.asarray(a), b, err_msg=name)


def test_bad_parameters_are_rejected():
    policy = PointPolicy(horizon=4)
    with pytest.raises(ValueError, match="finite"):
        TemporalEnsemble(policy, m=float("nan"))
    with pytest.raises(ValueError, match="num_steps"):
        TemporalEnsemble(policy, num_steps=0)
    for text, message in (("ensemble:m=big", "takes a number"), ("ensemble:k=1", "FIELD one of m, num_steps"),
                          ("ensemble:num_steps=0", "num_steps must be ≥ 1")):
        with pytest.raises(ValueError, match=message):
            strategies.parse(text, policy)
