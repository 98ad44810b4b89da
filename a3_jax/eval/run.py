"""`a3 eval` and `a3 demo` as library calls: evaluate a task, print the table, write the files."""

from pathlib import Path

import jax

from a3_jax import integrity, models, strategies
from a3_jax.eval import evaluate as evaluation
from a3_jax.eval import delay as delays
from a3_jax.eval import processes, results, units
from a3_jax.eval.tasks import TaskSetup, load_task
from a3_jax.provenance import KEYS as PROVENANCE_KEYS, provenance


def results_name(task: str, specs: list[str], perturb: str | None, delay: int = 0) -> str:
    """A file stem naming what was run from the strategy names as given, e.g.
    `push_dynamic__noise-0.02__a3+fixed-grid`, `stack__delay-2__a3+rtc:5` (an inference delay)."""
    parts = [task] + ([perturb] if perturb else []) + ([f"delay-{delay}"] if delay else []) + ["+".join(specs)]
    return "__".join(results.file_safe(p) for p in parts)


def results_paths(out_dir: str | Path, task: str, specs: list[str], perturb: str | None = None) -> list[Path]:
    """The results files holding `task`'s `specs` under the perturbation `perturb` (None: none; they
    may not exist): the file of all of them together (`TASK__A+B.json`, `TASK__noise-0.02__A+B.json`)
    if there is one; else, spec by spec, its own file (`TASK__A.json`, e.g. run as parallel
    processes), or else another of the task's files whose name shows it ran the spec among others
    (`TASK__C+A.json`: a group of baselines beside the main table's file), or else the spec's own
    path, missing. Files of another perturbation, or with an inference delay, are never taken."""
    out = Path(out_dir)
    together = out / f"{results_name(task, specs, perturb)}.json"
    if together.exists():
        return [together]
    groups = _strategy_groups(out, task, perturb)
    paths = []
    for spec in specs:
        own = out / f"{results_name(task, [spec], perturb)}.json"
        path = own if own.exists() else next((p for p, ran in groups.items() if results.file_safe(spec) in ran), own)
        if path not in paths:
            paths.append(path)
    return paths


def _strategy_groups(out: Path, task: str, perturb: str | None) -> dict[Path, list[str]]:
    """Each results file of `task` under `out` with exactly the perturbation `perturb` and no delay →
    the (file-safe) strategy names its name lists."""
    stem = "".join(f"{results.file_safe(part)}__" for part in (task, perturb) if part)
    groups = {}
    for path in sorted(out.glob(f"{stem}*.json")):
        names = path.stem[len(stem):]
        if "__" not in names:  # a run of another perturbation, or delayed, has one more part
            groups[path] = names.split("+")
    return groups


def table_tasks(text: str | None) -> list[str] | None:
    """A table script's `--tasks`: None or "" → None (the MJX suite's, `results_present`'s default);
    `mt10` → MetaWorld's ten, qualified (`metaworld/reach-v3`, …); else the comma-separated names."""
    if not text:
        return None
    from a3_jax.metaworld.tasks import MT10, MT10_NAME, qualified

    return [qualified(n) for n in MT10] if text == MT10_NAME else text.split(",")


def results_present(out_dir: str | Path, specs: list[str], tasks: list[str] | None = None,
                    perturb: str | None = None) -> tuple[dict[str, list[dict]], dict]:
    """The rows of every task's `specs` under `out_dir`, so a table can be built over several runs,
    and their provenance merged (`merged_meta`).

    `tasks`: the tasks to look for, in table order; None: the MJX suite's, in registry order. A
    task's rows come from its `results_paths` (a strategy's row found in two files: the first's); a
    task that lacks any of them is left out. A row from a file whose meta names another policy than
    the task's first file carries `"policy"`. Every file's meta is returned merged (a table built from
    runs of two dates shows both), and each task's first file's under `info["tasks"][task]` (its
    policy's `default_horizon` among them). `perturb`: the observation perturbation the runs were
    under (`a3 eval --perturb`; None: unperturbed runs), as `results_paths` reads it. ValueError when
    a task's files differ in episode count, seed or perturbation (their rows would not pair).
    """
    if tasks is None:
        from a3_jax import envs

        tasks = envs.names()
    per_task, metas, every_meta = {}, {}, []
    for task in tasks:
        paths = results_paths(out_dir, task, specs, perturb)
        if not all(path.exists() for path in paths):
            continue
        files = [results.read(path) for path in paths]
        _check_same_episodes(task, [path.name for path in paths], [f["meta"] for f in files])
        rows, policy = {}, files[0]["meta"].get("policy")
        for f in files:  # a row from a run of another policy (a baseline's own model) says so
            other = f["meta"].get("policy")
            for row in f["rows"]:
                rows.setdefault(row["strategy"], row if other == policy else {**row, "policy": other})
        per_task[task] = list(rows.values())
        metas[task] = files[0]["meta"]
        every_meta += [f["meta"] for f in files]
    info = merged_meta(every_meta)
    info["tasks"] = metas
    return per_task, info


def _check_same_episodes(task: str, labels: list[str], metas: list[dict]) -> None:
    """ValueError when two of a task's files (named by `labels` in the message) were not run on the
    same episodes: their task, episode count, seed or perturbation differ (a key a file lacks is not
    compared), so their rows cannot be paired."""
    for key in ("task", "episodes", "seed", "perturb"):
        given = [(label, str(m[key])) for label, m in zip(labels, metas) if key in m]
        if len({value for _, value in given}) > 1:
            raise ValueError(f"{task}: the results files are not of the same episodes ({key}: "
                             + ", ".join(f"{label} {value}" for label, value in given) + ")")


def paired_methods(methods: list[tuple[str, str]], tasks: list[str] | None = None,
                   perturb: str | None = None) -> tuple[dict[str, list[dict]], dict]:
    """Methods from several results directories on the same episodes, task by task, so that runs
    of different policies (a baseline's own model) can be tested pairwise.

    Args:
      methods: `(directory, strategy)` pairs, the reference first; each row comes from the
        directory's file for that strategy (`results_present`).
      tasks: as in `results_present`.
      perturb: the observation perturbation of the runs to pair (None: unperturbed), as in
        `results_present`.

    Returns:
      `({task: [row, …] in the order of methods, each with "policy" from its file's meta}, info)`
      over the tasks every method has, info as in `results_present`. ValueError when two files of a
      task are not of the same episodes (their task, perturbation, seed or episode count differ).
    """
    found = [results_present(directory, [spec], tasks, perturb) for directory, spec in methods]
    per_task, metas, used = {}, {}, []
    for task in [t for t in found[0][0] if all(t in rows for rows, _ in found)]:
        task_metas = [info["tasks"][task] for _, info in found]
        _check_same_episodes(task, [Path(directory).name for directory, _ in methods], task_metas)
        per_task[task] = []
        for (rows, _), (directory, spec), meta in zip(found, methods, task_metas):
            row = next((r for r in rows[task] if r["strategy"] == spec), None)
            if row is None:
                raise ValueError(f"{task}: no {spec!r} row in {directory}'s file (it has "
                                 f"{[r['strategy'] for r in rows[task]]})")
            per_task[task].append({**row, "policy": meta.get("policy")})
        metas[task] = task_metas[0]
        used += task_metas
    info = merged_meta(used)
    info["tasks"] = metas
    return per_task, info


def merged_meta(metas: list[dict]) -> dict:
    """One provenance line for a table built from several results files: for every provenance key
    (`a3_jax.provenance.KEYS`) and the episode count, the distinct values joined with " / " ("?"
    where a file lacks the key), and the date range. Taken from the files, not from the machine that
    builds the table."""

    def distinct(key):
        return " / ".join(dict.fromkeys(str(m.get(key, "?")) for m in metas)) or "?"

    dates = sorted(m.get("date", "?") for m in metas) or ["?"]
    merged = {key: distinct(key) for key in (*PROVENANCE_KEYS, "episodes") if key != "date"}
    return {**merged, "date": dates[0] if dates[0] == dates[-1] else f"{dates[0]} … {dates[-1]}"}


def check_weak_policy(strategy, policy_name: str) -> None:
    """A BID strategy's weak policy (loaded by name) must read the observations the task's policy
    reads: trained on the same tasks, in the same order (the task id is part of the observation).
    ValueError otherwise; strategies without a named weak policy pass."""
    weak = getattr(strategy, "weak", None)
    if not isinstance(weak, strategies.WeakPolicy) or weak.name is None:
        return
    from a3_jax import models

    want, got = models.info(policy_name).get("tasks", []), models.info(weak.name).get("tasks", [])
    if want != got:
        raise ValueError(f"{strategy.name}: the weak policy {weak.name!r} was trained on tasks {got}, "
                         f"the policy {policy_name!r} on {want}; BID needs the same tasks in the same "
                         "order (e.g. an early checkpoint of the same training run)")


def prepare(task: str, specs: list[str], *, policy: str | None = None, perturb: str | None = None,
            delay: int = 0) -> tuple[TaskSetup, list[strategies.Strategy]]:
    """`task`'s setup (`load_task`) and the strategy values `specs` name for its policy; bad task,
    policy, perturbation or strategy names, and strategies that cannot run under `delay`, raise
    `ValueError` (or `CheckpointError`) here, before anything compiles."""
    setup = load_task(task, policy=policy, perturb=perturb)
    names = strategies.expand(specs, setup.policy)  # `ablation`: the paper's Table 3 rows
    values = [strategies.parse(name, setup.policy) for name in names]
    for value in values:
        check_weak_policy(value, setup.policy_name)
        delays.check(value, delay)
    return setup, values


def evaluate_tasks(tasks: list[str], specs: list[str], *, policy: str | None = None,
                   perturb: str | None = None, distributed: bool | dict = False, delay: int = 0,
                   **kwargs) -> list[Path]:
    """`evaluate_task` for each of `tasks` in turn (one results file each), every name checked
    (`prepare`) before the first task runs; returns the JSON paths. `distributed`: as
    `evaluate_task`'s."""
    processes.initialize(distributed)  # once, before anything touches a device
    for task in tasks:
        prepare(task, specs, policy=policy, perturb=perturb, delay=delay)
    return [evaluate_task(task, specs, policy=policy, perturb=perturb, delay=delay, **kwargs)
            for task in tasks]


def evaluate_task(task: str, specs: list[str], *, episodes: int, seed: int = 0,
                  perturb: str | None = None, policy: str | None = None, capacity: int | None = None,
                  out_dir: str | Path = "a3_results", timing: bool = True, distributed: bool | dict = False,
                  trace_envs: int = 4, block_episodes: int | None = None, progress=print,
                  progress_bar: bool = False, delay: int = 0) -> Path:
    """Evaluates the strategies named `specs` on `task` with its bundled policy; prints the table;
    returns the JSON path, named by `results_name(task, specs, perturb, delay)`.

    The names (`a3_jax.strategies.spec`: `a3`, `a3:num_steps=5`, `fixed:5`, `fixed-grid`,
    `ensemble`, `bid:weak=NAME`, …) are parsed here, once; `ablation` stands for the paper's Table 3
    rows (`strategies.ablation_specs`; the file is named by the names as given, its rows and
    `meta["strategies"]` hold the rows' names). Bad task, strategy or policy names, and a BID weak
    policy trained on other tasks (`check_weak_policy`), raise `ValueError` naming the valid
    choices before anything runs. Crash-safe: each finished unit (a strategy, or a block of
    `block_episodes` of its episodes) is kept in `NAME.partial/` beside the results file
    (`a3_jax.eval.units`), and rerunning the same command resumes from them (other settings are
    refused, naming what differs); the results file is written atomically at the end and the
    units deleted. `delay` d > 0: every strategy under an inference delay of d control steps
    (`a3_jax.eval.delay`); the rows and the meta record it as `delay`.

    `distributed` makes this process one of a multi-process run (`a3_jax.eval.processes.initialize`:
    True for what JAX detects from a cluster's environment, or `jax.distributed.initialize`'s
    keyword arguments); every process runs the same call, the environments are sharded over all
    their devices, and process 0 alone writes the files (the others return the same path).
    """
    processes.initialize(distributed)
    if episodes < 1:
        raise ValueError(f"episodes must be ≥ 1, got {episodes}")
    setup, values = prepare(task, specs, policy=policy, perturb=perturb, delay=delay)  # fails before any compilation
    path = Path(out_dir) / f"{results_name(task, specs, perturb, delay)}.json"
    policy_identity = {"policy": setup.policy_name,
                       "policy_digest": integrity.digest(models.info(setup.policy_name))}
    return evaluate_setup(setup, values, path, episodes=episodes, seed=seed, capacity=capacity,
                          timing=timing, trace_envs=trace_envs, block_episodes=block_episodes,
                          fields={"task": task, "perturb": perturb or "", **({"delay": delay} if delay else {})},
                          settings={"seed": seed, **policy_identity}, progress=progress,
                          progress_bar=progress_bar, delay=delay)


def evaluate_setup(setup: TaskSetup, values: list, path: str | Path, *, episodes: int, seed: int = 0,
                   capacity: int | None = None, timing: bool = True, trace_envs: int = 4,
                   block_episodes: int | None = None, fields: dict | None = None,
                   settings: dict | None = None, progress=print,
                   progress_bar: bool = False, delay: int = 0) -> Path:
    """`evaluate_task` once the task is loaded and the strategies parsed: every strategy value on
    `setup`'s environment and policy, resumable from `units.partial_dir(path)`; prints the table,
    writes the results file `path` (and its CSV) atomically, deletes the finished units; returns
    `path`. `settings` (e.g. the policy's identity) join `evaluate`'s own in what a resumed run
    must match, and the results file's meta (so a file names the exact weights it measured).
    `progress_bar`, `delay`: as `evaluate`'s. In a multi-process run only process 0 writes and
    deletes files (`a3_jax.eval.processes`).
    """
    fields = fields or {}
    path = Path(path)
    partial = units.partial_dir(path)
    rows, traces, timings = evaluation.evaluate(
        setup.env, setup.params, values, episodes=episodes, key=jax.random.key(seed),
        observe=setup.observe, capacity=capacity, trace_envs=trace_envs, time_decisions=timing,
        fields=fields, block_episodes=block_episodes, resume_dir=partial, settings=settings,
        progress=progress, progress_bar=progress_bar, delay=delay)
    progress(results.table(rows))
    best = evaluation.best_fixed(rows)
    if best is not None:
        progress(f"best fixed horizon: {best['strategy']} ({100 * best['success_rate']:.1f} %)")
    meta = provenance(**{**(settings or {}), **fields, "policy": setup.policy_name, "seed": seed,
                         "episodes": episodes, "horizon": setup.policy.horizon,
                         "default_horizon": getattr(setup.policy, "default_horizon", None),
                         "mode_scale": getattr(setup.policy, "mode_scale", None),
                         "strategies": [v.name for v in values], "wall_s": timings})
    if processes.is_writer():
        results.write(path, meta, rows, traces)
        units.discard(partial)
    return path
