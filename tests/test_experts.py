"""Tests of the scripted experts: success rates, action validity, multimodality, noise."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import envs
from a3_jax.envs import base, controllers, experts, perturb, qpos
from a3_jax.envs.reach import Reach

NOMINAL = envs.nominal_names()
# the batched runs of most dynamic variants are slow (see test_envs.py); pick_place_dynamic is fast
DYNAMIC = [n if n == "pick_place_dynamic" else pytest.param(n, marks=pytest.mark.slow)
           for n in envs.names() if envs.make(n).dynamic]
RUN = list(NOMINAL) + DYNAMIC


def _distinct(keys, result):
    n = len(np.unique(keys, axis=0))
    return jax.tree_util.tree_map(lambda x: x[:n], result)


@pytest.mark.parametrize("name", NOMINAL)
def test_expert_succeeds_on_nominal_task(name, expert_rollout):
    _, keys, result = expert_rollout(name)
    result = _distinct(keys, result)
    assert result.success.shape == (64,)
    assert result.success.mean() >= 0.95, f"{name}: expert success {result.success.mean():.3f} < 0.95"


@pytest.mark.parametrize("name", DYNAMIC)
def test_expert_copes_with_dynamic_variant(name, expert_rollout):
    _, keys, result = expert_rollout(name)
    result = _distinct(keys, result)
    assert result.success.mean() >= 0.85, f"{name}: expert success {result.success.mean():.3f}"
    # it recovered from the displacement: successful episodes include displaced ones
    assert np.sum(result.success & result.final.info["disturbed"]) >= 0.5 * len(result.success)


@pytest.mark.parametrize("name", RUN)
def test_expert_actions_are_valid(name, expert_rollout):
    env, _, result = expert_rollout(name)
    actions = result.actions[result.valid]
    assert actions.dtype == np.float32 and actions.shape[1] == env.action_dim
    assert np.all(np.isfinite(actions)) and np.all(np.abs(actions) <= 1.0)
    assert set(np.unique(actions[:, -1])) <= {-1.0, 1.0}  # the gripper command is binary
    assert not result.final.info["nonfinite_action"].any()


def test_episode_modes_cover_every_choice():
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(0), i))(jnp.arange(512))
    dummy = jax.vmap(lambda k: base.State(None, None, None, None, None, {"episode_key": k}, {}))(keys)
    modes = jax.jit(jax.vmap(controllers.episode_mode))(dummy)
    for field in ("arc", "grasp_turn", "side"):
        values, counts = np.unique(np.asarray(getattr(modes, field)), return_counts=True)
        assert list(values) == [-1.0, 0.0, 1.0] and counts.min() > 100, field
    assert set(np.unique(np.asarray(modes.transit))) == {np.float32(0.09), np.float32(0.14)}
    speed = np.asarray(modes.speed)
    assert 0.55 <= speed.min() and speed.max() <= 1.0 and speed.std() > 0.1
    # the mode is a function of the episode key only
    again = jax.jit(jax.vmap(controllers.episode_mode))(dummy)
    np.testing.assert_array_equal(np.asarray(again.speed), speed)


@pytest.mark.parametrize("name", ["pick_place", "stack", "peg_insert"])
def test_demonstrations_are_multimodal(name, expert_rollout):
    """Across episodes the expert grasps at different yaws relative to the object (0, +-90 degrees)."""
    _, keys, result = expert_rollout(name)
    result = _distinct(keys, result)
    obs = result.obs
    first_closed = np.argmax(result.actions[:, :, -1] > 0, axis=1)
    idx = np.arange(obs.shape[0])
    at_grasp = obs[idx, first_closed]
    hand_yaw = np.arctan2(at_grasp[:, 4], at_grasp[:, 3])
    obj_yaw = np.arctan2(at_grasp[:, 10], at_grasp[:, 9])  # object x axis (rot6 [9:12] is column 0)
    turn = np.round(np.angle(np.exp(1j * (hand_yaw - obj_yaw))) / (np.pi / 2))
    assert set(np.unique(turn)) == {-1.0, 0.0, 1.0}


@pytest.fixture(scope="module")
def reach():
    env = envs.make("reach")
    return env, jax.jit(env.reset), jax.jit(env.step), jax.jit(experts.make(env))


def test_modes_change_the_path_not_the_outcome(reach):
    env, reset, step, expert = reach
    start = reset(jax.random.PRNGKey(11))
    paths, modes = [], []
    for seed in range(12):  # the same start, different episode keys
        state = start.replace(info={**start.info, "episode_key": jax.random.PRNGKey(100 + seed)})
        path = []
        for t in range(env.episode_length):
            state = step(state, expert(state, jax.random.PRNGKey(t)))
            path.append(np.asarray(qpos.hand_pos(state.data)))
        assert bool(state.success)
        paths.append(np.array(path[:8]))
        modes.append(float(controllers.episode_mode(state).arc))
    assert len(set(modes)) == 3
    spread = np.ptp(np.stack(paths)[:, 4], axis=0)  # where the paths are after 5 steps
    assert spread.max() > 0.02


def test_expert_reads_the_physics_not_the_observation(reach):
    env, reset, _, expert = reach
    state = reset(jax.random.PRNGKey(12))
    garbled = state.replace(obs=jnp.full_like(state.obs, 123.0))
    np.testing.assert_array_equal(expert(state, jax.random.PRNGKey(0)), expert(garbled, jax.random.PRNGKey(0)))
    # so a perturbed env has the same expert
    assert experts.make(perturb.wrap(env, "noise:0.1")) == experts.make(env)


def test_expert_noise(reach):
    env, reset, _, expert = reach
    state = reset(jax.random.PRNGKey(13))
    noisy = jax.jit(experts.make(env, noise=0.3))
    a = np.asarray(noisy(state, jax.random.PRNGKey(1)))
    b = np.asarray(noisy(state, jax.random.PRNGKey(2)))
    clean = np.asarray(expert(state, jax.random.PRNGKey(1)))
    assert not np.allclose(a[:-1], b[:-1]) and np.all(np.abs(a) <= 1)
    assert a[-1] == b[-1] == clean[-1]  # the gripper command is not noised
    np.testing.assert_array_equal(clean, np.asarray(expert(state, jax.random.PRNGKey(2))))
    with pytest.raises(ValueError, match="noise"):
        experts.make(env, noise=-1.0)


def test_task_without_expert_is_rejected():
    @dataclasses.dataclass(frozen=True)
    class Juggle(Reach):
        TASK = "juggle"
        expert_action = base.ManipulationEnv.expert_action

    with pytest.raises(ValueError, match="no expert for env 'juggle': Juggle defines no expert_action"):
        experts.make(Juggle())
