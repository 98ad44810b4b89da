"""A worker process of `MetaWorldVectorEnv`: a few MetaWorld environments, stepped on request.

Run as a script in a fresh interpreter (`python -I worker.py FD TASK...`), so that it imports
numpy, metaworld and the standard library only, never JAX or a3_jax. It talks to its parent over
the `multiprocessing` connection on file descriptor FD and exits when the parent closes it (or dies).

Messages (tuples; arrays are NumPy):
  ("reset", slots (k,) int, set_seeds (k,) int, indices (k,) int) -> obs (k, 39) float64
  ("step", actions (n, 4) float64, active (n,) bool) -> (obs (n, 39), reward (n,), success (n,) bool)
  ("close",) -> nothing; the worker exits.
Every reply is ("ok", value) or ("error", traceback text). The first message, unasked, is
("ok", {"obs_dim", "action_dim", "max_path_length", "control_dt", "action_scale"}).
"""

import signal
import sys
import traceback
from multiprocessing.connection import Connection

import numpy as np

MAX_GOAL_SETS = 64
"""Goal sets (`MT1` benchmarks, about 2 s each to build) kept per worker; oldest dropped first."""


def main(fd: int, tasks: list[str]) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's; the pipe's end ends us
    conn = Connection(fd)
    try:
        import metaworld

        envs = [metaworld.ALL_V3_ENVIRONMENTS[name]() for name in tasks]
        obs_dim = int(envs[0].observation_space.shape[0])
        obs = [np.zeros(obs_dim)] * len(envs)
        goal_sets: dict[tuple[str, int], list] = {}
        conn.send(("ok", {"obs_dim": obs_dim,
                          "action_dim": int(envs[0].action_space.shape[0]),
                          "max_path_length": int(envs[0].max_path_length),
                          "control_dt": float(envs[0].dt),
                          "action_scale": float(envs[0].action_scale)}))
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):  # the parent is gone
            return
        if message[0] == "close":
            return
        try:
            if message[0] == "reset":
                _, slots, set_seeds, indices = message
                for slot, set_seed, index in zip(slots, set_seeds, indices):
                    key = (tasks[slot], int(set_seed))
                    if key not in goal_sets:
                        if len(goal_sets) >= MAX_GOAL_SETS:
                            del goal_sets[next(iter(goal_sets))]
                        goal_sets[key] = metaworld.MT1(key[0], seed=key[1]).train_tasks
                    envs[slot].set_task(goal_sets[key][int(index)])
                    obs[slot] = envs[slot].reset()[0]
                reply = np.stack([obs[s] for s in slots]) if len(slots) else np.zeros((0, obs_dim))
            elif message[0] == "step":
                _, actions, active = message
                reward, success = np.zeros(len(envs)), np.zeros(len(envs), bool)
                for slot in np.flatnonzero(active):
                    obs[slot], reward[slot], _, _, info = envs[slot].step(actions[slot])
                    success[slot] = bool(info["success"])
                reply = (np.stack(obs), reward, success)
            else:
                raise ValueError(f"unknown message {message[0]!r}")
            conn.send(("ok", reply))
        except Exception:
            conn.send(("error", traceback.format_exc()))


if __name__ == "__main__":
    main(int(sys.argv[1]), sys.argv[2:])
