"""`a3 eval` on MetaWorld: strategies on a task's episodes through the host-loop runner.

Each task's episodes run in one `MetaWorldVectorEnv` (N = episodes environments, ended at their
first success or at MetaWorld's 500-step limit), stepped by `num_workers` processes, with the
policy's decisions batched by `a3_jax.eval.host.run_host`. Every strategy plays the same episodes:
episode e of seed s is MetaWorld goal `a3_jax.metaworld.goal(s, e)` and its decisions are keyed by
(e, decision count), so rows are paired episode by episode (McNemar). The fixed-horizon grid,
`fixed-grid`, is run as `fixed:1 … fixed:H`, one run each (the host runner gives every environment
the same strategy). One results file per task, in `a3 eval`'s format (`a3_jax.eval.results`), its
rows carrying the runner's timing (wall, simulator, policy, compile seconds; env-steps and
decisions per second).
"""

import sys
from pathlib import Path
from typing import Callable

import jax
import numpy as np

from a3_jax import integrity, models, strategies
from a3_jax.eval import delay as delays
from a3_jax.eval import results
from a3_jax.eval.host import EnvContext, run_host
from a3_jax.eval.run import results_name
from a3_jax.metaworld.tasks import MT10_NAME, expand, metaworld_name, qualified
from a3_jax.metaworld.vector_env import MetaWorldVectorEnv
from a3_jax.models.policy import make_obs
from a3_jax.provenance import provenance

DEFAULT_POLICY = "metaworld_mt10"


def task_observe(obs, ctx: EnvContext) -> dict:
    """MetaWorld's (39,) observation as the policy's `{"state", "task"}`, the task id from `ctx`."""
    return make_obs(obs, ctx.task_id)


def strategy_values(specs: list[str], policy) -> list:
    """The strategy values of `specs` (`a3_jax.strategies.spec` names), `fixed-grid` expanded into
    `Fixed(policy, l)` for l = 1 … H."""
    values = []
    for spec in specs:
        value = strategies.parse(spec, policy)
        if isinstance(value, strategies.Fixed) and value.horizon is None:
            values += [strategies.Fixed(policy, l, value.num_steps) for l in range(1, policy.horizon + 1)]
        else:
            values.append(value)
    return values


def policy_task_id(policy_name: str, task: str) -> int:
    """The id of MetaWorld `task` among the tasks `policy_name` was trained on (ValueError if none)."""
    known = [metaworld_name(t) for t in models.info(policy_name).get("tasks", [])]
    if metaworld_name(task) not in known:
        raise ValueError(f"policy {policy_name!r} was not trained on {qualified(task)} (its tasks: "
                         f"{', '.join(known) or 'none recorded'})")
    return known.index(metaworld_name(task))


def evaluate_metaworld(tasks: list[str], specs: list[str], *, episodes: int = 100, seed: int = 0,
                       policy: str = DEFAULT_POLICY, num_workers: int = 1,
                       out_dir: str | Path = "a3_results", progress: Callable = print,
                       progress_bar: bool = False, control_steps: int | None = None,
                       python: str = sys.executable, delay: int = 0) -> list[Path]:
    """Evaluates the strategies `specs` on each MetaWorld task of `tasks`; one results file each.

    Args:
      tasks: `metaworld/NAME`, MetaWorld names, or `mt10` (each expanded, `tasks.expand`).
      specs: strategy names (`a3`, `fixed:3`, `fixed-grid`, ...), parsed once against the policy.
      episodes: episodes per strategy, N environments at once.
      seed: the episodes' seed (goals `goal(seed, e)`, e = 0 … N−1) and the decision key's.
      policy: a bundled policy name or directory trained on the tasks (task ids from its metadata).
      num_workers: MetaWorld worker processes.
      out_dir: where `TASK__SPECS.json` (+ CSV) go.
      progress: called with a line per strategy and the table per task.
      progress_bar: a bar over control steps per strategy.
      control_steps: the time limit, at most (and by default) MetaWorld's 500 steps.
      python: the interpreter of the workers (one with metaworld installed).
      delay: d, an inference delay in control steps for every strategy (`a3_jax.eval.delay`, the
        host runner's rules); 0: none. The rows and the meta record it; the file name carries it.

    Returns:
      The results files, one per task.
    """
    if episodes < 1 or num_workers < 1:
        raise ValueError(f"episodes and num_workers must be ≥ 1, got {episodes}, {num_workers}")
    names = [name for task in tasks for name in expand(task if task == MT10_NAME else qualified(task))]
    policy_fn, params = models.load(policy)
    params = models.compute_params(policy_fn, params)  # evaluation never trains: bf16 weights once
    task_ids = {name: policy_task_id(policy, name) for name in names}  # every name checked first
    values = strategy_values(specs, policy_fn)
    for value in values:  # a strategy that cannot run under the delay fails before any worker starts
        delays.check(value, delay)
    key = jax.random.key(seed)
    identity = {"policy": policy, "policy_digest": integrity.digest(models.info(policy))}
    paths = []
    for name in names:
        rows, walls = [], {}
        with MetaWorldVectorEnv([name], np.zeros(episodes, np.int64), num_workers=num_workers,
                                seed=seed, max_episode_steps=control_steps, terminate_on_success=True,
                                python=python) as env:
            for value in values:
                run = run_host(env, value, params, key, env.max_episode_steps, seed=seed,
                               episode_ids=np.arange(episodes), task_ids=np.full(episodes, task_ids[name]),
                               observe=task_observe, progress=progress_bar, delay=delay)
                t = run.timing
                rows.append(results.summarize(run.stats, value, task=qualified(name), perturb="") | ({
                    "delay": delay} if delay else {}) | {
                    "wall_s": t.wall_s, "simulator_s": t.simulator_s, "policy_s": t.policy_s,
                    "compile_s": t.compile_s, "env_steps_per_s": run.env_steps_per_s,
                    "decisions_per_s": run.decisions_per_s, "num_workers": num_workers})
                walls[value.name] = t.wall_s
                progress(f"{qualified(name)} {value.name}: {100 * rows[-1]['success_rate']:.0f} % in "
                         f"{t.wall_s:.0f} s ({run.env_steps_per_s:.0f} env-steps/s)")
        progress(results.table(rows))
        meta = provenance(task=qualified(name), perturb="", seed=seed, episodes=episodes,
                          horizon=policy_fn.horizon, default_horizon=getattr(policy_fn, "default_horizon", None),
                          mode_scale=getattr(policy_fn, "mode_scale", None),
                          strategies=[v.name for v in values], wall_s=walls, runner="host",
                          num_workers=num_workers, **identity, **({"delay": delay} if delay else {}))
        path = Path(out_dir) / f"{results_name(qualified(name), specs, None, delay)}.json"
        paths.append(results.write(path, meta, rows))
    return paths
