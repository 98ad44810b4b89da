"""Evaluate commitment strategies on an environment: rollouts, summaries, traces, timings.

`evaluate` is what `a3 eval`, `a3 demo` and the benchmarks call, with strategy values (names are
parsed at the edges, `a3_jax.strategies.spec`). Every strategy plays the same episodes (episode e
is reset from the same key). The fixed-horizon grid, `Fixed(policy, None)`, runs as one rollout:
environment i plays episode i // H with l = 1 + (i mod H), so the grid compiles once and every l
sees the same `episodes` episodes as every other strategy.

With `resume_dir`, each finished unit (a block of `block_episodes` episodes of one strategy; by
default all of them) is written there atomically as it finishes (`a3_jax.eval.units`), and a rerun
with the same settings takes the finished units from it instead of recomputing them: its rows and
traces are identical to an uninterrupted run's. Blocks play the same episodes with the same
environment ids as one rollout would (randomness is a function of the ids), so the per-episode
results do not depend on `block_episodes`; only `spent`/`needed` (the capacity is per block) and
what is traced (the first block's first `trace_envs` environments) do.

Run as several processes (`a3_jax.eval.processes`), every process calls `evaluate` alike and gets
the same rows; only process 0 writes units.

With `delay` d > 0 every strategy runs under an inference delay of d control steps
(`a3_jax.eval.delay`): the robot's, not a strategy's, so one evaluation compares them all at the
same d on the same episodes.
"""

import time
from typing import Any, Callable, Sequence

import jax
import numpy as np
from tqdm.auto import tqdm

from a3_jax import provenance
from a3_jax.eval import delay as delays
from a3_jax.eval import processes, results
from a3_jax.eval.latency import decision_latency
from a3_jax.eval.rollout import EpisodeStats, rollout
from a3_jax.eval.units import Unit, UnitStore
from a3_jax.eval.sharding import gather, sharded_rollout
from a3_jax.strategies import Fixed, Strategy, grid_states


def _run(env, strategy, params, key, num_envs, state, episode_ids, env_ids, *, sharded, **kwargs):
    if sharded and jax.device_count() > 1 and num_envs % jax.device_count() == 0:
        out = sharded_rollout(env, strategy, params, key, num_envs, strategy_state=state,
                              episode_ids=episode_ids, env_ids=env_ids, **kwargs)
    else:
        out = rollout(env, strategy, params, key, num_envs, strategy_state=state,
                      episode_ids=episode_ids, env_ids=env_ids, **kwargs)
    return gather(out)


def blocks(episodes: int, block_episodes: int | None) -> list[tuple[int, int]]:
    """The episode ranges `[start, stop)` of the units: blocks of `block_episodes` (the last one
    shorter), or one block of all `episodes` for None."""
    size = episodes if block_episodes is None else int(block_episodes)
    if size < 1:
        raise ValueError(f"block_episodes must be ≥ 1 or None, got {block_episodes}")
    return [(start, min(start + size, episodes)) for start in range(0, episodes, size)]


def run_settings(strategies: Sequence[Strategy], *, episodes: int, key: jax.Array, capacity,
                 sharded: bool, trace_envs: int, time_decisions: bool, fields: dict,
                 block_episodes: int | None, delay: int = 0) -> dict:
    """What an evaluation's results depend on, beyond the caller's own settings (task, policy):
    the strategies' names, episodes and blocks, the key, the harness options (the inference delay
    where there is one, so stores written without delay stay resumable), and the code and machine
    (versions, backend, device, device count, XLA flags). A store of finished units is resumed only
    under equal settings (`UnitStore.open`)."""
    machine = provenance.provenance()
    return {"strategies": [s.name for s in strategies], "episodes": episodes,
            "block_episodes": block_episodes, "key": np.asarray(jax.random.key_data(key)).tolist(),
            "capacity": capacity, "sharded": sharded, "trace_envs": trace_envs,
            "time_decisions": time_decisions, "fields": fields, **({"delay": delay} if delay else {}),
            **{k: machine[k] for k in ("a3_jax", "jax", "jaxlib", "mujoco", "platform", "device",
                                       "device_count", "process_count", "xla_flags")}}


def is_grid(strategy: Strategy) -> bool:
    """`Fixed(policy, None)`: the fixed-horizon grid, every l = 1 … H in one rollout."""
    return isinstance(strategy, Fixed) and strategy.horizon is None


def evaluate(env, params, strategies: Sequence[Strategy], *, episodes: int, key: jax.Array,
             observe: Callable | None = None, capacity: int | None = None, sharded: bool = True,
             trace_envs: int = 4, time_decisions: bool = True, fields: dict | None = None,
             block_episodes: int | None = None, resume_dir=None, settings: dict | None = None,
             progress: Callable[[str], Any] = print, progress_bar: bool = False,
             delay: int = 0) -> tuple[list[dict], dict, dict]:
    """Evaluates each strategy on `episodes` episodes, the same episodes for all.

    Args:
      env: a suite environment (`reset`, `step`, `episode_length`).
      params: the policy's parameters (every strategy's `policy` takes them).
      strategies: strategy values, e.g. `A3(policy, A3Config())`, `Fixed(policy, 5)`, or
        `Fixed(policy, None)` for the grid (one row per l = 1 … H); from names, `strategies.parse`.
      episodes: episodes per strategy (per horizon for the grid).
      key: the evaluation key; every strategy sees the same episodes (same reset keys).
      observe: environment observation -> policy observation.
      capacity: decisions per policy batch (default: see `rollout.default_capacity`).
      sharded: split environments over all devices when there are several.
      trace_envs: environments whose per-step horizons and phases are kept (adaptive strategies).
      time_decisions: measure each strategy's per-decision latency at batch 1.
      fields: extra columns for every row (e.g. task, perturbation).
      block_episodes: episodes per unit of work (per rollout call); None: all of them.
      resume_dir: where finished units are written and, on a rerun, read from
        (`a3_jax.eval.units`); None: nothing is written.
      settings: the caller's settings the units also depend on (task, policy identity, …), checked
        with `run_settings` against those the directory was started with.
      progress: called with a line of text as each strategy finishes (its episodes, seconds and,
        for one strategy, its success and mean committed horizon).
      progress_bar: a tqdm bar over the episodes of every strategy (advanced per unit).
      delay: the inference delay d in control steps (`a3_jax.eval.delay`); 0: none.

    Returns:
      `(rows, traces, timings)`: summary rows (see `results.summarize`), traces by strategy name,
      and wall-clock seconds per strategy name (compile included; for resumed units, as measured
      when they were computed).

    Raises:
      ValueError: `resume_dir` holds units of an evaluation with other settings (every difference
        named), `block_episodes` < 1, or a strategy that cannot run under `delay`.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be ≥ 1, got {episodes}")
    for strategy in strategies:
        if isinstance(strategy, str):
            raise TypeError(f"evaluate takes strategy values, got the name {strategy!r}; "
                            "a3_jax.strategies.parse(name, policy) gives its value")
        delays.check(strategy, delay)
    rows, traces, timings = [], {}, {}
    fields = fields or {}
    ranges = blocks(episodes, block_episodes)
    store = None
    if resume_dir is not None:
        own = run_settings(strategies, episodes=episodes, key=key, capacity=capacity, sharded=sharded,
                           trace_envs=trace_envs, time_decisions=time_decisions, fields=fields,
                           block_episodes=block_episodes, delay=delay)
        store = UnitStore.open(resume_dir, {**(settings or {}), **own}, write=processes.is_writer())
    sample_obs = None
    total = episodes * sum(s.policy.horizon if is_grid(s) else 1 for s in strategies)
    with tqdm(total=total, unit="episode", disable=not progress_bar, desc="evaluate") as bar:
        for index, strategy in enumerate(strategies):
            grid, h, name = is_grid(strategy), strategy.policy.horizon, strategy.name
            per = h if grid else 1  # environments per episode
            parts, resumed = [], 0
            bar.set_description(name)
            for block, (first, stop) in enumerate(ranges):
                unit = None if store is None else store.load(index, name, block)
                if store is not None:  # every process must skip the same units
                    processes.agree(unit is not None, str(store.path(index, block)))
                if unit is not None:
                    parts.append(unit)
                    resumed += 1
                    bar.update((stop - first) * per)
                    continue
                num_envs = (stop - first) * per
                env_ids = first * per + np.arange(num_envs, dtype=np.int32)
                state = grid_states(h, num_envs)[0] if grid else None  # blocks start at multiples of H
                start = time.perf_counter()
                out = _run(env, strategy, params, key, num_envs, state, env_ids // per, env_ids,
                           sharded=sharded, capacity=capacity, observe=observe,
                           trace_envs=0 if grid or block else trace_envs, delay=delay)
                wall = time.perf_counter() - start
                traced = trace_envs and not grid and block == 0
                unit = Unit(out.stats, out.trace if traced else None, int(out.spent), int(out.needed),
                            wall, None)
                # The last block is saved once its latency is measured, after the strategy's line.
                if store is not None and processes.is_writer() and not (time_decisions and block == len(ranges) - 1):
                    store.save(index, name, block, unit)
                parts.append(unit)
                bar.update(num_envs)
            stats = EpisodeStats(*(np.concatenate([np.asarray(getattr(u.stats, f)) for u in parts])
                                   for f in EpisodeStats._fields))
            timings[name] = sum(u.wall_s for u in parts)
            spent, needed = sum(u.spent for u in parts), sum(u.needed for u in parts)
            waste = {"spent": spent, "needed": needed, "waste": spent / max(needed, 1)}
            summary = None if grid else results.summarize(stats, strategy, **fields)
            stopped = int(np.count_nonzero(stats.failure))
            outcome = "" if grid else f": {100 * summary['success_rate']:.1f} % success, l* {summary['mean_horizon']:.2f}"
            progress(f"{name}: {episodes * per} episodes in {timings[name]:.1f} s{outcome} "
                     f"(waste {waste['waste']:.2f})"
                     + (f"; {resumed} of {len(ranges)} blocks resumed" if resumed else "")
                     + (f"; {stopped} stopped: the policy emitted non-finite actions" if stopped else ""))
            if time_decisions and parts[-1].latency_s is None:  # timed after the line, so it shows early
                if sample_obs is None:
                    first_obs = env.reset(jax.random.key(0)).obs
                    sample_obs = first_obs if observe is None else observe(first_obs)
                latency = decision_latency(strategy, params, sample_obs, jax.random.key(1), delay=delay)
                parts[-1] = parts[-1]._replace(latency_s=latency)
                if store is not None and processes.is_writer():
                    store.save(index, name, len(ranges) - 1, parts[-1])
            latency = parts[-1].latency_s
            if grid:
                horizons = np.asarray(grid_states(h, episodes * h)[1])
                for l, part in results.split_by(stats, horizons).items():
                    fixed = Fixed(strategy.policy, l, strategy.num_steps)
                    rows.append(results.with_latency(results.summarize(part, fixed, **fields), latency))
            else:
                rows.append({**results.with_latency(summary, latency), **waste})
                if trace_envs:
                    traces[name] = {k: np.asarray(v) for k, v in parts[0].trace._asdict().items()}
    return rows, traces, timings


def best_fixed(rows: list[dict]) -> dict | None:
    """The fixed horizon with the highest success rate (ties: fewer forward calls)."""
    fixed = [r for r in rows if results.fixed_horizon(r) is not None]
    return max(fixed, key=lambda r: (r["success_rate"], -r["forward_calls"]), default=None)


def verdict(a3: dict, fixed: dict, alpha: float = 0.05) -> tuple[str, float | None]:
    """A³ against a fixed horizon on the same episodes: ("A³ wins" | "A³ loses" | "tie", p).

    With both rows' per-episode `outcomes`, the exact paired McNemar test decides (win or loss when
    p < alpha); results files written before outcomes were kept fall back to the 95 % intervals
    (win or loss when they do not overlap) and p is None.
    """
    if a3.get("outcomes") and fixed.get("outcomes"):
        return _paired_verdict(a3["outcomes"], fixed["outcomes"], alpha)
    if a3["ci95_low"] > fixed["ci95_high"]:
        return "A³ wins", None
    if a3["ci95_high"] < fixed["ci95_low"]:
        return "A³ loses", None
    return "tie", None


def held_out_verdict(rows: list[dict], alpha: float = 0.05,
                     a3: str = "a3") -> tuple[str, float, str] | None:
    """A³ against the fixed horizon chosen on other episodes: (verdict, p, the chosen strategy).

    `best_fixed` picks l on the same episodes it is then compared on, which favours it. Here l is
    chosen on the even episodes (most successes; ties: fewer forward calls) and the A³ row named
    `a3` is compared with it on the odd ones by the paired McNemar test. None without per-episode
    outcomes.
    """
    ours = next((r for r in rows if r["strategy"] == a3), None)
    fixed = [r for r in rows if results.fixed_horizon(r) is not None]
    if ours is None or not fixed or not ours.get("outcomes") or not all(r.get("outcomes") for r in fixed):
        return None
    chosen = max(fixed, key=lambda r: (r["outcomes"][0::2].count("1"), -r["forward_calls"]))
    return (*_paired_verdict(ours["outcomes"][1::2], chosen["outcomes"][1::2], alpha), chosen["strategy"])


def choose_on_even(per_task: dict[str, list[dict]], candidates: list[str]) -> tuple[str, list[dict]]:
    """The candidate with the most successes on the even episodes, summed over tasks, and the
    odd-episode numbers it is reported on (choosing and reporting on disjoint episodes).

    Ties: fewer forward calls per episode (summed over tasks), then the order of `candidates`.

    Args:
      per_task: rows by task, each row with per-episode `outcomes`; every candidate on every task.
      candidates: strategy names (e.g. A³ variants).

    Returns:
      `(chosen, summary)`: summary has one dict per candidate with `even_successes`, `odd_successes`,
      `odd_episodes` and `forward_calls` over all tasks, and per task `{task: (even rate, odd rate)}`.
    """
    if not candidates:
        raise ValueError("choose_on_even needs at least one candidate")
    summary = []
    for name in candidates:
        rows = []
        for task, task_rows in per_task.items():
            row = next((r for r in task_rows if r["strategy"] == name), None)
            if row is None or not row.get("outcomes"):
                raise ValueError(f"{task}: no per-episode outcomes for {name!r}")
            rows.append((task, row))
        even = {task: r["outcomes"][0::2] for task, r in rows}
        odd = {task: r["outcomes"][1::2] for task, r in rows}
        summary.append({
            "strategy": name,
            "even_successes": sum(o.count("1") for o in even.values()),
            "odd_successes": sum(o.count("1") for o in odd.values()),
            "odd_episodes": sum(len(o) for o in odd.values()),
            "forward_calls": sum(r["forward_calls"] for _, r in rows),
            "per_task": {task: (even[task].count("1") / max(len(even[task]), 1),
                                odd[task].count("1") / max(len(odd[task]), 1)) for task, _ in rows},
        })
    best = max(range(len(summary)), key=lambda i: (summary[i]["even_successes"],
                                                   -summary[i]["forward_calls"], -i))
    return candidates[best], summary


def default_verdict(rows: list[dict], default_horizon: int, alpha: float = 0.05,
                    a3: str = "a3") -> tuple[str, float] | None:
    """A³ (the row named `a3`) against the policy's default horizon `fixed:L` fixed in advance
    (the paper's "Original"), paired on the same episodes; None if either row or outcomes are missing."""
    ours = next((r for r in rows if r["strategy"] == a3), None)
    default = next((r for r in rows if results.fixed_horizon(r) == default_horizon), None)
    if ours is None or default is None or not ours.get("outcomes") or not default.get("outcomes"):
        return None
    return _paired_verdict(ours["outcomes"], default["outcomes"], alpha)


def _paired_verdict(ours: str, theirs: str, alpha: float) -> tuple[str, float]:
    """A³'s outcomes against a fixed horizon's on the same episodes: McNemar p < alpha decides."""
    p = results.mcnemar_p(ours, theirs)
    wins, losses = ours.count("1"), theirs.count("1")
    if p >= alpha or wins == losses:
        return "tie", p
    return ("A³ wins" if wins > losses else "A³ loses"), p

