"""a3_jax.metaworld: MT10 names, goals, the worker-process vector env and its determinism, demos.

Needs the metaworld extra (its own virtual environment, docs/metaworld.md); skipped without it.
Each test starts worker processes (a few seconds each on a busy CPU) and runs a few steps of real
tasks.
"""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

metaworld = pytest.importorskip("metaworld")

from a3_jax import data  # noqa: E402
from a3_jax import metaworld as mw  # noqa: E402

pytestmark = pytest.mark.metaworld


def direct_reset(name: str, seed: int, episode_id: int):
    """Episode `episode_id`'s env and initial obs built in this process, MetaWorld's own way."""
    set_seed, index = mw.goal(seed, episode_id)
    env = metaworld.ALL_V3_ENVIRONMENTS[name]()
    env.set_task(metaworld.MT1(name, seed=set_seed).train_tasks[index])
    return env, env.reset()[0]


def test_mt10_is_metaworlds():
    from metaworld.env_dict import MT10_V3

    assert mw.MT10 == tuple(MT10_V3)
    assert mw.expand("mt10") == mw.MT10 and mw.expand("metaworld/push-v3") == ("push-v3",)
    assert mw.qualified("push-v3") == "metaworld/push-v3" == mw.qualified("metaworld/push-v3")
    with pytest.raises(ValueError, match="metaworld/<name>"):
        mw.expand("push-v3")


def test_goal_sets_are_metaworlds_then_fresh_seeds():
    assert mw.goal(7, 0) == (7, 0) and mw.goal(7, 49) == (7, 49)
    set_1, index = mw.goal(7, 50)
    assert index == 0 and set_1 not in (7, mw.goal(8, 50)[0], mw.goal(7, 100)[0])
    assert mw.goal(7, 123) == mw.goal(7, 123)
    with pytest.raises(ValueError):
        mw.goal(-1, 0)


def rollout(env, actions, active=None):
    """Observations (T, N, 39) under actions (T, N, 4) from the current state."""
    return np.stack([env.step(a, active=active)[0] for a in actions])


def test_same_task_seed_episode_same_obs_and_trajectory_whatever_the_workers():
    tasks, task_ids = ["reach-v3", "metaworld/push-v3"], [0, 1, 1, 0]
    actions = np.random.default_rng(0).uniform(-1, 1, (6, 4, 4))
    runs = []
    for workers in (1, 2):
        with mw.MetaWorldVectorEnv(tasks, task_ids, num_workers=workers, seed=3) as env:
            assert env.tasks == ("reach-v3", "push-v3") and env.num_workers == workers
            obs, info = env.reset()
            np.testing.assert_array_equal(info["episode_ids"], [0, 0, 1, 1])
            runs.append((obs, rollout(env, actions)))
    for obs, traj in runs[1:]:
        np.testing.assert_array_equal(obs, runs[0][0])
        np.testing.assert_array_equal(traj, runs[0][1])
    assert obs.shape == (4, 39) and not np.array_equal(obs[1], obs[2])  # episodes 0 and 1 of push
    env, first = direct_reset("push-v3", 3, 1)
    np.testing.assert_array_equal(first, runs[0][0][2])
    direct = [env.step(a)[0] for a in actions[:, 2]]
    np.testing.assert_array_equal(np.stack(direct), runs[0][1][:, 2])


def test_an_episode_does_not_depend_on_what_ran_before_it():
    actions = np.random.default_rng(1).uniform(-1, 1, (5, 2, 4))
    with mw.MetaWorldVectorEnv(["pick-place-v3"], [0, 0]) as env:
        obs, _ = env.reset(seed=5, episode_ids=[60, 61])  # goal set 1
        first = rollout(env, actions)
        env.reset(seed=2, episode_ids=[0, 3])
        rollout(env, actions[::-1])
        again, _ = env.reset(seed=5, episode_ids=[60, 61])
        np.testing.assert_array_equal(again, obs)
        np.testing.assert_array_equal(rollout(env, actions), first)
        assert env.seeds.tolist() == [5, 5] and env.episode_ids.tolist() == [60, 61]


def test_inactive_and_unreset_environments_are_not_simulated():
    actions = np.random.default_rng(2).uniform(-1, 1, (3, 4))
    with mw.MetaWorldVectorEnv(["reach-v3"], [0, 0], num_workers=2) as env:
        obs, _ = env.reset(episode_ids=[4, 4])
        out, reward, terminated, truncated, info = env.step(np.stack([actions[0], actions[0]]),
                                                            active=[True, False])
        np.testing.assert_array_equal(out[1], obs[1])
        assert reward[1] == 0 and not (terminated | truncated).any() and reward[0] != 0
        # environment 1, paused one step, then follows environment 0 one step late
        late = [out[0]]
        for k in (1, 2):
            out = env.step(np.stack([actions[k], actions[k - 1]]))[0]
            np.testing.assert_array_equal(out[1], late[-1])
            late.append(out[0])
        partial, _ = env.reset(episode_ids=[9, 4], mask=[False, True])
        np.testing.assert_array_equal(partial[0], out[0])
        np.testing.assert_array_equal(partial[1], obs[1])


def test_time_limit_truncates_once_then_freezes():
    with mw.MetaWorldVectorEnv(["drawer-close-v3"], [0, 0], max_episode_steps=3) as env:
        env.reset(episode_ids=[0, 1])
        flags = [env.step(np.zeros((2, 4)))[3] for _ in range(3)]
        assert [f.tolist() for f in flags] == [[False, False], [False, False], [True, True]]
        obs, reward, terminated, truncated, _ = env.step(np.ones((2, 4)))
        assert not truncated.any() and not terminated.any() and (reward == 0).all()
        with pytest.raises(ValueError, match="finite"):
            env.step(np.full((2, 4), np.nan))
    with pytest.raises(ValueError, match=r"max_episode_steps must lie in \[1, 500\]"):
        mw.MetaWorldVectorEnv(["reach-v3"], max_episode_steps=501)
    with pytest.raises(ValueError, match="num_workers"):
        mw.MetaWorldVectorEnv(["reach-v3"], num_workers=2)


def test_success_is_latched_and_can_terminate():
    """reach-v3's scripted policy succeeds within ~60 steps; success then stays reported."""
    from metaworld.policies import ENV_POLICY_MAP

    expert = ENV_POLICY_MAP["reach-v3"]()
    with mw.MetaWorldVectorEnv(["reach-v3"], [0], terminate_on_success=True) as env:
        obs, _ = env.reset()
        for t in range(200):
            obs, _, terminated, truncated, info = env.step(expert.get_action(obs[0])[None])
            if terminated[0]:
                break
        assert terminated[0] and info["success"][0] and not truncated[0] and t < 200
        obs2, reward, terminated, _, info = env.step(np.zeros((1, 4)))
        np.testing.assert_array_equal(obs2, obs)  # ended: not simulated again until reset
        assert info["success"][0] and not terminated[0] and reward[0] == 0


def worker_pids(parent: int) -> list[int]:
    return [int(p) for p in subprocess.run(["pgrep", "-P", str(parent)], capture_output=True,
                                           text=True).stdout.split()]


def test_workers_import_no_jax_and_die_with_their_parent():
    script = ("import os, sys, numpy as np\n"
              "from a3_jax.metaworld import MetaWorldVectorEnv\n"
              "env = MetaWorldVectorEnv(['reach-v3'], [0, 0], num_workers=2)\n"
              "env.reset()\n"
              "print(' '.join(str(p.pid) for p in env._procs), flush=True)\n"
              "sys.stdin.readline()\n")
    parent = subprocess.Popen([sys.executable, "-c", script], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              text=True, env=dict(os.environ, PYTHONPATH=os.getcwd()))
    pids = [int(p) for p in parent.stdout.readline().split()]
    assert len(pids) == 2
    for pid in pids:
        with open(f"/proc/{pid}/maps") as f:
            maps = f.read()
        assert "mujoco" in maps and "jaxlib" not in maps and "xla_extension" not in maps
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.monotonic() + 30
    while any(os.path.exists(f"/proc/{pid}") and _state(pid) != "Z" for pid in pids):
        assert time.monotonic() < deadline, "workers outlived their parent"
        time.sleep(0.2)


def _state(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return "Z"


def test_a_dead_worker_is_an_error_not_a_hang():
    env = mw.MetaWorldVectorEnv(["reach-v3"], [0, 0], num_workers=2)
    env.reset()
    env._procs[1].kill()
    with pytest.raises(RuntimeError, match="worker 1 died"):
        env.step(np.zeros((2, 4)))
    env.close()
    assert all(p.poll() is not None for p in env._procs)


def test_demos_are_successful_replayable_and_independent_of_batching(tmp_path):
    ds = mw.collect_demos("reach-v3", 3, seed=1, out=tmp_path / "reach", num_envs=2, progress=False)
    again = mw.collect_demos("metaworld/reach-v3", 3, seed=1, num_envs=3, num_workers=2, progress=False)
    assert data.content_hash(ds) == data.content_hash(again)
    loaded = data.load(tmp_path / "reach")
    assert data.content_hash(loaded) == data.content_hash(ds)
    meta = loaded.meta
    assert meta["task"] == "metaworld/reach-v3" and meta["gripper_dims"] == 1
    assert meta["action_scale"] == [0.01, 0.01, 0.01, 1.0] and meta["episode_length"] == 500
    assert ds.success.all() and ds.obs.shape[1] == 39 and np.abs(ds.actions).max() <= 1
    # replaying the stored actions reproduces the stored observations and success exactly
    for i, episode in enumerate(meta["episode_ids"]):
        env, first = direct_reset("reach-v3", 1, episode)
        obs, actions = ds.episode(i)
        np.testing.assert_array_equal(first.astype(np.float32), obs[0])
        successes = []
        for t, action in enumerate(actions):
            o, _, _, _, info = env.step(action.astype(np.float64))  # as the vector env sends it
            successes.append(bool(info["success"]))
            if t + 1 < len(obs):
                np.testing.assert_array_equal(o.astype(np.float32), obs[t + 1])
        assert successes.index(True) == len(actions) - 1 - mw.POST_SUCCESS_STEPS


def test_only_successful_episodes_are_kept(tmp_path):
    """Under a time limit between the episodes' success steps some fail; exactly those are dropped."""
    free = mw.collect_demos("reach-v3", 6, seed=2, num_envs=3, post_success_steps=0, progress=False)
    success_step = free.episode_length - 1
    limit = int(np.median(success_step))  # episodes succeeding at step >= limit fail under it
    cut = mw.collect_demos("reach-v3", 2, seed=2, num_envs=3, post_success_steps=0,
                           max_episode_steps=limit, progress=False)
    expected = [e for e, s in zip(free.meta["episode_ids"], success_step) if s < limit][:2]
    assert cut.meta["episode_ids"] == expected and len(expected) == 2
    assert cut.meta["expert_success_rate"] < 1
    with pytest.raises(RuntimeError, match="only 0 of 2 episodes succeeded"):
        mw.collect_demos("reach-v3", 1, seed=2, num_envs=2, max_episode_steps=2, max_attempts=2,
                         progress=False)


def test_cli_collects_a_metaworld_task(tmp_path, capsys):
    from a3_jax import cli

    out = tmp_path / "push"
    assert cli.main(["collect", "--task", "metaworld/push-v3", "--episodes", "1", "--out", str(out),
                     "--envs", "2", "--no-progress", "--noise", "0.05"]) == 0
    assert "1 successful episodes" in capsys.readouterr().out
    ds = data.load(out)
    assert ds.meta["expert_noise"] == 0.05 and ds.meta["task"] == "metaworld/push-v3"
    assert cli.main(["collect", "--task", "metaworld/push-v3", "--episodes", "1", "--out", str(out),
                     "--perturb", "noise:0.1"]) == 2
    assert "--perturb is for the MJX suite" in capsys.readouterr().err


def test_eval_pairs_strategies_on_the_same_episodes_through_the_runner(tmp_path):
    """`a3 eval --task metaworld/NAME` with the bundled MT10 policy: one results file, one row per
    strategy (the grid expanded into fixed:1…H), every row on the same episodes, the runner's
    timing in each; a second run of the same command gives the same episodes and decisions."""
    from a3_jax import cli
    from a3_jax.eval import results
    from a3_jax.eval.metaworld import evaluate_metaworld

    argv = ["eval", "--task", "metaworld/drawer-close-v3", "--strategy", "fixed:5,a3:num_samples=2",
            "--episodes", "2", "--workers", "2", "--no-progress", "--out", str(tmp_path / "a")]
    assert cli.main(argv) == 0
    (path,) = (tmp_path / "a").glob("*.json")
    rows = results.read(path)["rows"]
    assert [r["strategy"] for r in rows] == ["fixed:5", "a3:num_samples=2"]
    for row in rows:
        assert row["episodes"] == 2 and row["task"] == "metaworld/drawer-close-v3"
        assert 0 < row["mean_steps"] <= 500 and row["simulator_s"] > 0 and row["policy_s"] > 0
        assert row["forward_calls"] >= row["mean_steps"] / 5
    (again,) = evaluate_metaworld(["drawer-close-v3"], ["fixed:5", "a3:num_samples=2"], episodes=2,
                                  num_workers=1, out_dir=tmp_path / "b", progress=lambda line: None)
    for first, second in zip(rows, results.read(again)["rows"]):
        for field in ("outcomes", "mean_steps", "forward_calls", "horizon_hist"):
            assert first[field] == second[field], field
    grid = evaluate_metaworld(["drawer-close-v3"], ["fixed-grid"], episodes=1, control_steps=10,
                              out_dir=tmp_path / "c", progress=lambda line: None)
    assert [r["strategy"] for r in results.read(grid[0])["rows"]] == [f"fixed:{l}" for l in range(1, 6)]
    with pytest.raises(ValueError, match="not trained on metaworld/hammer-v3"):
        evaluate_metaworld(["hammer-v3"], ["a3"], episodes=1, out_dir=tmp_path / "d")


def test_eval_under_an_inference_delay(tmp_path):
    """`a3 eval --task metaworld/NAME --delay 2`: the host runner's delay rules on MetaWorld. The file
    name, the meta and the rows carry the delay; a strategy blind to the delay is refused before any
    worker starts, as is a delay longer than H/2 (H = 5)."""
    from a3_jax import cli
    from a3_jax.eval import results
    from a3_jax.eval.metaworld import evaluate_metaworld

    argv = ["eval", "--task", "metaworld/reach-v3", "--strategy", "fixed:3,a3:num_samples=2", "--delay", "2",
            "--episodes", "2", "--no-progress", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    (path,) = tmp_path.glob("*.json")
    assert "delay-2" in path.name
    stored = results.read(path)
    assert stored["meta"]["delay"] == 2
    for row in stored["rows"]:
        assert row["delay"] == 2 and row["episodes"] == 2 and 0 < row["mean_steps"] <= 500
    with pytest.raises(ValueError, match="delay"):
        evaluate_metaworld(["reach-v3"], ["ensemble"], episodes=1, delay=1, out_dir=tmp_path / "b")
    with pytest.raises(ValueError, match="delay"):
        evaluate_metaworld(["reach-v3"], ["fixed:3"], episodes=1, delay=3, out_dir=tmp_path / "c")
