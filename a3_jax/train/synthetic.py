"""Synthetic demonstrations with a known state → chunk mapping (for tests and benchmarks).

State `p ∈ R^obs_dim` contracts toward the origin, `p_{t+1} = (1 − k)·p_t`, and the expert's action
is `a_t = [−k·p_t[0], −k·p_t[1], sign(p_t[0])]` (two deltas and a binary gripper). So the chunk from
state p is linear in p apart from the gripper, `a_{t+j} = [−k(1 − k)^j p[:2], sign(p[0])]`, and a
trained policy can be checked against `linear_chunk`. Failed episodes carry random actions, so
training that used them would miss the mapping.
"""

import jax
import numpy as np

from a3_jax.data.dataset import FORMAT, Dataset, compute_stats

Array = jax.Array
ACTION_DIM = 3


def linear_chunk(state: np.ndarray, horizon: int, gain: float) -> np.ndarray:
    """The expert's chunk from `state` (..., obs_dim): `(..., H, 3)` float32."""
    state = np.asarray(state, np.float32)
    decay = (1.0 - gain) ** np.arange(horizon, dtype=np.float32)                  # (H,)
    moves = -gain * decay[:, None] * state[..., None, :2]                           # (..., H, 2)
    grip = np.broadcast_to(np.sign(state[..., None, :1]), moves.shape[:-1] + (1,))
    return np.concatenate([moves, grip], axis=-1).astype(np.float32)


def linear_demos(key: Array, num_episodes: int, episode_length: int, *, obs_dim: int = 2,
                 gain: float = 0.1, success_rate: float = 1.0, task: str = "linear") -> Dataset:
    """`num_episodes` episodes of `episode_length` steps of the contracting-state expert.

    Args:
      key: PRNG key (initial states, which episodes fail, failed episodes' actions).
      obs_dim: state dimensions (>= 2; only the first two drive the actions).
      gain: k in (0, 1), the per-step contraction.
      success_rate: fraction of episodes marked successful (the others have random actions).
    """
    if obs_dim < 2:
        raise ValueError("obs_dim must be >= 2")
    init_key, fail_key, noise_key = jax.random.split(key, 3)
    p0 = np.asarray(jax.random.uniform(init_key, (num_episodes, obs_dim), minval=-1.0, maxval=1.0))
    success = np.asarray(jax.random.uniform(fail_key, (num_episodes,))) < success_rate
    steps = (1.0 - gain) ** np.arange(episode_length, dtype=np.float32)              # (L,)
    obs = (p0[:, None, :] * steps[None, :, None]).astype(np.float32)                 # (E, L, d)
    actions = np.concatenate(
        [-gain * obs[..., :2], np.sign(obs[..., :1])], axis=-1).astype(np.float32)   # (E, L, 3)
    noise = np.asarray(jax.random.uniform(noise_key, actions.shape, minval=-1.0, maxval=1.0))
    actions = np.where(success[:, None, None], actions, noise).astype(np.float32)
    obs, actions = obs.reshape(-1, obs_dim), actions.reshape(-1, ACTION_DIM)
    start = np.arange(num_episodes, dtype=np.int64) * episode_length
    length = np.full((num_episodes,), episode_length, np.int64)
    meta = {"format": FORMAT, "task": task, "num_episodes": num_episodes, "seed": None,
            "obs_dim": obs_dim, "action_dim": ACTION_DIM, "gripper_dims": 1,
            "action_scale": [1.0] * ACTION_DIM, "episode_length": episode_length,
            "control_dt": 0.05, "stats": compute_stats(obs, actions, start, length, success),
            "expert_success_rate": float(success.mean()), "gain": gain}
    return Dataset(obs, actions, start, length, success, meta)
