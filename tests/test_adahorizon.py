"""strategies/adahorizon.py and the discrete action head: the rule against a NumPy transcription and
on cases whose answer is known, a toy policy with a hand-made discrete chunk, the bins, the head's
loss, the grammar, and a tiny trained model end to end in the jitted harness."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import heads_setup
from a3_jax import models, strategies
from a3_jax.eval.rollout import rollout
from a3_jax.eval.tasks import TaskObserver
from a3_jax.models import bins
from a3_jax.strategies import AdaHorizon, Fixed, spec
from a3_jax.strategies.adahorizon import disagreement_horizon, head_disagreement
from a3_jax.train import heads
from toy_env import PointPolicy
from toy_policies import TargetPolicy


def np_adahorizon(d, threshold, replan_threshold, min_horizon, max_horizon):
    """The rule written out: a step inside the minimum above replan_threshold commits the steps
    before it (at least one); otherwise the first step from the minimum on above threshold ends
    the prefix (H if none); then the clamp. Non-finite exceeds everything."""
    h = len(d)
    exceeds = lambda x, limit: not (np.isfinite(x) and x <= limit)  # noqa: E731
    for j in range(min(min_horizon, h)):
        if exceeds(d[j], replan_threshold):
            return min(max(1, j), max_horizon)
    for j in range(min_horizon, h):
        if exceeds(d[j], threshold):
            return min(j, max_horizon)
    return min(h, max_horizon)


def rule(d, threshold=0.5, replan_threshold=1.0, min_horizon=2, max_horizon=None):
    d = jnp.asarray(d, jnp.float32)
    horizon, replanned = disagreement_horizon(d, threshold, replan_threshold, min_horizon, max_horizon or d.shape[0])
    return int(horizon), bool(replanned)


def test_constructed_disagreements_commit_their_known_horizon():
    assert rule([0.1, 0.1, 0.1, 0.1, 0.1, 0.1]) == (6, False)      # agreement throughout
    assert rule([0.1, 0.1, 0.2, 0.6, 0.1, 0.1]) == (3, False)      # step 3 exceeds τ = 0.5
    assert rule([0.9, 0.9, 0.2, 0.2, 0.2, 0.2]) == (6, False)      # inside the minimum only the larger one counts
    assert rule([0.1, 1.5, 0.2, 0.2, 0.2, 0.2]) == (1, True)       # step 1 exceeds 1.0: replan after one action
    assert rule([1.5, 0.1, 0.2, 0.2, 0.2, 0.2]) == (1, True)       # step 0 does: still one action
    assert rule([0.1, 0.1, 0.5, 0.5, 0.5, 0.5]) == (6, False)      # equal to τ does not exceed it
    assert rule([0.1, 0.1, 0.1, 0.1, 0.1, 0.1], max_horizon=4) == (4, False)
    assert rule([0.1, 0.1, 0.1, 0.9, 0.1, 0.1], min_horizon=4) == (6, False)
    assert rule([0.1, 0.1, np.nan, 0.1, 0.1, 0.1]) == (2, False)   # non-finite exceeds
    assert rule([0.1, np.nan, 0.1, 0.1, 0.1, 0.1]) == (1, True)
    assert rule([0.7]) == (1, False)                               # H = 1, min_horizon 1 … the clamp
    np.testing.assert_allclose(head_disagreement(jnp.array([[1.0, 2.0, 1.0], [0.0, 0.0, -1.0]]),
                                                 jnp.array([[0.0, 0.0, -1.0], [1.0, -3.0, 1.0]]), 1), [1.5, 2.0])


@pytest.mark.parametrize("seed", range(8))
def test_rule_matches_numpy_on_random_inputs(seed):
    rng = np.random.default_rng(seed)
    h = int(rng.integers(1, 12))
    d = rng.exponential(0.5, size=h).astype(np.float32)
    low, high = int(rng.integers(1, h + 1)), int(rng.integers(1, h + 1))
    threshold = float(rng.uniform(0, 1))
    replan = threshold + float(rng.uniform(0, 1))
    got = jax.jit(lambda d: disagreement_horizon(d, threshold, replan, low, high)[0])(d)
    assert int(got) == np_adahorizon(d, threshold, replan, low, high)


@dataclasses.dataclass(frozen=True)
class OffsetDiscrete(TargetPolicy):
    """`TargetPolicy` (every chunk is the target) whose discrete head reads the target plus
    `offset_j` in every dimension: d_j = offset_j."""

    offset: tuple = (0.0,) * 8

    def discrete_actions(self, params, obs):
        return self.encode(params, obs) + jnp.asarray(self.offset)[:, None]


def test_plan_on_a_toy_policy_with_known_disagreement():
    obs, key = jnp.arange(4.0), jax.random.key(0)
    for offset, want, replanned in (((0.1,) * 6, 6, False), ((0.1, 0.1, 0.1, 0.7, 0.1, 0.1), 3, False),
                                    ((0.1, 2.0, 0.1, 0.1, 0.1, 0.1), 1, True)):
        policy = OffsetDiscrete(horizon=6, offset=offset)
        strategy = AdaHorizon(policy, num_steps=4)
        commitment, state = jax.jit(strategy.plan)(None, obs, key, strategy.init())
        assert int(commitment.horizon) == want and bool(commitment.info.replanned) == replanned
        np.testing.assert_allclose(commitment.info.disagreement, offset, atol=1e-5)
        np.testing.assert_array_equal(commitment.mask, np.arange(6) < want)
        assert int(commitment.info.nfe) == 5 and state == ()
    fixed = jax.jit(Fixed(policy, 2, num_steps=4).plan)(None, obs, key, Fixed(policy, 2).init())[0]
    np.testing.assert_array_equal(commitment.actions, fixed.actions)  # the flow chunk is Fixed's


def test_bins_and_the_cross_entropy():
    centers = np.asarray(bins.bin_centers(4, 2.0))
    np.testing.assert_allclose(centers, [-1.5, -0.5, 0.5, 1.5])
    np.testing.assert_array_equal(bins.bin_index(jnp.array([-9.0, -1.0, -0.999, 0.0, 1.99, 5.0]), 4, 2.0),
                                  [0, 1, 1, 2, 3, 3])
    np.testing.assert_array_equal(bins.decode(jnp.array([[0.0, 3.0, 3.0, 1.0]]), 2.0), [-0.5])  # ties: lower
    rng = np.random.default_rng(0)
    logits = rng.normal(size=(2, 3, 2, 4)).astype(np.float32)
    actions = rng.uniform(-2.5, 2.5, size=(2, 3, 2)).astype(np.float32)
    mask = np.ones((2, 3, 1), np.float32)
    mask[1, 2] = 0
    target = np.clip(np.floor((actions + 2.0) / 1.0), 0, 3).astype(int)
    log_p = logits - np.log(np.exp(logits).sum(-1, keepdims=True))
    nll = -np.take_along_axis(log_p, target[..., None], -1)[..., 0]
    want = (nll * mask).sum() / np.broadcast_to(mask, nll.shape).sum()
    assert float(heads.discrete_loss(logits, actions, mask, 2.0)) == pytest.approx(want, rel=1e-5)


def test_the_head_and_its_config_option():
    config = models.ModelConfig(horizon=6, action_dim=3, obs_dim=4, num_tasks=1, width=16, depth=1,
                                heads=2, mlp_ratio=1, prefix_tokens=1, action_bins=8, action_bin_range=2.0)
    policy, params = models.make_policy(config), models.init_params(config, jax.random.key(0))
    obs = models.make_obs(jnp.ones(4))
    logits, decoded = jax.jit(lambda o: (policy.module.apply(params.variables, o, method="discrete_logits"),
                                         policy.discrete_actions(params, o)))(obs)
    assert logits.shape == (6, 3, 8)
    np.testing.assert_array_equal(decoded, bins.decode(logits, 2.0))
    assert models.ModelConfig.from_dict(config.to_dict()) == config
    assert {"action_bins", "action_bin_range"} <= set(config.to_dict())
    assert not {"action_bins", "action_bin_range"} & set(models.preset("small").to_dict())
    assert not hasattr(models.make_policy(dataclasses.replace(config, action_bins=0)), "discrete_actions")
    for field, bad, message in (("action_bins", 1, "action_bins must be 0"), ("action_bins", -3, "action_bins must be 0"),
                                ("action_bin_range", 0.0, "action_bin_range must be a number > 0")):
        with pytest.raises(ValueError, match=message):
            models.preset("small", **{field: bad})


FORMS = {
    "adahorizon": {},
    "adahorizon:threshold=0.25:replan_threshold=2": {"threshold": 0.25, "replan_threshold": 2.0},
    "adahorizon:min_horizon=3:max_horizon=5": {"min_horizon": 3, "max_horizon": 5},
    "adahorizon:gripper_dims=0:num_steps=5": {"gripper_dims": 0, "num_steps": 5},
}


@pytest.mark.parametrize("text", FORMS)
def test_names_round_trip(text):
    policy = OffsetDiscrete(horizon=6)
    value = strategies.parse(text, policy)
    assert value == AdaHorizon(policy, **FORMS[text]) and value.name == text and value.kind == "adahorizon"
    assert strategies.parse(spec.name(value), policy) == value
    assert strategies.describe(text) == {"kind": "adahorizon", **value.params}


def test_bad_names_and_policies_are_rejected():
    policy = OffsetDiscrete(horizon=6)
    for text, message in (("adahorizon:threshold=2", "0 ≤ threshold ≤ replan_threshold"),
                          ("adahorizon:threshold=-1", "0 ≤ threshold ≤ replan_threshold"),
                          ("adahorizon:replan_threshold=inf", "thresholds must be finite"),
                          ("adahorizon:k=1", "FIELD one of threshold, replan_threshold"),
                          ("adahorizon:min_horizon=7", "min_horizon must be an int in 1…6"),
                          ("adahorizon:max_horizon=9", "max_horizon must be an int in 2…6"),
                          ("adahorizon:max_horizon=1", "max_horizon must be an int in 2…6"),
                          ("adahorizon:gripper_dims=4", "gripper_dims must be an int in 0…3"),
                          ("adahorizon:num_steps=0", "needs num_steps ≥ 1")):
        with pytest.raises(ValueError, match=message):
            strategies.parse(text, policy)
    with pytest.raises(ValueError, match="discrete action head"):
        strategies.parse("adahorizon", PointPolicy(horizon=5))
    with pytest.raises(ValueError, match="replan_threshold .* must be ≥ threshold"):
        AdaHorizon(policy, threshold=1.0, replan_threshold=0.5)


def test_an_untrained_model_runs_in_the_jitted_harness():
    policy, params = heads_setup.untrained()
    strategy = strategies.parse("adahorizon:num_steps=2", policy)
    stats = rollout(heads_setup.ENV, strategy, params, jax.random.key(4), 2, observe=TaskObserver(0)).stats
    np.testing.assert_array_equal(stats.nfe, 3 * stats.decisions)
    assert np.all((stats.horizon_sum >= stats.decisions) & (stats.horizon_sum <= 6 * stats.decisions))


@pytest.mark.slow
def test_a_tiny_trained_model_runs_in_the_jitted_harness():
    policy, params, metrics = heads_setup.trained()
    strategy = strategies.parse("adahorizon:threshold=0.3:replan_threshold=0.6:num_steps=3", policy)
    run = rollout(heads_setup.ENV, strategy, params, jax.random.key(4), 3, observe=TaskObserver(0))
    stats = run.stats
    assert np.all(stats.decisions >= 2)
    np.testing.assert_array_equal(stats.nfe, 4 * stats.decisions)
    assert np.all((stats.horizon_sum >= stats.decisions) & (stats.horizon_sum <= 6 * stats.decisions))
    obs = models.make_obs(heads_setup.ENV.reset(jax.random.key(0)).obs)
    commitment, _ = jax.jit(strategy.plan)(params, obs, jax.random.key(1), ())
    d = np.asarray(commitment.info.disagreement)
    assert np.all(np.isfinite(d)) and int(commitment.horizon) == np_adahorizon(d, 0.3, 0.6, 2, 6)
