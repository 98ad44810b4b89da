"""Tests of a3_jax.envs.perturb: the wrappers change what the policy sees and nothing else."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import envs
from a3_jax.envs import perturb
from a3_jax.envs.base import State

OBS_DIM = 10


@dataclasses.dataclass(frozen=True)
class Counter:
    """A tiny env with the MJX envs' interface: obs_t = (t + 1) * (1, 2, ..., OBS_DIM); done at t = 6."""

    name: str = "counter"
    obs_dim: int = OBS_DIM
    action_dim: int = 2
    episode_length: int = 6

    @property
    def unwrapped(self):
        return self

    def _state(self, t, info):
        obs = (t + 1.0) * jnp.arange(1, OBS_DIM + 1, dtype=jnp.float32)
        done = t >= self.episode_length
        return State(
            data={"t": t}, obs=obs, reward=jnp.zeros(()), done=done, success=done,
            info={**info, "step": t}, metrics={},
        )

    def reset(self, key):
        return self._state(jnp.zeros((), jnp.int32), {"episode_key": key})

    def step(self, state, action):  # like every env, carries unknown info entries through
        new = self._state(state.info["step"] + 1, state.info)
        return jax.tree_util.tree_map(lambda o, n: jnp.where(state.done, o, n), state, new)


def _run(env, key=0, steps=8):
    reset, step = jax.jit(env.reset), jax.jit(env.step)
    state = reset(jax.random.PRNGKey(key))
    states = [state]
    for _ in range(steps):
        state = step(state, jnp.zeros(2))
        states.append(state)
    return states


def clean(t):
    return (t + 1.0) * np.arange(1, OBS_DIM + 1)


def test_noise_is_fresh_gaussian_of_the_given_scale():
    states = _run(perturb.Noise(Counter(), scale=0.5), steps=5)
    deltas = np.stack([np.asarray(s.obs) - clean(int(s.info["step"])) for s in states])
    assert abs(deltas.mean()) < 0.2 and 0.35 < deltas.std() < 0.65
    assert not np.allclose(deltas[1], deltas[2])  # redrawn every step
    np.testing.assert_array_equal(states[3].info["clean_obs"], clean(3))
    assert np.all(np.asarray(_run(perturb.Noise(Counter(), scale=0.0))[4].obs) == clean(4))


@pytest.mark.parametrize("per_step", [False, True])
def test_mask_zeroes_the_given_fraction(per_step):
    env = perturb.Mask(Counter(), fraction=0.3, per_step=per_step)
    states = _run(env, steps=5)
    masks = []
    for s in states:
        kept = np.asarray(s.info["obs_mask"])
        assert kept.sum() == OBS_DIM - 3
        np.testing.assert_array_equal(np.asarray(s.obs), np.where(kept, clean(int(s.info["step"])), 0.0))
        masks.append(tuple(kept))
    assert (len(set(masks)) > 1) == per_step  # fixed per episode unless per_step
    other = _run(env, key=1, steps=0)[0]
    assert tuple(np.asarray(other.info["obs_mask"])) != masks[0] or per_step


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_stale_shows_the_observation_from_k_steps_ago(delay):
    states = _run(perturb.Stale(Counter(), delay=delay), steps=5)
    for s in states:
        t = int(s.info["step"])
        np.testing.assert_array_equal(np.asarray(s.obs), clean(max(t - delay, 0)))
    assert states[0].info["stale_buffer"].shape == (delay + 1, OBS_DIM)


def test_wrappers_compose_inner_first():
    env = perturb.wrap(Counter(), "mask:0.5+stale:2")
    assert isinstance(env, perturb.Stale) and isinstance(env.env, perturb.Mask)
    for s in _run(env, steps=4):
        t = int(s.info["step"])
        kept = np.asarray(s.info["obs_mask"])
        np.testing.assert_array_equal(np.asarray(s.obs), np.where(kept, clean(max(t - 2, 0)), 0.0))
        np.testing.assert_array_equal(np.asarray(s.info["clean_obs"]), clean(t))


def test_wrapped_env_is_absorbing_after_done():
    states = _run(perturb.wrap(Counter(), "noise:0.3+stale:1"), steps=9)
    done_at = next(i for i, s in enumerate(states) if bool(s.done))
    for s in states[done_at + 1 :]:
        for a, b in zip(jax.tree_util.tree_leaves(s), jax.tree_util.tree_leaves(states[done_at])):
            np.testing.assert_array_equal(a, b)


def test_same_key_same_perturbation():
    env = perturb.wrap(Counter(), "noise:0.2+mask:0.4:step")
    a, b = _run(env, key=3), _run(env, key=3)
    c = _run(env, key=4)
    np.testing.assert_array_equal(a[-1].obs, b[-1].obs)
    assert not np.array_equal(a[-1].obs, c[-1].obs)


def test_wrapper_forwards_the_interface_and_is_hashable():
    inner = envs.make("pick_place")
    env = perturb.wrap(inner, "noise:0.01+mask:0.2+stale:2")
    for attr in ("name", "obs_dim", "action_dim", "action_scale", "episode_length", "gripper_dims", "control_dt"):
        assert getattr(env, attr) == getattr(inner, attr)
    assert env.unwrapped is inner
    assert hash(env) == hash(perturb.wrap(inner, "noise:0.01+mask:0.2+stale:2"))
    assert env != perturb.wrap(inner, "noise:0.02+mask:0.2+stale:2")
    assert perturb.wrap(inner, "noise:0.01") == perturb.Noise(inner, 0.01)  # positional parameters
    assert perturb.wrap(inner, "mask:0.3:step") == perturb.Mask(inner, 0.3, True)
    with pytest.raises(AttributeError):
        env.no_such_attribute


def test_nesting_the_same_kind_is_rejected():
    env = perturb.Noise(perturb.Noise(Counter(), scale=0.1), scale=0.1)
    with pytest.raises(ValueError, match="nest at most one wrapper of each kind"):
        env.reset(jax.random.PRNGKey(0))


@pytest.mark.parametrize("spec", ["noise", "noise:x", "mask:1.5", "mask:0.2:episode", "stale:-1", "stale:1.5", "blur:3"])
def test_bad_specs_are_rejected_with_the_valid_forms(spec):
    with pytest.raises(ValueError, match=r"(?s)valid forms.*noise:SCALE.*stale:K"):
        perturb.parse(spec)


def test_spec_none_is_identity():
    inner = Counter()
    assert perturb.wrap(inner, "none") is inner and perturb.wrap(inner, "") is inner


def test_perturbation_changes_only_the_observation_of_an_mjx_env():
    env = envs.make("reach")
    wrapped = perturb.wrap(env, "noise:0.01+mask:0.3+stale:2")
    key = jax.random.PRNGKey(21)
    plain, pert = jax.jit(env.reset)(key), jax.jit(wrapped.reset)(key)
    step_plain, step_pert = jax.jit(env.step), jax.jit(wrapped.step)
    actions = jax.random.uniform(jax.random.PRNGKey(0), (6, 4), minval=-1, maxval=1)
    for action in actions:
        plain, pert = step_plain(plain, action), step_pert(pert, action)
        for a, b in zip(jax.tree_util.tree_leaves(plain.data), jax.tree_util.tree_leaves(pert.data)):
            np.testing.assert_array_equal(a, b)
        for k in plain.info:
            np.testing.assert_array_equal(plain.info[k], pert.info[k])
        np.testing.assert_array_equal(plain.reward, pert.reward)
        np.testing.assert_array_equal(plain.success, pert.success)
        np.testing.assert_array_equal(pert.info["clean_obs"], plain.obs)
        assert not np.array_equal(pert.obs, plain.obs)
