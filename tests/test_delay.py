"""eval/delay.py, frozen.py, strategies/rtc.py: inference delay in both harnesses, on toy policies
whose chunks are known."""

import dataclasses

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import A3Config, commit, strategies
from a3_jax.eval import delay as delays
from a3_jax.eval.host import JaxVectorEnv, run_host
from a3_jax.eval.rollout import decision_key, reset_key, rollout
from a3_jax.frozen import Frozen
from a3_jax.policy import Normalization
from toy_env import PointPolicy, PointReach, PointState
from toy_policies import CoupledTargetPolicy, TargetPolicy
import benchmark_scripts

T = 20
SMALL = A3Config(num_samples=4, num_steps=4, verify_steps=2)


@dataclasses.dataclass(frozen=True)
class Clock(PointReach):
    """Observation `[t, 0, 0, 0]`, t the control steps done; never succeeds. Its phase is the
    executed action's first entry, so the trace shows which action ran at every step."""

    def reset(self, key):
        return self._at(jnp.int32(0), jnp.int32(0))

    def _at(self, t, executed):
        obs = jnp.zeros((4,)).at[0].set(t.astype(jnp.float32))
        return PointState(t, obs, jnp.float32(0), t >= self.episode_length, jnp.bool_(False),
                          {"phase": executed}, {})

    def step(self, state, action):
        return self._at(state.data + 1, jnp.round(action[0]).astype(jnp.int32))


@dataclasses.dataclass(frozen=True)
class ClockPolicy:
    """Chunk position j is `[100·t + j, 0, 1]`, t the observation's step count: an executed action
    tells which observation its decision saw and which chunk position it is. Deterministic."""

    horizon: int = 8
    action_dim: int = 3

    def encode(self, params, obs):
        ids = 100 * obs[0] + jnp.arange(self.horizon, dtype=jnp.float32)
        return jnp.stack([ids, jnp.zeros(self.horizon), jnp.ones(self.horizon)], axis=1)

    def velocity(self, params, ctx, x_t, t):
        return (x_t - ctx) / t


def test_window_and_frozen_actions():
    for xp in (np, jnp):
        start, end = delays.window(xp.array([1, 3, 7, 8, 1]), xp.array([True, True, True, True, False]),
                                   2, 8, xp)
        np.testing.assert_array_equal(start, [2, 2, 2, 2, 0])
        np.testing.assert_array_equal(end, [4, 4, 7, 8, 2])  # ≥ 2d after a previous decision, ≥ d first
        chunks = xp.arange(2 * 5 * 1).reshape(2, 5, 1)
        np.testing.assert_array_equal(delays.frozen_actions(chunks, xp.array([4, 0]), 2, xp)[..., 0],
                                      [[2, 3], [5, 5]])  # nothing queued: position 0


def test_overlap_aligns_the_queued_chunk_to_the_next_observation():
    """The next decision observes queue position s = length − d: its position i is the queued
    chunk's s + i, for the H − s positions the chunk covers; zeros after."""
    for xp in (np, jnp):
        chunks = xp.arange(2 * 8, dtype=xp.float32).reshape(2, 8, 1)
        aligned, end = delays.overlap(chunks, xp.array([4, 6]), 2, xp)
        np.testing.assert_array_equal(end, [6, 4])
        np.testing.assert_array_equal(aligned[0, :, 0], [2, 3, 4, 5, 6, 7, 0, 0])
        np.testing.assert_array_equal(aligned[1, :, 0], [12, 13, 14, 15, 0, 0, 0, 0])
        frozen = delays.frozen_actions(chunks, xp.array([4, 6]), 2, xp)
        np.testing.assert_array_equal(aligned[:, :2], frozen)  # the first d are the frozen actions


def rtc_eq5(d: int, horizon: int, s: int, schedule: str) -> np.ndarray:
    """RTC's soft mask (Black et al. 2025, Eq. 5), transcribed: W_i = 1 for i < d,
    c_i (e^{c_i} − 1)/(e − 1) for d ≤ i < H − s with c_i = (H − s − i)/(H − s − d + 1), 0 after."""
    out = np.zeros(horizon)
    for i in range(horizon):
        if i < d:
            out[i] = 1.0
        elif i < horizon - s:
            c = (horizon - s - i) / (horizon - s - d + 1)
            out[i] = {"exp": c * (np.exp(c) - 1) / (np.e - 1), "linear": c, "none": 0.0}[schedule]
    return out


def test_soft_mask_weights_are_rtc_eq5():
    from a3_jax.frozen import weights

    for h, d in ((8, 1), (8, 2), (10, 3), (5, 2)):
        for s in range(d, h - d + 1):
            for schedule in ("exp", "linear", "none"):
                np.testing.assert_allclose(weights(d, jnp.int32(h - s), h, schedule), rtc_eq5(d, h, s, schedule),
                                           rtol=1e-6, atol=1e-7, err_msg=f"H={h} d={d} s={s} {schedule}")
    with pytest.raises(ValueError, match="overlap schedule"):
        weights(2, 6, 8, "cosine")


def test_rtc_soft_mask_pulls_toward_the_previous_chunk_by_its_weights():
    """A policy whose velocity is 0 leaves each position at its noise, so guidance alone moves it:
    x ← x + (1/N)·c(t)·W_i·(y_i − x) per step (y the previous chunk, `flow.guided_inpaint`), a
    closed form per position. RTC's exp mask pulls the overlap toward the previous chunk by exactly
    that; `overlap=none` (hard masking) and positions past the overlap are left at the noise."""
    from a3_jax import flow

    h, a, d, end, key = 8, 2, 2, 6, jax.random.key(4)
    policy = TargetPolicy(horizon=h, action_dim=a, scatter_from=0)  # velocity 0 everywhere
    frozen = Frozen(jnp.full((d, a), 3.0), jnp.bool_(True), jnp.full((h, a), 3.0).at[end:].set(0.0),
                    jnp.int32(end))
    eps = np.asarray(jax.random.normal(key, (1, h, a))[0])
    c = np.asarray(flow.guidance_weight(flow.euler_times(10), 5.0))
    for schedule in ("exp", "linear", "none"):
        out, _ = strategies.RTC(policy, 4, overlap=schedule).plan_delayed(None, jnp.zeros(a), key, (), frozen)
        w = rtc_eq5(d, h, h - end, schedule)
        expected = 3.0 + (eps - 3.0) * np.prod(1 - 0.1 * c[None, :] * w[:, None], axis=1)[:, None]
        expected[end:] = eps[end:]  # weight 0: the noise
        expected[:d] = 3.0  # the frozen actions, held exactly
        np.testing.assert_allclose(out.actions, expected, rtol=1e-5, atol=1e-5, err_msg=schedule)
    soft, _ = strategies.RTC(policy, 4).plan_delayed(None, jnp.zeros(a), key, (), frozen)
    hard, _ = strategies.RTC(policy, 4, overlap="none").plan_delayed(None, jnp.zeros(a), key, (), frozen)
    assert np.all(np.abs(np.asarray(soft.actions[d:end]) - 3) < np.abs(np.asarray(hard.actions[d:end]) - 3))


def test_bad_delays_and_strategies_without_plan_delayed_are_refused():
    policy = PointPolicy(horizon=6)
    assert delays.check(strategies.TemporalEnsemble(policy), 0) == 0  # no delay: every strategy
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="delay must be an int"):
            delays.check(strategies.Fixed(policy, 2), bad)
    with pytest.raises(ValueError, match="2·delay = 8"):
        delays.check(strategies.Fixed(policy, 2), 4)
    with pytest.raises(ValueError, match="cannot run under inference delay"):
        delays.check(strategies.TemporalEnsemble(policy), 1)
    with pytest.raises(ValueError, match="cannot run under inference delay"):
        rollout(PointReach(), strategies.TemporalEnsemble(policy), None, jax.random.key(0), 2, delay=1)


@pytest.mark.parametrize("d", [1, 2, 3])
def test_decisions_see_observations_d_steps_old_and_execute_from_position_d(d):
    """Every decision but the first sees the observation of d steps before its first action, whose
    chunk position is d; the d steps before it execute the previous decision's actions; a decision
    executes max(l, 2d) − d actions (max(l, d) the first), uncommitted predictions included."""
    env, policy = Clock(episode_length=T), ClockPolicy(horizon=8)
    states, horizons = strategies.grid_states(8, 8)  # environment i: fixed:(i + 1)
    out = rollout(env, strategies.Fixed(policy, None), None, jax.random.key(0), 8, strategy_state=states,
                  trace_envs=8, delay=d)
    for i, l in enumerate(np.asarray(horizons)):
        executed, decided = np.asarray(out.trace.phase[i]), np.asarray(out.trace.horizon[i])
        seen, position = executed // 100, executed % 100
        starts = np.flatnonzero(decided)
        assert starts[0] == 0 and seen[0] == 0 and position[0] == 0 and decided[0] == max(l, d)
        for previous, t in zip(starts, starts[1:]):
            assert seen[t] == t - d and position[t] == d  # d steps old, from position d
            assert t - d >= previous  # computed once the previous decision's actions had started
            assert (seen[previous:t] == seen[previous]).all()  # meanwhile: the previous decision's
            np.testing.assert_array_equal(position[previous:t], position[previous] + np.arange(t - previous))
            assert decided[t] == max(l, 2 * d) - d
        np.testing.assert_array_equal(np.diff(starts), decided[starts][:-1])
        assert int(out.stats.decisions[i]) == len(starts)


def python_reference(env, strategy, key, num_envs, d):
    """The delay rule of `a3_jax.eval.delay` in plain Python, one environment and step at a time
    (with d = 0: the delay-free harness of before)."""
    reset_root, plan_root = jax.random.split(key)
    h, a = strategy.policy.horizon, strategy.policy.action_dim
    step = jax.jit(env.step)
    plan = jax.jit(strategy.plan)
    plan_delayed = jax.jit(strategy.plan_delayed) if d else None
    rows = []
    for env_id in range(num_envs):
        state = env.reset(reset_key(reset_root, env_id))
        chunk, end, pointer, snapshot = None, 0, 0, None
        decisions = horizon_sum = steps = 0
        success = False
        for _ in range(env.episode_length):
            if bool(state.done):
                break
            if pointer >= end:
                k = decision_key(plan_root, env_id, decisions)
                if not d:
                    out, _ = plan(None, state.obs, k, strategy.init())
                    start, end = 0, int(out.horizon)
                elif decisions == 0:
                    out, _ = plan_delayed(None, state.obs, k, strategy.init(),
                                          Frozen(jnp.zeros((d, a)), jnp.bool_(False)))
                    start, end = 0, min(h, max(int(out.horizon), d))
                else:
                    out, _ = plan_delayed(None, snapshot, k, strategy.init(),
                                          Frozen(jnp.asarray(chunk[end - d:end]), jnp.bool_(True)))
                    start, end = d, min(h, max(int(out.horizon), 2 * d))
                chunk, pointer = np.asarray(out.actions), start
                decisions += 1
                horizon_sum += end - start
            if d and end - pointer == d:
                snapshot = state.obs
            state = step(state, jnp.asarray(chunk[pointer]))
            pointer += 1
            steps += 1
            success = success or bool(state.success)
        rows.append((success, steps, decisions, horizon_sum))
    return np.array(rows)


def test_harness_under_delay_equals_the_python_reference():
    env, key = PointReach(episode_length=T), jax.random.key(2)
    policy = PointPolicy(horizon=5, scatter_from=2)
    for strategy in (strategies.Fixed(policy, 3), strategies.A3(policy, SMALL)):
        out = rollout(env, strategy, None, key, 4, capacity=3, delay=2)
        got = np.stack([out.stats.success, out.stats.steps, out.stats.decisions, out.stats.horizon_sum], 1)
        np.testing.assert_array_equal(got, python_reference(env, strategy, key, 4, 2))


# The stats of these runs by the code before inference delay existed (main at dfa53fd), which
# traced the very same jaxpr at d = 0 (compared once, by hand): delay=0 must reproduce them.
BEFORE_DELAY = {
    "fixed": {"steps": [5, 20, 5, 5, 7, 10], "decisions": [2, 7, 2, 2, 3, 4],
              "horizon_sum": [6, 21, 6, 6, 9, 12], "nfe": [20, 70, 20, 20, 30, 40]},
    "a3": {"steps": [4, 10, 6, 4, 7, 8], "decisions": [2, 5, 3, 2, 4, 4],
           "horizon_sum": [4, 10, 7, 4, 9, 8], "nfe": [72, 180, 108, 72, 144, 144],
           "horizon_counts": [[0, 2, 0, 0, 0], [0, 5, 0, 0, 0], [0, 2, 1, 0, 0], [0, 2, 0, 0, 0],
                              [0, 3, 1, 0, 0], [0, 4, 0, 0, 0]]},
}


def test_delay_zero_reproduces_the_runs_before_delay_existed():
    env, key = PointReach(episode_length=T), jax.random.key(2)
    policy = PointPolicy(horizon=5, scatter_from=2)
    for strategy in (strategies.Fixed(policy, 3), strategies.A3(policy, SMALL)):
        runs = [rollout(env, strategy, None, key, 6, capacity=4, delay=0).stats]
        if strategy.kind == "fixed":
            runs.append(run_host(JaxVectorEnv(env, key, 6), strategy, None, key, T, delay=0).stats)
        for stats in runs:
            assert np.asarray(stats.success).all() and not np.asarray(stats.failure).any()
            for name, want in BEFORE_DELAY[strategy.kind].items():
                np.testing.assert_array_equal(np.asarray(getattr(stats, name)), want, err_msg=name)


@pytest.mark.parametrize("make", [
    lambda p: strategies.Fixed(p, 2), lambda p: strategies.RTC(p, 4),
    pytest.param(lambda p: strategies.A3(p, SMALL), marks=pytest.mark.slow)], ids=["fixed", "rtc", "a3"])
def test_host_runner_equals_jitted_harness_under_delay(make):
    env, key = PointReach(episode_length=T), jax.random.key(3)
    for strategy in (make(PointPolicy(horizon=6, scatter_from=3)),):
        jitted = rollout(env, strategy, None, key, 2, delay=2)
        host = run_host(JaxVectorEnv(env, key, 2), strategy, None, key, T, delay=2)
        for name, x, y in zip(jitted.stats._fields, jitted.stats, host.stats):
            np.testing.assert_array_equal(np.asarray(x), y, err_msg=f"{strategy.name}: {name}")
        assert isinstance(host.timing.wall_s, float) and host.env_steps_per_s > 0  # the run's clock survives the delay


class GymClock(gym.Env):
    """`Clock` for gymnasium: observation `[t, 0, 0, 0]`; every executed action is logged."""

    observation_space = gym.spaces.Box(-1e6, 1e6, (4,), np.float32)
    action_space = gym.spaces.Box(-1e6, 1e6, (3,), np.float32)

    def reset(self, *, seed=None, options=None):
        self.t, self.log = 0, []
        return self._obs(), {}

    def _obs(self):
        return np.array([self.t, 0, 0, 0], np.float32)

    def step(self, action):
        self.log.append(np.array(action))
        self.t += 1
        return self._obs(), 0.0, False, self.t >= T, {"is_success": False}


@dataclasses.dataclass(frozen=True)
class EchoFrozen(strategies.Fixed):
    """`Fixed` whose delayed decisions write into their actions' second entry the first frozen
    action's first entry (−1 at an episode's first decision): the executed actions show what
    `plan_delayed` was given."""

    def plan_delayed(self, params, obs, key, state, frozen):
        commitment, state = self.plan(params, obs, key, state)
        echo = jnp.where(frozen.valid, frozen.actions[0, 0], -1.0)
        return commitment._replace(actions=commitment.actions.at[:, 1].set(echo)), state


def test_frozen_actions_are_the_ones_executed_while_the_decision_is_computed():
    """Host runner, d = 2, a gymnasium environment that logs what it executes: each decision is
    given (as `Frozen`) the action executed at its observation's time, which came from the previous
    decision; the first decision is given none."""
    d = 2
    vec = gym.vector.SyncVectorEnv([GymClock])
    run_host(vec, EchoFrozen(ClockPolicy(horizon=8), 3), None, jax.random.key(0), T, delay=d)
    log = np.array(vec.envs[0].log)
    seen = (log[:, 0] // 100).astype(int)
    starts = np.flatnonzero(np.diff(seen, prepend=-1))
    assert log[0, 1] == -1
    for t in starts[1:]:
        assert seen[t] == t - d
        np.testing.assert_array_equal(log[t:t + 1, 1], log[t - d, 0])  # the action run at t − d
        assert seen[t - d] < seen[t]


def test_rtc_holds_the_frozen_prefix_and_inpaints_the_rest():
    d, key, obs = 2, jax.random.key(5), jnp.full((4,), 0.5)
    frozen = Frozen(jnp.array([[3.0, -1.0, 2.0, 0.0], [2.5, -0.5, 1.5, 0.0]]), jnp.bool_(True))
    policy = CoupledTargetPolicy(horizon=6, action_dim=4)
    free, _ = strategies.Fixed(policy, 4).plan(None, obs, key, strategies.Fixed(policy, 4).init())
    same, _ = strategies.RTC(policy, 4).plan(None, obs, key, ())
    np.testing.assert_array_equal(same.actions, free.actions)  # without delay: fixed:L, bit for bit
    for inpainting in ("hard", "guided"):
        out, _ = strategies.RTC(policy, 4, inpainting=inpainting).plan_delayed(None, obs, key, (), frozen)
        np.testing.assert_array_equal(out.actions[:d], frozen.actions)  # held exactly
        assert int(out.horizon) == 4 and int(out.info.nfe) == 10
        # the coupled policy pulls every position toward the chunk mean: the prefix moves the rest
        assert np.abs(np.asarray(out.actions[d:] - free.actions[d:])).max() > 1e-2
    nothing, _ = strategies.RTC(policy, 4, inpainting="hard").plan_delayed(
        None, obs, key, (), frozen._replace(valid=jnp.bool_(False)))
    np.testing.assert_allclose(nothing.actions, free.actions, atol=1e-6)  # first decision: none held


def test_a3_with_delay_holds_the_frozen_prefix_and_checks_past_it():
    """The frozen actions (4) are far from what the policy predicts (TargetPolicy flows onto the
    observation, 0): A³ holds them exactly, counts them accepted (l* ≥ d), and its checks judge the
    positions after them (they stop where the samples scatter)."""
    d, key = 3, jax.random.key(6)
    policy = TargetPolicy(horizon=8, action_dim=4, scatter_from=5)
    obs = jnp.zeros((4,))
    frozen = Frozen(jnp.full((d, 4), 4.0), jnp.bool_(True))
    out = commit(None, obs, key, policy=policy, config=SMALL, frozen=frozen)
    np.testing.assert_array_equal(out.actions[:d], frozen.actions)
    assert bool(out.info.v_inv[:d].all() and out.info.v_seq[:d].all())
    assert d <= int(out.horizon) <= 5  # positions ≥ 5 scatter: the checks stop there
    for inpainting in ("hard", "guided"):
        config = dataclasses.replace(SMALL, inpainting=inpainting)
        got, _ = strategies.A3(policy, config).plan_delayed(None, obs, key, (), frozen)
        np.testing.assert_array_equal(got.actions[:d], frozen.actions)
        assert int(got.horizon) >= d
    plain = commit(None, obs, key, policy=policy, config=SMALL)
    first = commit(None, obs, key, policy=policy, config=SMALL, frozen=frozen._replace(valid=jnp.bool_(False)))
    np.testing.assert_allclose(first.actions, plain.actions, atol=1e-6)  # first decision: A³ as without delay
    assert int(first.horizon) == int(plain.horizon)


def test_frozen_context_is_in_normalised_units():
    from a3_jax.frozen import context

    norm = Normalization(jnp.array([1.0, 2.0]), jnp.array([2.0, 4.0]))
    known, held = context(Frozen(jnp.array([[3.0, 6.0]]), jnp.bool_(True)), 3, norm)
    np.testing.assert_allclose(known, [[1.0, 1.0], [0, 0], [0, 0]])
    np.testing.assert_array_equal(held, [True, False, False])


def test_rtc_names_parse_and_round_trip():
    policy = PointPolicy(horizon=6)
    value = strategies.parse("rtc:4:inpainting=hard", policy)
    assert value == strategies.RTC(policy, 4, inpainting="hard") and value.name == "rtc:4:inpainting=hard"
    for text in ("rtc:4", "rtc:2:num_steps=5:max_guidance=2.5", "rtc:3:overlap=none"):
        assert strategies.spec.name(strategies.parse(text, policy)) == text
    assert strategies.parse("rtc:4", policy).overlap == "exp"  # RTC's soft mask by default
    with pytest.raises(ValueError, match="overlap must be one of"):
        strategies.parse("rtc:4:overlap=cosine", policy)
    assert strategies.describe("rtc:4") == {"kind": "rtc", "horizon": 4, "inpainting": "guided",
                                            "max_guidance": 5.0, "overlap": "exp", "num_steps": 10}
    for bad in ("rtc", "rtc:0", "rtc:7", "rtc:3:inpainting=soft", "rtc:3:max_guidance=0", "rtc:3:m=1"):
        with pytest.raises(ValueError, match="rtc"):
            strategies.parse(bad, policy)


def test_cli_refuses_bad_delays_before_anything_compiles(capsys):
    from a3_jax import cli

    assert cli.main(["eval", "--task", "reach", "--strategy", "ensemble", "--delay", "1"]) != 0
    assert "cannot run under inference delay" in capsys.readouterr().err
    assert cli.main(["eval", "--task", "reach", "--delay", "-1"]) == 2
    assert "argument --delay: must be ≥ 0" in capsys.readouterr().err


@pytest.mark.slow
def test_cli_eval_under_delay_names_and_records_it(tmp_path):
    import json

    from a3_jax import cli

    assert cli.main(["eval", "--task", "reach", "--strategy", "fixed:5,rtc:5", "--episodes", "2",
                     "--delay", "2", "--out", str(tmp_path), "--no-timing", "--no-progress"]) == 0
    payload = json.loads((tmp_path / "reach__delay-2__fixed-5+rtc-5.json").read_text())
    assert payload["meta"]["delay"] == 2 and [r["delay"] for r in payload["rows"]] == [2, 2]
    assert [r["kind"] for r in payload["rows"]] == ["fixed", "rtc"]


def _benchmark():
    return benchmark_scripts.load("delay")


def test_benchmark_table_and_plot_from_results_files(tmp_path):
    """benchmarks/delay.py's table and figure from results files of constructed rows: one file per
    (task, d), rows without `delay` read as d = 0, other strategies' rows left out."""
    from a3_jax.eval import plots, results
    from a3_jax.eval.rollout import EpisodeStats

    bench = _benchmark()
    policy = PointPolicy(horizon=6)

    def stats(wins, n=8):
        z = np.zeros(n, np.int32)
        return EpisodeStats(np.arange(n) < wins, z + 10, z + 2, z + 6, z + 20, np.zeros((n, 6), np.int32), z)

    for d, wins in ((0, (8, 8, 8)), (2, (2, 5, 7))):
        rows = [results.summarize(stats(w), strategies.parse(name, policy), task="stack",
                                  **({"delay": d} if d else {}))
                for w, name in zip(wins, bench.specs(3))]
        rows.append(results.summarize(stats(1), strategies.parse("ensemble", policy), task="stack"))
        results.write(tmp_path / f"stack_{d}.json", {"episodes": 8, "task": "stack"}, rows)
    rows, info = bench.collect(tmp_path)
    assert [(r["strategy"], r["delay"]) for r in rows] == [("fixed:3", 0), ("fixed:3", 2), ("rtc:3", 0),
                                                           ("rtc:3", 2), ("a3", 0), ("a3", 2)]
    table = bench.markdown(rows, info)
    assert "| d = 0 | d = 2 |" in table and "| stack | `a3` | 100.0 ±" in table
    assert table.count("p = ") == 2  # A³ against RTC and fixed at each d
    assert "| stack | `fixed:3` | 100.0" in table and " 25.0 ±" in table
    assert "| all tasks, pooled |" not in table  # one task
    assert plots.success_vs_delay(rows, tmp_path / "delay.png").stat().st_size > 1000
    # A second task, only at d = 2: pooled rows at d = 2 (the d both tasks have), "–" at d = 0.
    rows2 = [results.summarize(stats(w), strategies.parse(name, policy), task="push", delay=2)
             for w, name in zip((8, 8, 1), bench.specs(3))]
    results.write(tmp_path / "push_2.json", {"episodes": 8, "task": "push"}, rows2)
    table = bench.markdown(*bench.collect(tmp_path))
    line = next(l for l in table.splitlines() if l.startswith("| all tasks, pooled | `a3`"))
    # Successes of 16: A³ 7 + 1, RTC 5 + 8, fixed 2 + 8; p on the outcomes concatenated stack then push.
    a3_out, rtc_out, fixed_out = ("1" * 7 + "0", "1" + "0" * 7), ("1" * 5 + "000", "1" * 8), ("11" + "0" * 6, "1" * 8)
    assert line.startswith("| all tasks, pooled | `a3` | – | 50.0 ± ")
    assert f"p = {results.mcnemar_p(''.join(a3_out), ''.join(rtc_out)):.3f} (RTC), " \
           f"{results.mcnemar_p(''.join(a3_out), ''.join(fixed_out)):.3f} (fixed)" in line
    assert "| all tasks, pooled | `fixed:L` | – | 62.5 ± " in table


def test_benchmark_compares_several_a3_names_each_against_rtc_and_fixed(tmp_path):
    """`delay.py --a3 a3,a3:max_horizon=4`: one row per A³ name, each with its own paired p against
    the one RTC and the one fixed row at its d, and its own pooled row over the tasks."""
    from a3_jax.eval import results
    from a3_jax.eval.rollout import EpisodeStats

    bench = _benchmark()
    policy = PointPolicy(horizon=6)
    names = bench.specs(3, ("a3", "a3:max_horizon=4"))
    assert names == ["fixed:3", "rtc:3", "a3", "a3:max_horizon=4"]

    def stats(wins, n=8):
        z = np.zeros(n, np.int32)
        return EpisodeStats(np.arange(n) < wins, z + 10, z + 2, z + 6, z + 20, np.zeros((n, 6), np.int32), z)

    for task, wins in (("stack", (4, 4, 2, 8)), ("push", (4, 4, 2, 8))):
        rows = [results.summarize(stats(w), strategies.parse(name, policy), task=task, delay=2)
                for w, name in zip(wins, names)]
        results.write(tmp_path / f"{task}.json", {"episodes": 8, "task": task}, rows)
    table = bench.markdown(*bench.collect(tmp_path))
    capped = next(l for l in table.splitlines() if l.startswith("| stack | `a3:max_horizon=4`"))
    plain = next(l for l in table.splitlines() if l.startswith("| stack | `a3` |"))
    assert "| 100.0 ±" in capped and "| 25.0 ±" in plain
    # 8 of 8 against 4 of 8 (RTC and fixed alike): the four discordant episodes all go one way.
    p = results.mcnemar_p("1" * 8, "1" * 4 + "0" * 4)
    assert capped.endswith(f"p = {p:.3f} (RTC), {p:.3f} (fixed) |")
    pooled = [l for l in table.splitlines() if l.startswith("| all tasks, pooled |")]
    assert [l.split("|")[2].strip() for l in pooled] == ["`fixed:L`", "`rtc:L`", "`a3`", "`a3:max_horizon=4`"]
    assert f"p = {results.mcnemar_p('1' * 16, ('1' * 4 + '0' * 4) * 2):.3f} (RTC)" in pooled[3]
