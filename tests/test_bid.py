"""strategies/bid.py: BID's two criteria against a NumPy transcription, cases whose answer the rule
fixes, toy policies, both harnesses, and loading the weak policy by name."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import strategies
from a3_jax.eval.host import JaxVectorEnv, run_host
from a3_jax.eval.rollout import rollout
from a3_jax.strategies import BID, BIDState, WeakPolicy
from a3_jax.strategies.bid import backward_coherence, forward_contrast
from toy_env import PointPolicy, PointReach
from toy_policies import BimodalPolicy, TargetPolicy, keys


def np_bid(candidates, negatives, previous, valid, executed, decay):
    """BID's rule written out: L_B = Σ_τ ρ^τ‖a_τ − prev_{l+τ}‖ / Σ_τ ρ^τ over the overlap,
    L_F = mean over the other samples of d − mean over the weak samples of d, d the mean per-step
    distance; the argmin of L_B + L_F (ties: the lowest index)."""
    n, h, _ = candidates.shape

    def d(a, b):
        return np.mean([np.linalg.norm(a[j] - b[j]) for j in range(h)])

    back, fwd = np.zeros(n), np.zeros(n)
    for k in range(n):
        if valid and executed < h:
            w = np.array([decay ** tau for tau in range(h - executed)])
            dist = [np.linalg.norm(candidates[k, tau] - previous[executed + tau]) for tau in range(h - executed)]
            back[k] = np.dot(w, dist) / w.sum()
        others = [d(candidates[k], candidates[o]) for o in range(n) if o != k]
        fwd[k] = np.mean(others) if others else 0.0
        if negatives is not None:
            fwd[k] -= np.mean([d(candidates[k], neg) for neg in negatives])
    return back, fwd, int(np.argmin(back + fwd))


@pytest.mark.parametrize("executed", [1, 3, 5])
@pytest.mark.parametrize("seed", range(3))
def test_scores_and_choice_match_numpy(seed, executed):
    k = jax.random.split(jax.random.key(seed), 3)
    cand = np.asarray(jax.random.normal(k[0], (6, 5, 3)))
    neg = np.asarray(jax.random.normal(k[1], (6, 5, 3))) + 0.5
    prev = np.asarray(jax.random.normal(k[2], (5, 3)))
    for negatives in (neg, None):
        back = np.asarray(jax.jit(backward_coherence, static_argnums=(2, 3))(cand, prev, executed, 0.6))
        fwd = np.asarray(jax.jit(forward_contrast)(cand, negatives))
        want_back, want_fwd, want_choice = np_bid(cand, negatives, prev, True, executed, 0.6)
        np.testing.assert_allclose(back, want_back, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(fwd, want_fwd, rtol=1e-5, atol=1e-6)
        assert int(np.argmin(back + fwd)) == want_choice


def test_known_answers_on_constructed_chunks():
    """Backward: the candidate that continues the previous plan wins when forward terms tie.
    Forward: of two equal modes, the one the weak policy does not produce wins."""
    h, a = 4, 2
    up, down = np.ones((h, a)), -np.ones((h, a))
    cand = np.stack([up, up, down, down])
    prev = np.concatenate([np.zeros((1, a)), -np.ones((h - 1, a))])  # after 1 step: continues `down`
    back = np.asarray(backward_coherence(cand, prev, 1, 0.5))
    np.testing.assert_allclose(back, [2 * np.sqrt(2)] * 2 + [0.0] * 2, rtol=1e-6)
    fwd = np.asarray(forward_contrast(cand, None))
    assert fwd[0] == fwd[2]  # symmetric modes: forward contrast cannot decide
    assert int(np.argmin(back + fwd)) == 2
    weak_up = np.stack([up] * 3)
    fwd = np.asarray(forward_contrast(cand, weak_up))
    np.testing.assert_allclose(fwd, [2 / 3 * 2 * np.sqrt(2)] * 2 + [2 / 3 * 2 * np.sqrt(2) - 2 * np.sqrt(2)] * 2,
                               rtol=1e-6)
    assert int(np.argmin(fwd)) == 2
    # Nothing of the previous chunk remains after H executed actions, and the decay weights sum to 1.
    np.testing.assert_array_equal(backward_coherence(cand, prev, h, 0.5), np.zeros(4))
    np.testing.assert_allclose(backward_coherence(cand, np.ones((h, a)) * 3, 0, 0.3)[:2], 2 * np.sqrt(2), rtol=1e-6)
    assert float(forward_contrast(cand[:1], None)[0]) == 0.0  # N = 1: no other sample


def _modes(strategy, key):
    """How many of the strong policy's samples go to mode +c (BimodalPolicy: the first noise entry)."""
    policy = strategy.policy
    noise = jax.random.normal(jax.random.split(key)[0], (strategy.samples, policy.horizon, policy.action_dim))
    return int(jnp.sum(noise[:, 0, 0] > policy.split))


def test_forward_contrast_steers_away_from_the_weak_policy():
    """Strong: two equal modes ±2; weak: always +2. Every −2 candidate scores
    `n₊·d/(N−1) − d` against the +2 candidates' `n₋·d/(N−1)`, so −2 wins whenever it was sampled."""
    strong = BimodalPolicy(horizon=4, action_dim=2, split=0.0)
    weak = WeakPolicy(TargetPolicy(horizon=4, action_dim=2), None, "toy")
    bid = BID(strong, weak, samples=6, horizon=2, num_steps=4)
    plan = jax.jit(bid.plan)
    seen = 0
    for key in keys(6, seed=3):
        commitment, state = plan(None, jnp.full((2,), 2.0), key, bid.init())
        plus = _modes(bid, key)
        want = -2.0 if plus < 6 else 2.0
        np.testing.assert_allclose(commitment.actions, np.full((4, 2), want), atol=1e-4)
        assert int(commitment.horizon) == 2 and int(commitment.info.nfe) == 2 * 6 * 4
        assert bool(state.valid)
        seen += plus < 6
    assert seen >= 4


def test_backward_coherence_keeps_the_previous_plan():
    """BimodalPolicy sends ~75 % of samples to +2. Alone (first decision) the majority wins; with a
    previous decision at −2, coherence keeps −2 whenever a −2 candidate exists: its total
    `n₊·d/(N−1)` is below the +2 candidates' `d + n₋·d/(N−1)` (d the distance between the modes)."""
    strong = BimodalPolicy(horizon=5, action_dim=2)
    bid = BID(strong, None, samples=8, horizon=2, num_steps=4)
    plan = jax.jit(bid.plan)
    after_minus = BIDState(jnp.full((5, 2), -2.0), jnp.ones((), bool))
    checked = 0
    for key in keys(8, seed=4):
        plus = _modes(bid, key)
        fresh, _ = plan(None, jnp.zeros(2), key, bid.init())
        if plus != 4:
            assert float(fresh.actions[0, 0]) == pytest.approx(2.0 if plus > 4 else -2.0, abs=1e-4)
        kept, _ = plan(None, jnp.zeros(2), key, after_minus)
        if plus < 8:
            assert float(kept.actions[0, 0]) == pytest.approx(-2.0, abs=1e-4)
            checked += 1
        assert int(kept.info.nfe) == 8 * 4  # no weak policy: the strong samples only
    assert checked >= 6


def test_bid_runs_in_both_harnesses_with_the_same_decisions():
    env = PointReach(episode_length=8)
    policy = PointPolicy(horizon=4, scatter_from=2)
    bid = BID(policy, WeakPolicy(PointPolicy(horizon=4, stall=True), None, "stall"), samples=3,
              horizon=2, num_steps=2)
    key = jax.random.key(5)
    jitted = rollout(env, bid, None, key, 2)
    np.testing.assert_array_equal(jitted.stats.horizon_counts[:, 1], jitted.stats.decisions)
    np.testing.assert_array_equal(jitted.stats.nfe, 2 * 3 * 2 * jitted.stats.decisions)
    host = run_host(JaxVectorEnv(env, key, 2), bid, None, key, env.episode_length)
    for name, a, b in zip(jitted.stats._fields, jitted.stats, host.stats):
        np.testing.assert_array_equal(np.asarray(a), b, err_msg=name)


def test_weak_policy_by_name_and_the_spec_grammar(monkeypatch):
    """`bid:weak=NAME` loads NAME once through `models.load` (here a stand-in: loading itself is
    tested in test_models.py), so parsing a name twice gives equal values sharing one params object."""
    from a3_jax import models
    from a3_jax.strategies import spec

    loaded = []

    def load(name):
        loaded.append(name)
        if name == "short":
            return PointPolicy(horizon=3), {"w": jnp.ones(2)}
        return PointPolicy(horizon=4, stall=True), {"w": jnp.zeros(2)}

    monkeypatch.setattr(models, "load", load)
    spec.weak_policy.cache_clear()
    policy = PointPolicy(horizon=4)
    text = "bid:weak=early/policy:samples=4:horizon=3"
    value = strategies.parse(text, policy)
    assert value == strategies.parse(text, policy) and hash(value) == hash(strategies.parse(text, policy))
    assert loaded == ["early/policy"] and value.weak.policy == PointPolicy(horizon=4, stall=True)
    assert (value.samples, value.horizon, value.decay, value.num_steps) == (4, 3, 0.5, 10)
    assert value.name == text and strategies.parse(spec.name(value), policy) == value
    assert spec.name(value) == "bid:weak=early/policy:samples=4:horizon=3"
    assert strategies.describe(text) == {"kind": "bid", **value.params}
    assert value.params["weak"] == "early/policy" and value.nfe == 2 * 4 * 10
    # Equal parameters in another object make another strategy (a compiled rollout closes over them).
    other = WeakPolicy(value.weak.policy, {"w": jnp.zeros(2)}, value.weak.name)
    assert dataclasses.replace(value, weak=other) != value
    assert BID(policy, WeakPolicy(policy, None)).name == "bid:weak=custom"
    assert strategies.parse("bid:weak=none", policy).weak is None
    with pytest.raises(ValueError, match="the policy's"):
        strategies.parse("bid:weak=short", policy)
    spec.weak_policy.cache_clear()


def test_bad_names_and_values_are_rejected():
    policy = PointPolicy(horizon=4)
    for text, message in (("bid", "needs a weak policy"), ("bid:samples=4", "needs a weak policy"),
                          ("bid:weak=none:horizon=5", "1…4"), ("bid:weak=none:horizon=0", "1…4"),
                          ("bid:weak=none:decay=0", "decay in"), ("bid:weak=none:rho=1", "FIELD one of weak"),
                          ("bid:weak=nowhere/at/all", "no policy named")):
        with pytest.raises(Exception, match=message):
            strategies.parse(text, policy)
    with pytest.raises(TypeError):
        BID(policy)  # the weak policy is a required argument
    with pytest.raises(TypeError, match="WeakPolicy"):
        BID(policy, (policy, None))
    with pytest.raises(ValueError, match="decay"):
        BID(policy, None, decay=1.5)


def test_evaluation_rejects_a_weak_policy_trained_on_other_tasks(monkeypatch):
    from a3_jax import models
    from a3_jax.eval.run import check_weak_policy

    tasks = {"push": ["push"], "push_early": ["push"], "multi_early": ["push", "stack"]}
    monkeypatch.setattr(models, "info", lambda name: {"tasks": tasks[name]})
    policy = PointPolicy(horizon=4)
    check_weak_policy(BID(policy, WeakPolicy(policy, None, "push_early")), "push")
    check_weak_policy(BID(policy, None), "push")  # no weak policy, nothing to check
    check_weak_policy(BID(policy, WeakPolicy(policy, None)), "push")  # params given directly
    with pytest.raises(ValueError, match="same tasks in the same order"):
        check_weak_policy(BID(policy, WeakPolicy(policy, None, "multi_early")), "push")
