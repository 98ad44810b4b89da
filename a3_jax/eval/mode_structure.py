"""How A³'s K samples cluster along the scripted expert's trajectories: modes, or singletons?

The paper gives no values for the clustering threshold ε and temperature τ; this is the evidence
for choosing them (`benchmarks/mode_structure.py`). `cluster_statistics` is pure NumPy over
decisions' labels; `along_expert` makes those decisions on the states the expert visits (the states
a bundled policy was trained on), with the task's bundled policy.
"""

from typing import Callable

import jax
import numpy as np

from a3_jax import strategies
from a3_jax.envs import experts
from a3_jax.eval.tasks import TaskSetup, load_task


def cluster_statistics(labels: np.ndarray, draft_index: np.ndarray, horizons: np.ndarray) -> dict:
    """Cluster statistics of M decisions.

    Args:
      labels: `(M, K)` int cluster ids (each cluster's smallest member index, as `a3_jax.cluster`).
      draft_index: `(M,)` the draft k* of each decision.
      horizons: `(M,)` committed horizons.

    Returns:
      `decisions`; `mean_clusters`; `all_singletons`, the share of decisions where every sample is
      its own cluster (the draft is then sample 0: the mode stage is inert); `singleton_over_cluster`,
      the share where the draft is a singleton although a cluster of several exists (an outlier
      draft); `dominant_size_hist` (counts of the draft's mode size 1 … K), `mean_dominant_size`,
      `mean_horizon`. None for the means where M = 0.
    """
    labels, draft_index = np.asarray(labels), np.asarray(draft_index)
    m, k = labels.shape
    if draft_index.shape != (m,) or np.shape(horizons) != (m,):
        raise ValueError(f"labels {labels.shape}, draft_index {draft_index.shape} and horizons "
                         f"{np.shape(horizons)} must share M")
    clusters = np.sum(labels == np.arange(k), axis=-1)
    dominant = np.sum(labels == labels[np.arange(m), draft_index][:, None], axis=-1)
    largest = np.array([np.bincount(row, minlength=k).max() for row in labels], int).reshape(m)
    mean = (lambda x: float(np.mean(x))) if m else (lambda x: None)
    return {"decisions": int(m), "num_samples": int(k), "mean_clusters": mean(clusters),
            "all_singletons": mean(clusters == k),
            "singleton_over_cluster": mean((dominant == 1) & (largest > 1)),
            "dominant_size_hist": np.bincount(dominant, minlength=k + 1)[1:].tolist(),
            "mean_dominant_size": mean(dominant), "mean_horizon": mean(horizons)}


def expert_decisions(setup: TaskSetup, decide: Callable, episodes: int, steps: int, every: int,
                     seed: int = 0) -> list:
    """`decide(obs (B, …), keys (B,))`'s outputs every `every` control steps of `episodes` expert
    rollouts of the task `setup` (`steps` long), in time order: decisions on the states the scripted
    expert visits (those the task's bundled policy was trained on)."""
    expert = jax.jit(jax.vmap(experts.make(setup.env)))
    step = jax.jit(jax.vmap(setup.env.step))
    key = jax.random.key(seed)
    states = jax.jit(jax.vmap(setup.env.reset))(jax.random.split(jax.random.fold_in(key, 0), episodes))
    out = []
    for t in range(steps):
        if t % every == 0:
            out.append(decide(states.obs, jax.random.split(jax.random.fold_in(key, 1 + t), episodes)))
        states = step(states, expert(states, jax.random.split(jax.random.fold_in(key, 10_000 + t), episodes)))
    return out


def along_expert(task: str, spec: str, episodes: int, steps: int, every: int, seed: int = 0) -> dict:
    """`cluster_statistics` of the A³ variant `spec`'s decisions every `every` control steps of
    `episodes` expert rollouts of `task` (`steps` long), with the task's bundled policy."""
    setup = load_task(task)
    strategy = strategies.parse(spec, setup.policy)
    if not hasattr(strategy, "config"):
        raise ValueError(f"{spec!r} is not an A³ strategy")
    plan = jax.jit(jax.vmap(lambda obs, key: strategy.plan(setup.params, setup.observe(obs), key, ())[0]))

    def decide(obs, keys):
        d = plan(obs, keys)
        return np.asarray(d.info.labels), np.asarray(d.info.draft_index), np.asarray(d.horizon)

    labels, drafts, horizons = zip(*expert_decisions(setup, decide, episodes, steps, every, seed))
    return {"task": task, "spec": spec, **cluster_statistics(np.concatenate(labels), np.concatenate(drafts),
                                                            np.concatenate(horizons))}
