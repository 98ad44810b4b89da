"""Train a policy end to end: get demonstrations (load or collect), `fit`, export a policy directory.

This is what `a3 train` and `benchmarks/train_bundled.py` run; everything it does is a call to the
library (`a3_jax.data`, `a3_jax.envs`, `fit`, `a3_jax.models.save_policy`), plus a training record
(`training.json`: steps, data, seed, wall time, final losses, and under `meta` the provenance every
results file carries, `a3_jax.provenance`) written next to the policy.
"""

import dataclasses
import pathlib
import time
from typing import Any, Sequence

import jax
import numpy as np

from a3_jax import calibrate
from a3_jax.config import A3Config
from a3_jax.data.dataset import Dataset, as_dataset
from a3_jax.models.bundle import TRAINING_JSON, save_policy
from a3_jax.models.config import preset
from a3_jax.models.policy import make_policy
from a3_jax.models.serialization import write_json
from a3_jax.provenance import provenance
from a3_jax.train.config import TrainConfig
from a3_jax.train.fit import fit

PRESET_TRAINING = {
    # steps, batch size, peak learning rate, EMA decay per model preset (the EMA's window,
    # about 1 / (1 − decay) steps, is kept well below the run length). `small` is sized for a CPU:
    # 5000 × 128 samples is about 12 minutes at the ~900 samples/s of a busy 2-core machine.
    "tiny": dict(steps=2000, batch_size=64, learning_rate=3e-3, ema_decay=0.99),
    "small": dict(steps=5000, batch_size=128, learning_rate=5e-4, ema_decay=0.999),
    "large": dict(steps=50000, batch_size=512, learning_rate=1e-4, ema_decay=0.9999),
}


def make_config(model_preset: str = "small", *, steps: int | None = None,
                batch_size: int | None = None, horizon: int | None = None,
                learning_rate: float | None = None, **overrides: Any) -> TrainConfig:
    """The `TrainConfig` for a model preset, with the preset's training defaults.

    `steps_per_call`, `eval_every` and `checkpoint_every` are derived from `steps` (and can be
    overridden) so that they divide each other.
    """
    if model_preset not in PRESET_TRAINING:
        raise ValueError(f"unknown preset {model_preset!r}; choose from {sorted(PRESET_TRAINING)}")
    for name, value in (("steps", steps), ("batch_size", batch_size), ("horizon", horizon)):
        if value is not None and (not isinstance(value, int) or value < 1):
            raise ValueError(f"{name} must be a positive int (None: the preset's), got {value!r}")
    defaults = PRESET_TRAINING[model_preset]
    steps = defaults["steps"] if steps is None else steps
    model = preset(model_preset, **({} if horizon is None else {"horizon": horizon}))
    steps_per_call = overrides.pop("steps_per_call", max(1, min(100, steps // 4)))
    periods = {name: overrides.pop(name, max(steps_per_call, (steps // count) // steps_per_call
                                             * steps_per_call))
               for name, count in (("eval_every", 10), ("checkpoint_every", 5))}
    overrides.setdefault("ema_decay", defaults["ema_decay"])
    return TrainConfig(model=model, steps=steps,
                       batch_size=defaults["batch_size"] if batch_size is None else batch_size,
                       learning_rate=defaults["learning_rate"] if learning_rate is None else learning_rate,
                       warmup_steps=min(500, steps // 10), steps_per_call=steps_per_call,
                       **periods, **overrides).validate()


def collect_demos(task: str, num_episodes: int, seed: int, out: Any = None,
                  progress: bool = True) -> Dataset:
    """Demonstrations of `task` by the suite's scripted expert (`a3_jax.data.collect`).

    Args:
      task: a task name of `a3_jax.envs`.
      num_episodes: episodes to roll out.
      seed: seed of the rollouts' key.
      out: directory to save the dataset in (`a3_jax.dataset/1` format), or None.
      progress: show the collection's progress bar.
    """
    from a3_jax import data, envs
    from a3_jax.envs import experts

    env = envs.make(task)
    return data.collect(env, experts.make(env), num_episodes, jax.random.key(seed), out=out,
                        progress=progress)


def train_policy(tasks: Sequence[str] | None, *, out: Any, steps: int | None = None,
                 data_dirs: Sequence[Any] | None = None, model_preset: str = "small",
                 seed: int = 0, num_episodes: int = 200, batch_size: int | None = None,
                 horizon: int | None = None, progress: bool = True, resume: bool = True,
                 policy_dir: Any = None, config: TrainConfig | None = None,
                 record: dict[str, Any] | None = None, until_step: int | None = None,
                 data_sources: Sequence[str] | None = None) -> tuple[pathlib.Path, dict[str, Any]]:
    """Trains one policy on one task or several, and exports it.

    Layout under `out`: `data/<task>/` (collected datasets), `checkpoints/` (training state, resumed
    if present), `policy/` (the exported policy with `training.json`) unless `policy_dir` is given.

    Args:
      tasks: task names; None takes them from the datasets in `data_dirs`.
      out: the run directory.
      steps, batch_size, horizon: override the preset's training defaults.
      data_dirs: one dataset directory per task; None collects `num_episodes` with the expert.
      model_preset: `tiny`, `small` or `large`.
      seed: seed of both the data collection and the training key.
      num_episodes: episodes to collect per task (≥ 1) when `data_dirs` is None.
      progress: show the progress bars of collection and training.
      config: a complete `TrainConfig` to use instead of the preset's (then steps etc. are ignored).
      policy_dir: where to export the policy (default `out/policy`); replaced if it exists.
      record: extra entries for training.json (e.g. the command that ran).
      data_sources: how each of `data_dirs` was made, for training.json's `data[].source`
        (default: the directory's path).
      until_step: stop the run early, at the first call boundary at or after this step (`fit`'s
        `until_step`), and export the policy of that step: an early checkpoint of the run `config`
        describes (its learning-rate schedule spans all `config.steps`). training.json's `steps`
        is the step reached, `train_config.steps` the run's length.

    Returns:
      `(policy directory, metrics of fit)`.
    """
    out = pathlib.Path(out)
    if not isinstance(num_episodes, int) or num_episodes < 1:
        raise ValueError(f"num_episodes must be a positive int, got {num_episodes!r}")
    if data_dirs:
        datasets = [as_dataset(d) for d in data_dirs]
        if tasks and len(tasks) != len(datasets):
            raise ValueError(f"{len(tasks)} tasks but {len(datasets)} dataset directories")
        sources = list(data_sources or [str(pathlib.Path(d).absolute()) for d in data_dirs])
    else:
        if not tasks:
            raise ValueError("name the task(s) to train on, or pass dataset directories")
        # A dataset collected by an earlier (interrupted) run of the same `out` is reused.
        datasets = [as_dataset(out / "data" / task) if (out / "data" / task / "meta.json").is_file()
                    else collect_demos(task, num_episodes, seed + i, out / "data" / task, progress)
                    for i, task in enumerate(tasks)]
        sources = [f"collected by the scripted expert, {num_episodes} episodes, seed {seed + i}"
                   for i in range(len(tasks))]
    if tasks:  # the names the policy's tasks are known by follow the command line
        datasets = [d._replace(meta={**d.meta, "task": t}) for d, t in zip(datasets, tasks)]
    config = config or make_config(model_preset, steps=steps, batch_size=batch_size, horizon=horizon)
    tic = time.perf_counter()
    params, metrics = fit(config, datasets, jax.random.key(seed), checkpoint_dir=out / "checkpoints",
                          resume=resume, progress=progress, until_step=until_step)
    wall = time.perf_counter() - tic
    meta0 = datasets[0].meta
    model = metrics["model"]
    gripper_dims = int(meta0.get("gripper_dims", 1))
    scale = calibrate_mode_scale(model, params, datasets, gripper_dims, jax.random.fold_in(
        jax.random.key(seed), 1))
    directory = save_policy(policy_dir or out / "policy", model, params, overwrite=True,
                            tasks=metrics["tasks"], datasets=metrics["datasets"],
                            gripper_dims=gripper_dims, action_scale=meta0.get("action_scale"),
                            control_dt=meta0.get("control_dt"), mode_scale=scale,
                            default_horizon=default_horizon(model.horizon))
    record = {
        **(record or {}),
        "tasks": metrics["tasks"], "steps": metrics["step"], "seed": seed,
        "data": [{**ident, "source": src} for ident, src in zip(metrics["datasets"], sources)],
        "num_train_samples": metrics["num_train_samples"],
        "num_val_samples": metrics["num_val_samples"],
        "final_train_loss": metrics["final_train_loss"], "final_val_loss": metrics["final_val_loss"],
        "history": metrics["history"], "wall_time_s": wall,
        "samples_per_second": metrics["samples_per_second"],
        "num_parameters": metrics["num_parameters"],
        "train_config": metrics["config"].to_dict(),
        "meta": provenance(),
    }
    write_json(directory / TRAINING_JSON, record)
    return directory, metrics


def default_horizon(horizon: int) -> int:
    """The execution horizon a policy declares in advance (the paper's "Original"): H/2, at least 1."""
    return max(1, horizon // 2)


def calibrate_mode_scale(model, params, datasets: Sequence[Dataset], gripper_dims: int, key,
                         num_obs: int = 256) -> float:
    """A³'s mode scale for a trained policy (`a3_jax.calibrate`) on `num_obs` observations spread
    evenly over the datasets' rows, each zero-padded to the model's obs_dim and tagged with its task id."""
    import numpy as np

    from a3_jax import calibrate
    from a3_jax.config import A3Config
    from a3_jax.models.policy import make_policy

    per_task = max(1, num_obs // len(datasets))
    states, tasks = [], []
    for task_id, demos in enumerate(datasets):
        rows = np.linspace(0, len(demos.obs) - 1, per_task).astype(int)
        states.append(np.pad(demos.obs[rows], ((0, 0), (0, model.obs_dim - demos.obs.shape[1]))))
        tasks.append(np.full((len(rows),), task_id, np.int32))
    observations = {"state": np.concatenate(states).astype(np.float32), "task": np.concatenate(tasks)}
    return calibrate.mode_scale(make_policy(model), params, observations, key,
                                A3Config(gripper_dims=gripper_dims))


def suite_tasks() -> list[str]:
    """The nominal tasks of the MJX suite; their dynamic variants are served by the same policies."""
    from a3_jax import envs

    return list(envs.nominal_names())


BASELINE_KINDS = ("moh", "adahorizon", "weak")
"""The retrained variants of a reference policy that the baselines read (`baseline_recipe`)."""
DISCRETE_BINS = 256
"""Bins per action dimension of the AdaHorizon variant's discrete head (OpenVLA-style tokens)."""
WEAK_FRACTION = 0.05
"""The weak variant (BID's weaker policy) stops at this fraction of the reference run's steps."""


def moh_horizons(horizon: int, count: int = 5) -> tuple[int, ...]:
    """`count` evenly spaced horizons ending at H, `round(H·i/count)` for i = 1 … count (duplicates
    dropped): (2, 4, 6, 8, 10) for H = 10, MoH's 3, 6, …, 30 for H = 30 and count 10."""
    return tuple(sorted({max(1, round(horizon * i / count)) for i in range(1, count + 1)}))


def reference_recipe(record: dict[str, Any]) -> dict[str, Any]:
    """What a reference policy's training.json says of how it was trained, to train its variants
    the same way: `{"config": TrainConfig, "num_episodes", "seed", "content_hashes", "tasks"}`."""
    try:
        config = TrainConfig.from_dict(record["train_config"])
        data = record["data"]
        return {"config": config, "num_episodes": int(data[0]["num_episodes"]), "seed": int(record["seed"]),
                "content_hashes": [d["content_hash"] for d in data], "tasks": list(record["tasks"])}
    except (KeyError, IndexError, TypeError, ValueError) as error:
        raise ValueError(f"not a training record with train_config, data and seed: {error}") from None


def shortened(config: TrainConfig, steps: int | None = None, batch_size: int | None = None
              ) -> tuple[TrainConfig, dict[str, int]]:
    """`config` with fewer steps or another batch (smoke runs of a reference's recipe), its calls,
    evaluations and checkpoints every `min(steps_per_call, steps)` steps and warm-up at most a tenth;
    returns it and the overrides given (for the training record). None keeps the reference's."""
    overrides = {k: v for k, v in (("steps", steps), ("batch_size", batch_size)) if v is not None}
    if not overrides:
        return config, overrides
    steps = overrides.get("steps", config.steps)
    call = min(config.steps_per_call, steps)
    return dataclasses.replace(config, **overrides, steps_per_call=call, eval_every=call, checkpoint_every=call,
                               warmup_steps=min(config.warmup_steps, steps // 10)).validate(), overrides


def baseline_recipe(config: TrainConfig, kind: str, *, horizons: tuple[int, ...] | None = None,
                    weak_fraction: float = WEAK_FRACTION) -> tuple[TrainConfig, int | None]:
    """The `TrainConfig` of a baseline variant of the run `config`, and the step to stop it at.

    `moh`: the same run of a model with `ModelConfig.horizons` (default `moh_horizons(H)`);
    `adahorizon`: of a model with a `DISCRETE_BINS`-bin discrete head; `weak`: the very same run,
    stopped at `round(weak_fraction · steps)` rounded up to a call boundary (an early checkpoint of
    the reference run, BID's weaker policy; its `eval_every` is set to that step, so the record has
    a validation loss there, which changes nothing the run computes). Data, steps, batch, schedule
    and seed are the reference's in every case.
    """
    if kind == "moh":
        model = dataclasses.replace(config.model, horizons=horizons or moh_horizons(config.model.horizon))
        return dataclasses.replace(config, model=model.validate(require_complete=False)), None
    if kind == "adahorizon":
        return dataclasses.replace(config, model=dataclasses.replace(config.model, action_bins=DISCRETE_BINS)), None
    if kind == "weak":
        if not 0 < weak_fraction < 1:
            raise ValueError(f"weak_fraction must be in (0, 1), got {weak_fraction}")
        target = max(1, round(weak_fraction * config.steps))
        until = -(-target // config.steps_per_call) * config.steps_per_call
        return dataclasses.replace(config, eval_every=until), until
    raise ValueError(f"unknown baseline kind {kind!r}; choose from {', '.join(BASELINE_KINDS)}")
