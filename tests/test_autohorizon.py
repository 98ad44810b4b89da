"""strategies/autohorizon.py: the attention-centroid rule against a NumPy transcription on maps whose
answer is known, a toy policy with hand-made attention, both harnesses, the name grammar, and the
real action expert."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import models, strategies
from a3_jax.eval import results
from a3_jax.eval.host import JaxVectorEnv, run_host
from a3_jax.eval.rollout import rollout
from a3_jax.strategies import AutoHorizon, Fixed, spec
from a3_jax.strategies.autohorizon import attention_centroids, attention_horizon
from toy_env import PointPolicy, PointReach
from toy_policies import AttentivePolicy, RampPolicy


def np_autohorizon(attention, threshold, min_horizon, max_horizon):
    """The rule written out: c_i = mean over heads of Σ_j j·A[h, i, j]; the first i ≥ 1 with
    c_i − c_{i−1} < threshold (or not finite) gives l = i, else l = H; then the clamp."""
    attention = np.asarray(attention, np.float64)
    heads, h, _ = attention.shape
    c = [np.mean([sum(j * attention[head, i, j] for j in range(h)) for head in range(heads)]) for i in range(h)]
    horizon = h
    for i in range(1, h):
        if not c[i] - c[i - 1] >= threshold:
            horizon = i
            break
    return min(max(horizon, min_horizon), max_horizon)


def collapse_map(h, k):
    """Rows 0 … k − 1 on the diagonal, rows k … H − 1 all on column k − 1."""
    a = np.zeros((h, h), np.float32)
    for i in range(h):
        a[i, i if i < k else k - 1] = 1.0
    return a


def rule(attention, threshold=0.5, min_horizon=1, max_horizon=None):
    a = jnp.asarray(attention)
    h = a.shape[-1]
    return int(attention_horizon(attention_centroids(a), threshold, min_horizon, max_horizon or h))


def test_constructed_maps_commit_their_known_horizon():
    h = 8
    assert rule(np.eye(h)) == h                                  # the pointer follows every query
    for k in range(1, h + 1):
        assert rule(collapse_map(h, k)) == k                     # stuck on column k − 1 from query k
    assert rule(np.eye(1)) == 1                                  # H = 1
    uniform = np.full((h, h), 1.0 / h, np.float32)
    assert rule(uniform) == 1                                    # never advances
    # Heads are averaged: a diagonal head and a collapsed one advance 1/2 a query past k.
    both = np.stack([collapse_map(h, 3), np.eye(h, dtype=np.float32)])
    assert rule(both, threshold=0.75) == 3 and rule(both, threshold=0.5) == h
    # Clamping to [min_horizon, max_horizon].
    assert rule(collapse_map(h, 2), min_horizon=4) == 4
    assert rule(np.eye(h), max_horizon=5) == 5
    assert rule(collapse_map(h, 6), min_horizon=2, max_horizon=4) == 4
    # A non-finite map is a stall at once: the shortest commitment.
    assert rule(np.full((h, h), np.nan, np.float32), min_horizon=2) == 2


@pytest.mark.parametrize("seed", range(6))
def test_rule_matches_numpy_on_random_maps(seed):
    rng = np.random.default_rng(seed)
    heads, h = int(rng.integers(1, 4)), int(rng.integers(1, 10))
    logits = rng.normal(size=(heads, h, h)) * 3 + 4 * np.eye(h) * rng.uniform()
    attention = np.exp(logits) / np.exp(logits).sum(-1, keepdims=True)
    threshold = float(rng.uniform(-0.5, 1.0))
    low = int(rng.integers(1, h + 1))
    high = int(rng.integers(low, h + 1))
    got = int(jax.jit(lambda a: attention_horizon(attention_centroids(a), threshold, low, high))(attention))
    assert got == np_autohorizon(attention, threshold, low, high)
    c = np.mean(np.sum(attention * np.arange(h), -1), 0)
    np.testing.assert_allclose(attention_centroids(jnp.asarray(attention, jnp.float32)), c, rtol=1e-5, atol=1e-5)


def test_plan_reads_the_toy_attention_at_the_configured_step():
    """AttentivePolicy collapses at k = 2 + s at Euler step s (drift = N = 10); its two heads
    advance 1 per query before k and 1/2 after, so threshold 0.75 commits k and 0.5 commits H."""
    policy = AttentivePolicy(RampPolicy(horizon=8, action_dim=2), collapse_at=2, drift=10.0)
    obs, key = jnp.full((1,), 3.0), jax.random.key(0)
    for step in (0, 1, 4, 9):
        strategy = AutoHorizon(policy, threshold=0.75, step=step, num_steps=10)
        commitment, state = jax.jit(strategy.plan)(None, obs, key, strategy.init())
        k = min(2 + step, 8)
        assert int(commitment.horizon) == k and state == ()
        np.testing.assert_array_equal(commitment.mask, np.arange(8) < k)
        assert int(commitment.info.nfe) == 11
    commitment, _ = AutoHorizon(policy, threshold=0.5).plan(None, obs, key, ())
    assert int(commitment.horizon) == 8
    commitment, _ = AutoHorizon(policy, threshold=0.75, max_horizon=1).plan(None, obs, key, ())
    assert int(commitment.horizon) == 1
    # The chunk is Fixed's for the same key (RampPolicy flows every noise onto 3 + j).
    strategy = AutoHorizon(policy, threshold=0.75, num_steps=10)
    chunk = jax.jit(strategy.plan)(None, obs, key, ())[0].actions
    fixed = jax.jit(Fixed(policy, 2).plan)(None, obs, key, Fixed(policy, 2).init())[0].actions
    np.testing.assert_allclose(chunk, fixed, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(chunk[:, 0], 3.0 + np.arange(8), atol=1e-4)


def test_both_harnesses_give_identical_stats():
    env = PointReach(episode_length=12)
    policy = AttentivePolicy(PointPolicy(horizon=4), collapse_at=2)
    strategy = strategies.parse("autohorizon:threshold=0.75:num_steps=3", policy)
    key = jax.random.key(3)
    jitted = rollout(env, strategy, None, key, 2)
    np.testing.assert_array_equal(jitted.stats.nfe, 4 * jitted.stats.decisions)
    np.testing.assert_array_equal(jitted.stats.horizon_sum, 2 * jitted.stats.decisions)
    host = run_host(JaxVectorEnv(env, key, 2), strategy, None, key, env.episode_length)
    for name, a, b in zip(jitted.stats._fields, jitted.stats, host.stats):
        np.testing.assert_array_equal(np.asarray(a), b, err_msg=name)
    row = results.summarize(host.stats, strategy)
    assert row["strategy"] == "autohorizon:threshold=0.75:num_steps=3" and row["kind"] == "autohorizon"
    assert {k: row[k] for k in strategy.params} == {"threshold": 0.75, "step": 0, "min_horizon": 1,
                                                    "max_horizon": None, "num_steps": 3}


FORMS = {
    "autohorizon": {},
    "autohorizon:threshold=0.25": {"threshold": 0.25},
    "autohorizon:step=2:num_steps=5": {"step": 2, "num_steps": 5},
    "autohorizon:min_horizon=2:max_horizon=3": {"min_horizon": 2, "max_horizon": 3},
    "autohorizon:max_horizon=none:threshold=-1": {"threshold": -1.0},
}


@pytest.mark.parametrize("text", FORMS)
def test_names_round_trip(text):
    policy = AttentivePolicy(PointPolicy(horizon=5))
    value = strategies.parse(text, policy)
    assert value == AutoHorizon(policy, **FORMS[text]) and value.name == text
    canonical = spec.name(value)
    assert strategies.parse(canonical, policy) == value and spec.name(strategies.parse(canonical, policy)) == canonical
    assert strategies.describe(text) == {"kind": "autohorizon", **value.params}
    assert value.kind == "autohorizon" and set(value.params) == {"threshold", "step", "min_horizon",
                                                                 "max_horizon", "num_steps"}
    assert spec.name(AutoHorizon(policy, threshold=0.3, max_horizon=4)) == "autohorizon:threshold=0.3:max_horizon=4"


def test_bad_parameters_are_rejected_with_clear_messages():
    policy = AttentivePolicy(PointPolicy(horizon=5))
    for text, message in (("autohorizon:threshold=big", "autohorizon.threshold takes a number"),
                          ("autohorizon:threshold=nan", "threshold must be a finite number"),
                          ("autohorizon:k=1", "FIELD one of threshold, step, min_horizon, max_horizon, num_steps"),
                          ("autohorizon:step=10", r"step must be in 0…9"),
                          ("autohorizon:step=3:num_steps=3", r"step must be in 0…2"),
                          ("autohorizon:num_steps=0", "num_steps must be ≥ 1"),
                          ("autohorizon:min_horizon=0", "min_horizon must be in 1…5"),
                          ("autohorizon:min_horizon=6", "min_horizon must be in 1…5"),
                          ("autohorizon:max_horizon=6", "max_horizon must be in 1…5"),
                          ("autohorizon:min_horizon=3:max_horizon=2", "max_horizon must be in 3…5"),
                          ("autohorizon:max_horizon=all", "max_horizon takes an int or none")):
        with pytest.raises(ValueError, match=message):
            strategies.parse(text, policy)
        if "…5" not in message:  # a bound on H needs the policy; describe reads the name alone
            assert strategies.describe(text) == {"kind": None}
    for kwargs, message in (({"threshold": float("inf")}, "finite"), ({"step": -1}, "step must be"),
                            ({"num_steps": 0}, "num_steps"), ({"min_horizon": 9}, "min_horizon"),
                            ({"max_horizon": 0}, "max_horizon")):
        with pytest.raises(ValueError, match=message):
            AutoHorizon(policy, **kwargs)


def test_a_policy_without_attention_is_refused():
    with pytest.raises(ValueError, match="no `attention"):
        AutoHorizon(PointPolicy(horizon=5))
    with pytest.raises(ValueError, match="no `attention"):
        strategies.parse("autohorizon", PointPolicy(horizon=5))


def test_the_action_expert_plans_a_horizon_in_range():
    config = models.ModelConfig(horizon=6, action_dim=3, obs_dim=4, num_tasks=1, width=16, depth=1,
                                heads=2, mlp_ratio=1, prefix_tokens=1)
    policy = models.make_policy(config)
    params = models.init_params(config, jax.random.key(0))
    strategy = AutoHorizon(policy, min_horizon=2, num_steps=2, step=1)
    commitment, _ = jax.jit(strategy.plan)(params, models.make_obs(jnp.ones(4)), jax.random.key(1), ())
    assert 2 <= int(commitment.horizon) <= 6
    assert commitment.actions.shape == (6, 3) and commitment.info.centroids.shape == (6,)
    assert np.all(np.isfinite(commitment.info.centroids))
    # Without its attention method the same module is refused.
    from a3_jax.policy import FlaxPolicy
    with pytest.raises(ValueError, match="attention_method"):
        AutoHorizon(FlaxPolicy(policy.module, horizon=6, action_dim=3))
