"""The jitted rollout harness: N environments, one `lax.scan` over time, adaptive horizons.

Each environment executes its queue of committed actions; when the queue runs out it asks the
strategy for a new decision. Policy compute follows the decisions actually needed: at every step the
environments that need a decision are moved to the front (a stable sort) and served in batches of a
fixed `capacity` C by a `while` loop that runs ⌈count/C⌉ times. The compute spent is
`Σ_t ⌈count_t/C⌉·C` lanes against `Σ_t count_t` decisions needed; `Rollout.spent / Rollout.needed`
is the waste ratio (1 = none).

Randomness is a pure function of (key, environment id, decision index), so a run's per-episode
results do not depend on the batch, the capacity or how environments are sharded.

With `delay=d > 0` the harness simulates an inference delay of d control steps
(`a3_jax.eval.delay`): a decision's observation is d steps old when its actions start, it is
computed by `plan_delayed` with the d actions that execute meanwhile, and it executes from position
d. `delay=0` traces exactly the delay-free program.

A decision whose actions are not all finite (a policy emitting NaN or ±inf) is never executed: its
environment stops there, its episode counts as a failure with the reason `NONFINITE_ACTION` in
`EpisodeStats.failure`, and the other environments run on unaffected.
"""

import functools
import math
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp

from a3_jax import absorbing
from a3_jax.eval import delay as delays
from a3_jax.eval import queue as queues
from a3_jax.frozen import Frozen

Array = jax.Array

NONFINITE_ACTION = 1
"""`EpisodeStats.failure` of an episode stopped because its strategy returned a non-finite action."""
FAILURE_REASONS = {NONFINITE_ACTION: "nonfinite_action"}
"""The reason codes of `EpisodeStats.failure` and the names results rows give them (0: none)."""


class EpisodeStats(NamedTuple):
    """Per-environment results, all `(N,)` unless noted.

    Attributes:
      success: bool, success was reached before the time limit.
      steps: int32, control steps executed (steps to success where successful).
      decisions: int32, strategy calls (forward calls).
      horizon_sum: int32, sum of committed horizons (mean horizon = horizon_sum / decisions).
      nfe: int32, velocity evaluations.
      horizon_counts: `(N, H)` int32, how many decisions committed each horizon 1 … H.
      failure: int32, why the episode was stopped before its end as a failure (`FAILURE_REASONS`;
        0: it was not). The decision that stopped it counts in `decisions` and `nfe` (it was
        computed), not in the horizons (nothing was committed).
    """

    success: Array
    steps: Array
    decisions: Array
    horizon_sum: Array
    nfe: Array
    horizon_counts: Array
    failure: Array


class Trace(NamedTuple):
    """Per-step record of the first M environments (for plots), `(M, T)` each.

    Attributes:
      env_ids: `(M,)` int32 the traced environments' ids.
      horizon: int32, the horizon committed at that step (0 where no decision was made).
      phase: int32, the task phase (`state.info["phase"]`: 0 free space, 1 contact-critical).
      active: bool, the episode was still running.
    """

    env_ids: Array
    horizon: Array
    phase: Array
    active: Array


class Rollout(NamedTuple):
    """Result of a rollout: `stats`, `trace`, and `spent`/`needed` policy lanes (() int32 each)."""

    stats: EpisodeStats
    trace: Trace
    spent: Array
    needed: Array


class _Carry(NamedTuple):
    env: Any
    queue: queues.Queue
    strategy: Any
    stats: EpisodeStats
    spent: Array
    needed: Array
    snapshot: Any = None  # under delay: each environment's observation for its next decision


def default_capacity(num_envs: int) -> int:
    """C = ⌈N/32⌉: with at least 4 batches per step whenever ≥ N/8 environments decide, the
    rounding waste stays ≤ 25 %, and each batch is still large enough to fill a GPU at N ≳ 10⁴."""
    return max(1, math.ceil(num_envs / 32))


def decision_key(key: Array, env_id: Array, decision: Array) -> Array:
    """The key of an environment's n-th decision: `fold_in(fold_in(key, env_id), n)`."""
    return jax.random.fold_in(jax.random.fold_in(key, env_id), decision)


def reset_key(key: Array, env_id: Array) -> Array:
    """The reset key of an environment: `fold_in(key, env_id)`."""
    return jax.random.fold_in(key, env_id)


def make_rollout(env, strategy, num_envs: int, *, capacity: int | None = None,
                 observe: Callable[[Array], Any] | None = None, trace_envs: int = 0,
                 control_steps: int | None = None, delay: int = 0) -> Callable[..., Rollout]:
    """Builds a pure `run(params, key, env_ids, episode_ids, strategy_state) -> Rollout` (jit it).

    Args:
      env: an environment with `reset(key)`, `step(state, action)`, `episode_length`; states with
        `obs`, `done`, `success` and `info["phase"]`.
      strategy: a `Strategy` (`init`, `plan`), its policy's chunks `(H, A)`.
      num_envs: N (static).
      capacity: C, decisions served per policy batch; default `default_capacity(N)`.
      observe: maps one environment observation to the policy's observation; default identity.
      trace_envs: M, how many of the first environments to trace per step (0: none).
      control_steps: T, control steps; default `env.episode_length`.
      delay: d, the inference delay in control steps (`a3_jax.eval.delay`; the strategy needs
        `plan_delayed` when d > 0); 0: none.

    `run` takes `env_ids (N,)` int32, the global ids of these environments (they seed the
    decisions), `episode_ids (N,)` int32 (they seed the resets: equal ids, equal episodes) and a
    per-environment `strategy_state` (leaves `(N, …)`); see `rollout` for the usual call.
    """
    if num_envs < 1:
        raise ValueError(f"num_envs must be ≥ 1, got {num_envs}")
    c = default_capacity(num_envs) if capacity is None else int(capacity)
    if not 1 <= c:
        raise ValueError(f"capacity must be ≥ 1, got {capacity}")
    c = min(c, num_envs)
    t_max = env.episode_length if control_steps is None else int(control_steps)
    m = min(trace_envs, num_envs)
    h, a = strategy.policy.horizon, strategy.policy.action_dim
    observe = (lambda o: o) if observe is None else observe
    rounds = math.ceil(num_envs / c)
    d = delays.check(strategy, delay)
    plan = jax.vmap(strategy.plan, in_axes=(None, 0, 0, 0))
    if d:
        plan_delayed = jax.vmap(strategy.plan_delayed, in_axes=(None, 0, 0, 0, 0))

    def run(params, key: Array, env_ids: Array, episode_ids: Array, strategy_state) -> Rollout:
        reset_root, plan_root = jax.random.split(key)
        env_state = jax.vmap(lambda i: env.reset(reset_key(reset_root, i)))(episode_ids)
        zeros = jnp.zeros((num_envs,), jnp.int32)
        stats = EpisodeStats(jnp.zeros((num_envs,), bool), zeros, zeros, zeros, zeros,
                             jnp.zeros((num_envs, h), jnp.int32), zeros)
        carry = _Carry(env_state, queues.empty(num_envs, h, a), strategy_state, stats,
                       jnp.int32(0), jnp.int32(0),
                       jax.tree_util.tree_map(jnp.zeros_like, env_state.obs) if d else None)

        def serve(i, carry: _Carry, order: Array, count: Array) -> _Carry:
            slot = i * c + jnp.arange(c)
            valid = slot < count
            lanes = jnp.where(valid, order[slot], 0)
            if not d:
                obs = jax.vmap(observe)(carry.env.obs[lanes])
            keys = jax.vmap(decision_key, in_axes=(None, 0, 0))(
                plan_root, env_ids[lanes], carry.stats.decisions[lanes])
            state_in = jax.tree_util.tree_map(lambda x: x[lanes], carry.strategy)
            if d:
                started = carry.stats.decisions[lanes] > 0  # the first decision is delay-free
                seen = jax.tree_util.tree_map(
                    lambda now, old: jnp.where(started.reshape((-1,) + (1,) * (now.ndim - 1)), old, now),
                    carry.env.obs[lanes], carry.snapshot[lanes])
                queued, length = carry.queue.actions[lanes], carry.queue.length[lanes]
                frozen = Frozen(delays.frozen_actions(queued, length, d, jnp), started,
                                *delays.overlap(queued, length, d, jnp))
                commitment, state_out = plan_delayed(params, jax.vmap(observe)(seen), keys, state_in, frozen)
            else:
                commitment, state_out = plan(params, obs, keys, state_in)
            target = jnp.where(valid, lanes, num_envs)  # out of range: dropped
            finite = jnp.all(jnp.isfinite(commitment.actions), axis=(1, 2))
            committed = jnp.where(finite, target, num_envs)  # a non-finite decision commits nothing
            horizon = jnp.where(finite, commitment.horizon.astype(jnp.int32), 0)
            if d:  # executed positions start … end − 1; the statistics count end − start
                start, end = delays.window(commitment.horizon.astype(jnp.int32), started, d, h, jnp)
                start, end = jnp.where(finite, start, 0), jnp.where(finite, end, 0)
                horizon = end - start
            s = carry.stats
            stats = s._replace(
                decisions=s.decisions.at[target].add(1, mode="drop"),
                horizon_sum=s.horizon_sum.at[committed].add(horizon, mode="drop"),
                nfe=s.nfe.at[target].add(commitment.info.nfe, mode="drop"),
                horizon_counts=s.horizon_counts.at[committed, horizon - 1].add(1, mode="drop"),
                failure=s.failure.at[jnp.where(finite, num_envs, target)].set(NONFINITE_ACTION,
                                                                               mode="drop"))
            strategy = jax.tree_util.tree_map(lambda x, y: x.at[target].set(y, mode="drop"),
                                              carry.strategy, state_out)
            actions = jnp.where(finite[:, None, None], commitment.actions, 0.0)
            queue = (queues.load(carry.queue, target, actions, end, start) if d
                     else queues.load(carry.queue, target, actions, horizon))
            return carry._replace(queue=queue, strategy=strategy, stats=stats)

        def step(carry: _Carry, _):
            need = queues.needs_decision(carry.queue, carry.env.done | (carry.stats.failure > 0))
            count = jnp.sum(need, dtype=jnp.int32)
            order = jnp.argsort(~need, stable=True).astype(jnp.int32)
            order = jnp.concatenate([order, jnp.zeros((rounds * c - num_envs,), jnp.int32)])
            n_rounds = (count + c - 1) // c
            carry = jax.lax.fori_loop(0, n_rounds, lambda i, cr: serve(i, cr, order, count), carry)
            if d:  # d actions left: the next decision's computation starts on this observation
                take = (carry.queue.length - carry.queue.pointer) == d
                carry = carry._replace(snapshot=jax.tree_util.tree_map(
                    lambda now, old: jnp.where(take.reshape((-1,) + (1,) * (now.ndim - 1)), now, old),
                    carry.env.obs, carry.snapshot))
            decided = need  # every environment that needed a decision got one this step
            halted = carry.env.done | (carry.stats.failure > 0)  # finished, or stopped just now
            active = ~halted
            action = queues.current_action(carry.queue)
            stepped = jax.vmap(env.step)(carry.env, action)
            env_state = absorbing.hold_finished(halted, carry.env, stepped)
            s = carry.stats
            stats = s._replace(
                success=absorbing.latch_success(s.success, halted, env_state.success),
                steps=s.steps + active.astype(jnp.int32))
            executed = carry.queue.length - carry.queue.pointer if d else carry.queue.length
            record = (jnp.where(decided, executed, 0)[:m],
                      env_state.info["phase"][:m].astype(jnp.int32), active[:m])
            carry = carry._replace(env=env_state, queue=queues.advance(carry.queue, active),
                                   stats=stats, spent=carry.spent + n_rounds * c,
                                   needed=carry.needed + count)
            return carry, record

        carry, (horizon, phase, active) = jax.lax.scan(step, carry, None, length=t_max)
        trace = Trace(env_ids[:m], horizon.T, phase.T, active.T)
        return Rollout(carry.stats, trace, carry.spent, carry.needed)

    return run


@functools.lru_cache(maxsize=32)
def compiled_rollout(env, strategy, num_envs: int, capacity: int | None = None, observe=None,
                     trace_envs: int = 0, control_steps: int | None = None, delay: int = 0):
    """`jax.jit(make_rollout(...))`, cached on its (hashable) arguments so repeated runs reuse it."""
    return jax.jit(make_rollout(env, strategy, num_envs, capacity=capacity, observe=observe,
                                trace_envs=trace_envs, control_steps=control_steps, delay=delay))


def initial_states(strategy, num_envs: int):
    """`strategy.init()` broadcast to N environments (leaves `(N, …)`)."""
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (num_envs,) + jnp.shape(x)),
                                  strategy.init())


def rollout(env, strategy, params, key: Array, num_envs: int, *, strategy_state=None,
            episode_ids=None, env_ids=None, capacity: int | None = None, observe=None,
            trace_envs: int = 0, control_steps: int | None = None, delay: int = 0) -> Rollout:
    """Runs N episodes on the default device in one jitted call (environment ids 0 … N−1, or
    `env_ids (N,)`: a block of a larger run gives its environments their ids in that run).

    `strategy_state` defaults to `initial_states(strategy, N)`; pass
    `strategies.grid_states(H, N)[0]` with `Fixed(policy, None)` to run the fixed-horizon grid.
    `episode_ids` (default: the environment ids) seed the resets; give environments equal ids to
    have them play the same episode (the grid does, so every l sees the same episodes).
    `delay`: the inference delay d in control steps (`a3_jax.eval.delay`).
    """
    run = compiled_rollout(env, strategy, num_envs, capacity, observe, trace_envs, control_steps, delay)
    if strategy_state is None:
        strategy_state = initial_states(strategy, num_envs)
    env_ids = (jnp.arange(num_envs, dtype=jnp.int32) if env_ids is None
               else jnp.asarray(env_ids, jnp.int32))
    episode_ids = env_ids if episode_ids is None else jnp.asarray(episode_ids, jnp.int32)
    return run(params, key, env_ids, episode_ids, strategy_state)
