"""From a task name to what an evaluation needs: the environment, the bundled policy, the observer."""

import dataclasses
from typing import NamedTuple

import jax

from a3_jax import models
from a3_jax.policy import FlowPolicy


@dataclasses.dataclass(frozen=True)
class TaskObserver:
    """Turns an environment observation into the action expert's `{"state", "task"}` dict.

    Hashable, so the harness can take it as a static argument. It serves both runners: the jitted
    harness calls `observe(obs)`, the host runner `observe(obs, ctx)`; `ctx` (an `EnvContext`) is
    not read, the task being fixed.
    """

    task_index: int

    def __call__(self, obs: jax.Array, ctx=None) -> dict:
        del ctx
        return models.make_obs(obs, self.task_index)


class TaskSetup(NamedTuple):
    env: object
    policy: FlowPolicy
    params: object
    observe: TaskObserver
    policy_name: str


def load_task(task: str, *, policy: str | None = None, perturb: str | None = None) -> TaskSetup:
    """The environment `task` (perturbed by the spec `perturb`, e.g. `"noise:0.02"`) and a policy.

    Args:
      task: a name of `a3_jax.envs.names()`.
      policy: a bundled policy name or a policy directory; default: the task's own bundled policy
        (dynamic variants use their nominal task's policy, trained on nominal demonstrations).
      perturb: an observation-perturbation spec for `a3_jax.envs.perturb.wrap`, or None.

    Raises:
      ValueError: unknown task, a policy that was not trained on the task, or mismatched sizes.
    """
    from a3_jax import envs
    from a3_jax.envs import perturb as perturbations

    env = envs.make(task)
    nominal = env.nominal_name  # a dynamic variant's policy is its nominal task's
    if perturb:
        env = perturbations.wrap(env, perturb)
    name = policy or nominal
    flow_policy, params = models.load(name)
    params = models.compute_params(flow_policy, params)  # evaluation never trains: bf16 weights once
    trained_on = models.info(name).get("tasks", [])
    if nominal not in trained_on:
        raise ValueError(f"policy {name!r} was trained on {trained_on}, not on {nominal!r}")
    if flow_policy.action_dim != env.action_dim:
        raise ValueError(f"policy {name!r} has action_dim {flow_policy.action_dim}, "
                         f"task {task!r} needs {env.action_dim}")
    return TaskSetup(env, flow_policy, params, TaskObserver(trained_on.index(nominal)), name)
