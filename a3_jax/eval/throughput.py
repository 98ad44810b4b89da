"""Evaluation throughput: whole-episode rollouts with the policy in the loop, timed.

By batch size, on one device (`batch_throughput`): every (strategy, N) rollout is compiled ahead of
time, in parallel threads (`compile_evaluation`: tracing holds the GIL, compiling does not), then
each is timed on one run, one at a time with the device to itself (`time_evaluation`). A row
reports simulated env-steps/s (N·T per wall second), executed env-steps/s (steps of still-running
episodes), decisions/s, and the harness's waste `spent/needed` of policy lanes (decisions are
served in batches of `capacity`; 1.0 = no padding).

Over devices (`device_scaling`): the sharded harness on the first n devices, n = 1, 2, 4, …, at a
fixed total batch and at a fixed per-device batch; the scaling efficiency is
`episodes/s(n) / (n · episodes/s(1))` (1.0 = linear), and at a fixed total batch the same
environments run on every device count, so each row says whether its per-episode results equal the
fewer-device run's.
"""

import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, NamedTuple

import jax
import numpy as np
from tqdm.auto import tqdm

from a3_jax import strategies
from a3_jax.eval.rollout import compiled_rollout, initial_states
from a3_jax.eval.sharding import env_mesh, gather, sharded_rollout
from a3_jax.eval.tasks import TaskSetup


class CompiledEvaluation(NamedTuple):
    """One whole-episode rollout of `num_envs` environments under `strategy`, compiled ahead of time."""

    strategy: strategies.Strategy
    num_envs: int
    capacity: int | None  # decisions per policy batch (None: the harness's default, N/32)
    run: Callable  # compiled: (params, key, env_ids (N,), episode_ids (N,), strategy_state) -> Rollout
    state: Any  # the strategy's initial state, leaves (N, …)
    compile_s: float  # seconds spent lowering and compiling
    memory_bytes: int  # XLA's peak device memory of the program (its buffer assignment: arguments,
    # outputs and temporaries live at once), known before it runs


def compile_evaluation(setup: TaskSetup, strategy: strategies.Strategy, num_envs: int,
                       capacity: int | None = None) -> CompiledEvaluation:
    """Lowers and compiles one rollout of `setup`'s task and policy; runs nothing on the device."""
    ids = np.arange(num_envs, dtype=np.int32)
    state = initial_states(strategy, num_envs)
    start = time.perf_counter()
    run = compiled_rollout(setup.env, strategy, num_envs, capacity, setup.observe).lower(
        setup.params, jax.random.key(0), ids, ids, state).compile()
    seconds = time.perf_counter() - start
    return CompiledEvaluation(strategy, num_envs, capacity, run, state, seconds, peak_memory_bytes(run))


def peak_memory_bytes(program) -> int:
    """XLA's peak device memory of a compiled program, bytes (`memory_analysis().peak_memory_in_bytes`,
    or arguments + outputs + temporaries − aliased where a backend leaves the peak at 0)."""
    stats = program.memory_analysis()
    return int(stats.peak_memory_in_bytes or stats.argument_size_in_bytes + stats.output_size_in_bytes
               + stats.temp_size_in_bytes - stats.alias_size_in_bytes)


def time_evaluation(setup: TaskSetup, compiled: CompiledEvaluation) -> dict:
    """Times one run of a compiled rollout (compiling happened ahead of time; the run includes only
    first-execution kernel loading and allocation, milliseconds against seconds).

    Returns a row: strategy (its name), num_envs, capacity, episode_steps (T), compile_s, wall_s,
    sim_steps_per_s, executed_steps_per_s, decisions_per_s (per wall second), success_rate,
    mean_horizon (actions per decision), spent and needed (policy lanes), waste (spent/needed),
    memory_mib (the program's peak device memory) and memory_mib_per_1000_envs.
    """
    ids = np.arange(compiled.num_envs, dtype=np.int32)
    start = time.perf_counter()
    out = jax.block_until_ready(compiled.run(setup.params, jax.random.key(1), ids, ids, compiled.state))
    wall = time.perf_counter() - start
    steps = setup.env.episode_length
    executed = int(np.sum(out.stats.steps))
    decisions = int(np.sum(out.stats.decisions))
    return {"strategy": compiled.strategy.name, "num_envs": compiled.num_envs,
            "capacity": compiled.capacity, "episode_steps": steps, "compile_s": compiled.compile_s,
            "wall_s": wall, "sim_steps_per_s": compiled.num_envs * steps / wall,
            "executed_steps_per_s": executed / wall, "decisions_per_s": decisions / wall,
            "success_rate": float(np.mean(out.stats.success)),
            "mean_horizon": float(np.sum(out.stats.horizon_sum)) / max(decisions, 1),
            "spent": int(out.spent), "needed": int(out.needed),
            "waste": int(out.spent) / max(int(out.needed), 1),
            "memory_mib": compiled.memory_bytes / 2 ** 20,
            "memory_mib_per_1000_envs": compiled.memory_bytes / 2 ** 20 * 1000 / compiled.num_envs}


def batch_throughput(setup: TaskSetup, values: list[strategies.Strategy], batch_sizes: list[int], *,
                     capacity: int | None = None, compile_workers: int = 1,
                     on_row: Callable[[dict], None] | None = None, progress: bool = False) -> list[dict]:
    """`time_evaluation` rows of every strategy of `values` at every batch size, size-major (a run
    cut short has the small sizes). All rollouts compile first, in `compile_workers` threads;
    `on_row(row)` is called after each timing (e.g. to rewrite the results file); `progress`: tqdm
    bars over the compilations, then the timings."""
    configs = [(value, n) for n in batch_sizes for value in values]
    with ThreadPoolExecutor(max(1, compile_workers)) as pool:
        compiled = list(tqdm(pool.map(lambda c: compile_evaluation(setup, *c, capacity), configs),
                             total=len(configs), desc="compile", unit="rollout", disable=not progress))
    rows = []
    for c in tqdm(compiled, desc="eval throughput", unit="rollout", disable=not progress):
        rows.append(time_evaluation(setup, c))
        if on_row is not None:
            on_row(rows[-1])
    return rows


def merge_rows(previous: list[dict], rows: list[dict], names: list[str]) -> list[dict]:
    """`rows` with the `previous` rows of other (strategy, num_envs) pairs, sorted by N then by the
    strategy's place in `names` (strategies not in it last), so a sweep can span several calls."""
    measured = {(r["strategy"], r["num_envs"]) for r in rows}
    kept = [r for r in previous if (r["strategy"], r["num_envs"]) not in measured]

    def order(row):
        name = row["strategy"]
        return row["num_envs"], names.index(name) if name in names else len(names)

    return sorted(kept + rows, key=order)


def _timed_sharded(setup: TaskSetup, strategy, num_envs: int, mesh) -> tuple[Any, float, float]:
    """(the run's episode stats, its wall seconds, the first run's seconds: compile included)."""
    def once(seed):
        return gather(sharded_rollout(setup.env, strategy, setup.params, jax.random.key(seed), num_envs,
                                      mesh=mesh, observe=setup.observe))

    start = time.perf_counter()
    once(0)
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    out = once(1)
    return out.stats, time.perf_counter() - start, compile_s


def device_scaling(setup: TaskSetup, values: list[strategies.Strategy], device_counts: list[int], *,
                   total: int, per_device: int, on_row: Callable[[dict], None] | None = None,
                   progress: bool = False) -> list[dict]:
    """For each strategy, mode (`fixed_total`: `total` environments; `fixed_per_device`:
    `per_device · n`) and device count n (the first n of `jax.devices()`): a compiled-then-timed
    sharded rollout on fresh episodes.

    Returns rows: strategy, mode, devices, num_envs, wall_s, compile_s (first run, compile
    included), episodes_per_s, env_steps_per_s, success_rate, efficiency (against the first device
    count of the same strategy and mode), and, where the same N ran on fewer devices before,
    equal_to_fewer_devices (every per-episode statistic identical). `on_row(row)` after each;
    `progress`: a tqdm bar over the rows.
    """
    if any(n > jax.device_count() for n in device_counts):
        raise ValueError(f"device counts {device_counts}: only {jax.device_count()} devices here")
    modes = (("fixed_total", lambda n: total), ("fixed_per_device", lambda n: per_device * n))
    rows, reference = [], {}
    bar = tqdm(total=len(values) * len(modes) * len(device_counts), desc="eval scaling", unit="rollout",
               disable=not progress)
    with bar:
        for strategy in values:
            name, base = strategy.name, {}
            for mode, size_of in modes:
                for n in device_counts:
                    num_envs = size_of(n)
                    stats, wall, compile_s = _timed_sharded(setup, strategy, num_envs,
                                                            env_mesh(jax.devices()[:n]))
                    row = {"strategy": name, "mode": mode, "devices": n, "num_envs": num_envs,
                           "wall_s": wall, "compile_s": compile_s, "episodes_per_s": num_envs / wall,
                           "env_steps_per_s": setup.env.episode_length * num_envs / wall,
                           "success_rate": float(np.mean(stats.success))}
                    base.setdefault(mode, (n, row["episodes_per_s"]))
                    first_n, first_rate = base[mode]
                    row["efficiency"] = row["episodes_per_s"] * first_n / (n * first_rate)
                    if (name, num_envs) in reference:  # the same envs on fewer devices
                        row["equal_to_fewer_devices"] = all(
                            np.array_equal(a, b) for a, b in zip(reference[name, num_envs], stats))
                    reference.setdefault((name, num_envs), stats)
                    rows.append(row)
                    bar.update()
                    if on_row is not None:
                        on_row(row)
    return rows
