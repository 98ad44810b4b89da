"""`MetaWorldVectorEnv`: N MetaWorld environments, of one task or several, stepped in worker processes.

MetaWorld is CPU-bound MuJoCo (about 3 ms a step), so the N environments are split into contiguous
slices, one per worker process (`a3_jax/metaworld/worker.py`). A worker is a fresh interpreter
running that file in isolated mode, which imports numpy and metaworld only: nothing is forked from
a process that has JAX loaded, and unlike `multiprocessing`'s spawn start method the worker does not
re-import the parent's `__main__` or the `a3_jax` package (and with it JAX). Workers talk over
`multiprocessing` pipes (NumPy arrays), exit when the parent closes them or dies (their pipe reaches
end of file), and leave SIGINT to the parent.

The gymnasium `VectorEnv` API that `a3_jax.eval.host.run_host` uses, with its optional extensions:
`step(actions, active=mask)` (`supports_active`: inactive environments are not simulated),
`episode_ids`, `task_ids`. There is no autoreset: an environment whose episode has ended (time limit,
or success with `terminate_on_success`) is not simulated again until it is `reset`, as if inactive.

Episode configurations are pure functions of (task, seed, episode id), `a3_jax.metaworld.tasks.goal`:
MetaWorld ignores reset seeds and its steps draw no random numbers, so the same (task, seed, episode
id) gives the same initial observation and, under the same actions, the same trajectory, whatever the
number of workers or the episodes an environment ran before.
"""

import os
import subprocess
import sys
import weakref
from multiprocessing import Pipe
from multiprocessing.connection import Connection
from typing import Any, Sequence

import numpy as np

from a3_jax.metaworld import tasks as task_names

WORKER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "worker.py")
START_TIMEOUT_S = 300.0
"""Seconds a worker may take to import MetaWorld and build its environments (a busy 2-core CPU: ~10)."""


class MetaWorldVectorEnv:
    """N MetaWorld environments behind the gymnasium vector API, stepped by `num_workers` processes.

    Attributes:
      num_envs: N.
      tasks: MetaWorld task names (`reach-v3`, ...), task id = index.
      task_ids: (N,) int, each environment's task.
      episode_ids: (N,) int, each environment's current episode (before the first reset, those
        a plain `reset` starts: `default_episode_ids()`).
      seeds: (N,) int, the seed of each environment's current episode.
      obs_dim, action_dim: 39 and 4 (MetaWorld's).
      max_episode_steps: the time limit, control steps (MetaWorld's 500 unless given fewer).
      control_dt: seconds per control step (0.0125: 5 MuJoCo steps of 2.5 ms).
      action_scale: metres of end-effector (mocap) motion per xyz action unit (0.01).
    """

    supports_active = True
    supports_episode_ids = True  # `run_host` resets with (seed, episode ids)

    def __init__(self, tasks: Sequence[str], task_ids: Sequence[int] | None = None, *,
                 num_workers: int = 1, seed: int = 0, max_episode_steps: int | None = None,
                 terminate_on_success: bool = False, python: str = sys.executable):
        """Starts the workers and builds the environments (no episode yet: call `reset`).

        Args:
          tasks: task names, MetaWorld's (`reach-v3`) or a3_jax's (`metaworld/reach-v3`).
          task_ids: (N,) the task of each environment; default one environment per task.
          num_workers: worker processes, 1 ≤ num_workers ≤ N, each stepping a contiguous slice of
            the environments (`np.array_split(arange(N), num_workers)`).
          seed: default seed of `reset` (≥ 0).
          max_episode_steps: time limit; default (and at most) MetaWorld's `max_path_length`, 500.
          terminate_on_success: end an episode (`terminated`) at its first success, as MetaWorld's
            `AutoTerminateOnSuccessWrapper` does; otherwise only the time limit ends it (MetaWorld's
            default; `info["success"]` stays latched).
          python: the interpreter the workers run (one that has metaworld).
        """
        self.tasks = tuple(task_names.metaworld_name(t) for t in tasks)
        if not self.tasks:
            raise ValueError("MetaWorldVectorEnv needs at least one task")
        ids = np.arange(len(self.tasks)) if task_ids is None else np.asarray(task_ids)
        if ids.ndim != 1 or ids.size < 1 or not np.issubdtype(ids.dtype, np.integer) or (
                ids.min() < 0 or ids.max() >= len(self.tasks)):
            raise ValueError(f"task_ids must be a non-empty (N,) int array in [0, {len(self.tasks)}), "
                             f"got {task_ids!r}")
        self.task_ids = ids.astype(np.int64)
        self.num_envs = int(ids.size)
        if not 1 <= num_workers <= self.num_envs:
            raise ValueError(f"num_workers must lie in [1, num_envs = {self.num_envs}], got {num_workers}")
        if seed < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        self.seed = int(seed)
        self.terminate_on_success = bool(terminate_on_success)
        self._slices = np.array_split(np.arange(self.num_envs), num_workers)
        self._procs: list[subprocess.Popen] = []
        self._conns: list[Connection] = []
        self._finalizer = weakref.finalize(self, _shutdown, self._procs, self._conns)
        for part in self._slices:
            parent, child = Pipe()
            proc = subprocess.Popen([python, "-I", WORKER, str(child.fileno()),
                                     *(self.tasks[t] for t in self.task_ids[part])],
                                    pass_fds=(child.fileno(),))
            child.close()
            self._procs.append(proc)
            self._conns.append(parent)
        spec = [self._receive(w, START_TIMEOUT_S) for w in range(num_workers)][0]  # all alike
        self.obs_dim, self.action_dim = spec["obs_dim"], spec["action_dim"]
        self.control_dt, self.action_scale = spec["control_dt"], spec["action_scale"]
        limit = spec["max_path_length"]
        if max_episode_steps is not None and not 1 <= max_episode_steps <= limit:
            self.close()
            raise ValueError(f"max_episode_steps must lie in [1, {limit}], got {max_episode_steps}")
        self.max_episode_steps = limit if max_episode_steps is None else int(max_episode_steps)
        self.episode_ids = self.default_episode_ids()  # those a plain `reset` starts
        self.seeds = np.full(self.num_envs, self.seed, np.int64)
        self._obs = np.zeros((self.num_envs, self.obs_dim))
        self._steps = np.zeros(self.num_envs, np.int64)
        self._success = np.zeros(self.num_envs, bool)
        self._running = np.zeros(self.num_envs, bool)

    @property
    def num_workers(self) -> int:
        return len(self._slices)

    def default_episode_ids(self) -> np.ndarray:
        """(N,) int: each environment's rank among the environments of its task (0, 1, ...)."""
        ids = np.zeros(self.num_envs, np.int64)
        for task in np.unique(self.task_ids):
            where = np.flatnonzero(self.task_ids == task)
            ids[where] = np.arange(where.size)
        return ids

    def reset(self, *, seed: int | None = None, episode_ids: Sequence[int] | None = None,
              mask: Sequence[bool] | None = None) -> tuple[np.ndarray, dict]:
        """Starts new episodes in the environments of `mask` (default all).

        Args:
          seed: the episodes' seed (≥ 0); default the constructor's.
          episode_ids: (N,) int ≥ 0, the episode each environment starts (entries outside `mask`
            are ignored); default `default_episode_ids()`.
          mask: (N,) bool, the environments to reset; the others keep their episodes.

        Returns:
          `(obs, info)`: obs (N, 39) float64 (unchanged outside `mask`), info `{"task_ids",
          "episode_ids"}` (N,) int.
        """
        seed = self.seed if seed is None else int(seed)
        ids = self.default_episode_ids() if episode_ids is None else np.asarray(episode_ids, np.int64)
        mask = np.ones(self.num_envs, bool) if mask is None else np.asarray(mask, bool)
        if ids.shape != (self.num_envs,) or mask.shape != (self.num_envs,):
            raise ValueError(f"episode_ids and mask must be ({self.num_envs},), got {ids.shape}, {mask.shape}")
        if seed < 0 or (ids[mask] < 0).any():
            raise ValueError(f"seed and episode ids must be >= 0, got {seed}, {ids[mask]}")
        goals = {int(i): task_names.goal(seed, int(ids[i])) for i in np.flatnonzero(mask)}
        asked = []
        for w, part in enumerate(self._slices):
            local = np.flatnonzero(mask[part])
            if local.size:
                self._send(w, ("reset", local, np.array([goals[i][0] for i in part[local]]),
                                     np.array([goals[i][1] for i in part[local]])))
                asked.append((w, part[local]))
        for w, envs in asked:
            self._obs[envs] = self._receive(w)
        self.episode_ids[mask], self.seeds[mask] = ids[mask], seed
        self._steps[mask], self._success[mask], self._running[mask] = 0, False, True
        return self._obs.copy(), {"task_ids": self.task_ids.copy(), "episode_ids": self.episode_ids.copy()}

    def step(self, actions: np.ndarray, active: Sequence[bool] | None = None):
        """One control step of every running environment of `active` (default all).

        Args:
          actions: (N, 4) finite: xyz end-effector deltas (MetaWorld clips them to [-1, 1]; one
            unit is 1 cm) and the gripper effort in [-1, 1].
          active: (N,) bool; inactive environments are not simulated.

        Returns:
          `(obs, reward, terminated, truncated, info)`: obs (N, 39) float64 (unchanged where not
          simulated), reward (N,) float64 (0 there), terminated and truncated (N,) bool (True only on
          the step that ended the episode: success with `terminate_on_success`, the time limit),
          info `{"success": (N,) bool}`, whether the episode has succeeded at any step so far.
        """
        actions = np.asarray(actions, np.float64)
        if actions.shape != (self.num_envs, self.action_dim) or not np.isfinite(actions).all():
            raise ValueError(f"actions must be finite, ({self.num_envs}, {self.action_dim}); got "
                             f"shape {actions.shape}")
        active = np.ones(self.num_envs, bool) if active is None else np.asarray(active, bool)
        if active.shape != (self.num_envs,):
            raise ValueError(f"active must be ({self.num_envs},) bool, got shape {active.shape}")
        stepped = active & self._running
        for w, part in enumerate(self._slices):
            self._send(w, ("step", actions[part], stepped[part]))
        reward = np.zeros(self.num_envs)
        for w, part in enumerate(self._slices):
            obs, reward[part], success = self._receive(w)
            self._obs[part] = obs
            self._success[part] |= success & stepped[part]
        self._steps += stepped
        truncated = stepped & (self._steps >= self.max_episode_steps)
        terminated = stepped & self._success & self.terminate_on_success & ~truncated
        self._running &= ~(terminated | truncated)
        return self._obs.copy(), reward, terminated, truncated, {"success": self._success.copy()}

    def _send(self, worker: int, message: tuple) -> None:
        try:
            self._conns[worker].send(message)
        except OSError:
            self._died(worker)

    def _died(self, worker: int) -> None:
        proc = self._procs[worker]
        proc.poll()
        self.close()
        raise RuntimeError(f"MetaWorld worker {worker} died (exit status {proc.returncode})")

    def _receive(self, worker: int, timeout: float | None = None) -> Any:
        """The value of worker `worker`'s next reply; RuntimeError if it failed or died."""
        conn, proc = self._conns[worker], self._procs[worker]
        waited = 0.0
        try:
            while not conn.poll(1.0):
                waited += 1.0
                if proc.poll() is not None:
                    self._died(worker)
                if timeout is not None and waited >= timeout:
                    self.close()
                    raise RuntimeError(f"MetaWorld worker {worker} did not answer within {timeout:.0f} s")
            status, value = conn.recv()
        except (EOFError, OSError):
            self._died(worker)
        if status != "ok":
            self.close()
            raise RuntimeError(f"MetaWorld worker {worker} failed:\n{value}")
        return value

    def close(self) -> None:
        """Stops the workers (idempotent)."""
        self._finalizer()

    def __enter__(self) -> "MetaWorldVectorEnv":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _shutdown(procs: list[subprocess.Popen], conns: list[Connection]) -> None:
    """Asks each worker to exit, waits a little, kills those that do not."""
    for conn in conns:
        try:
            conn.send(("close",))
        except OSError:
            pass
    for proc in procs:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    for conn in conns:
        conn.close()
