"""Demonstrations of a MetaWorld task by its scripted policy, with Gaussian action noise, to a `Dataset`.

The expert is MetaWorld's own scripted policy for the task (`metaworld.policies.ENV_POLICY_MAP`).
Its xyz deltas get Gaussian noise of std `noise` action units (`DEFAULT_NOISE` = 0.1, i.e. 1 mm of
commanded end-effector motion per step against the policies' typical ~1 cm), then the action is
clipped to [-1, 1] and rounded to float32; the gripper effort gets none (MetaWorld's grasps hinge on
it). The stored action is the one executed, bit for bit (observations are stored rounded to float32). An episode is stored from its reset up to and including the step
`post_success_steps` after its first success (`POST_SUCCESS_STEPS` = 10: the policy sees that a
finished task means holding still), or to the time limit; only successful episodes are kept.

Episodes run in a `MetaWorldVectorEnv` with ids 0, 1, 2, … (each environment takes the next id when
its episode ends) until `num_episodes` have succeeded; the dataset is the first `num_episodes`
successful ids. Episode e's goal is `tasks.goal(seed, e)` and its noise is drawn from
`np.random.default_rng((seed, crc32(task), e))`, so the dataset is a pure function of (task, seed,
num_episodes, noise, post_success_steps), whatever the number of environments and workers.
"""

import zlib

import numpy as np
from tqdm.auto import tqdm

import a3_jax
from a3_jax.data.dataset import FORMAT, Dataset, compute_stats, save
from a3_jax.metaworld import tasks as task_names
from a3_jax.metaworld.vector_env import MetaWorldVectorEnv

DEFAULT_NOISE = 0.1
"""Std of the Gaussian noise on the scripted policy's xyz deltas, action units."""
POST_SUCCESS_STEPS = 10
"""Steps an episode is continued (and stored) after its first success."""


def noise_rng(task: str, seed: int, episode_id: int) -> np.random.Generator:
    """The generator of episode `episode_id`'s action noise (task: MetaWorld's name)."""
    return np.random.default_rng((int(seed), zlib.crc32(task.encode()), int(episode_id)))


def collect_demos(task: str, num_episodes: int, seed: int = 0, out=None, *,
                  noise: float = DEFAULT_NOISE, post_success_steps: int = POST_SUCCESS_STEPS,
                  num_envs: int = 8, num_workers: int = 1, max_episode_steps: int | None = None,
                  max_attempts: int | None = None,
                  progress: bool = True, overwrite: bool = False) -> Dataset:
    """`num_episodes` successful noisy scripted-policy episodes of `task` (see the module doc).

    Args:
      task: MetaWorld's name (`reach-v3`) or a3_jax's (`metaworld/reach-v3`).
      num_episodes: successful episodes to keep, E ≥ 1.
      seed: seed of the goals and the noise (≥ 0).
      out: dataset directory to write (`a3_jax.data.save`), or None.
      noise: std of the xyz-delta noise, action units (≥ 0).
      post_success_steps: steps stored after the first success (≥ 0).
      num_envs, num_workers: environments stepped together, and their worker processes.
      max_episode_steps: time limit (default MetaWorld's 500).
      max_attempts: episodes tried at most (default 4 · E + num_envs); fewer than E successes in
        them is an error.
      progress: show a progress bar over successful episodes.
      overwrite: replace an existing `out`.

    Returns:
      The `Dataset`: task `metaworld/<name>`, obs (T_total, 39) float32, actions (T_total, 4) in
      [-1, 1], all episodes successful; meta `expert_success_rate` is the fraction of the episodes
      up to the last kept one that succeeded.
    """
    from metaworld.policies import ENV_POLICY_MAP  # MetaWorld is an extra

    name = task_names.metaworld_name(task)
    if name not in ENV_POLICY_MAP:
        raise ValueError(f"no scripted MetaWorld policy for {name!r}; the MT10 tasks are "
                         f"{', '.join(task_names.MT10)}")
    if num_episodes < 1 or num_envs < 1 or post_success_steps < 0 or not noise >= 0:
        raise ValueError(f"need num_episodes, num_envs >= 1, post_success_steps, noise >= 0; got "
                         f"{num_episodes}, {num_envs}, {post_success_steps}, {noise}")
    max_attempts = 4 * num_episodes + num_envs if max_attempts is None else max_attempts
    num_envs = min(num_envs, max_attempts)
    scale = np.array([noise, noise, noise, 0.0])
    experts = [ENV_POLICY_MAP[name]() for _ in range(num_envs)]
    finished: dict[int, tuple[bool, np.ndarray, np.ndarray]] = {}
    with MetaWorldVectorEnv([name], np.zeros(num_envs, np.int64), num_workers=num_workers,
                            seed=seed, max_episode_steps=max_episode_steps) as env, \
            tqdm(total=num_episodes, desc=f"collect metaworld/{name}", unit="ep",
                 disable=not progress) as bar:
        obs, _ = env.reset(episode_ids=np.arange(num_envs))
        next_id = num_envs
        rngs = [noise_rng(name, seed, e) for e in range(num_envs)]
        running = np.ones(num_envs, bool)
        trace_obs, trace_act = [[] for _ in range(num_envs)], [[] for _ in range(num_envs)]
        first_success = np.full(num_envs, -1)
        while running.any():
            actions = np.zeros((num_envs, 4), np.float32)  # executed as stored
            for i in np.flatnonzero(running):
                actions[i] = np.clip(experts[i].get_action(obs[i]) + scale * rngs[i].normal(size=4), -1, 1)
                trace_obs[i].append(obs[i].astype(np.float32))
                trace_act[i].append(actions[i].copy())
            obs, _, _, truncated, info = env.step(actions, active=running)
            step = np.array([len(t) for t in trace_act]) - 1
            first_success = np.where(running & info["success"] & (first_success < 0), step, first_success)
            ended = running & (truncated | ((first_success >= 0) & (step >= first_success + post_success_steps)))
            for i in np.flatnonzero(ended):
                success = bool(first_success[i] >= 0)
                finished[int(env.episode_ids[i])] = (success, np.stack(trace_obs[i]), np.stack(trace_act[i]))
                trace_obs[i], trace_act[i], first_success[i] = [], [], -1
            successes = sum(s for s, _, _ in finished.values())
            bar.update(min(successes, num_episodes) - bar.n)
            restart = ended & (successes < num_episodes) & (next_id + np.cumsum(ended) - 1 < max_attempts)
            if restart.any():
                ids = np.zeros(num_envs, np.int64)
                ids[restart] = next_id + np.arange(restart.sum())
                for i in np.flatnonzero(restart):
                    rngs[i] = noise_rng(name, seed, ids[i])
                next_id += int(restart.sum())
                obs, _ = env.reset(episode_ids=ids, mask=restart)
            running = (running & ~ended) | restart
        control_dt, action_scale, limit = env.control_dt, env.action_scale, env.max_episode_steps
    kept = sorted(e for e, (s, _, _) in finished.items() if s)[:num_episodes]
    if len(kept) < num_episodes:
        raise RuntimeError(f"metaworld/{name}: only {len(kept)} of {len(finished)} episodes succeeded, "
                           f"{num_episodes} wanted (raise max_attempts or lower the noise)")
    episode_obs = [finished[e][1] for e in kept]
    episode_act = [finished[e][2] for e in kept]
    lengths = np.array([len(a) for a in episode_act], np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    obs, actions, success = np.concatenate(episode_obs), np.concatenate(episode_act), np.ones(len(kept), bool)
    import metaworld  # noqa: PLC0415  (its version for the record)
    meta = {
        "format": FORMAT, "task": task_names.qualified(name), "num_episodes": len(kept), "seed": int(seed),
        "obs_dim": int(obs.shape[1]), "action_dim": int(actions.shape[1]), "gripper_dims": 1,
        "action_scale": [action_scale] * 3 + [1.0], "episode_length": int(limit),
        "control_dt": float(control_dt),
        "stats": compute_stats(obs, actions, starts, lengths, success),
        "expert_success_rate": len(kept) / (kept[-1] + 1),
        "expert": f"metaworld.policies.{type(experts[0]).__name__}",
        "expert_noise": float(noise), "post_success_steps": int(post_success_steps),
        "episode_ids": kept, "a3_jax_version": a3_jax.__version__,
        "metaworld_version": getattr(metaworld, "__version__", _version("metaworld")),
    }
    dataset = Dataset(obs, actions, starts, lengths, success, meta)
    if out is not None:
        save(dataset, out, overwrite=overwrite)
    return dataset


def _version(package: str) -> str:
    from importlib.metadata import version  # noqa: PLC0415

    return version(package)
