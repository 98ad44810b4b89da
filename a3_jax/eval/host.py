"""The host-loop runner: the same strategies and queue rules for environments outside JAX.

For a gymnasium vector environment, a CPU simulator or a real robot: the environment is stepped by
its own API on the host, and at each step the environments whose queue ran out are gathered into one
jitted, batched `plan` call. Batches are padded to a power of two (or N), so at most ⌈log₂ N⌉ + 1
shapes are ever compiled, and the jitted plan is cached per (strategy, observe): a second run with
the same strategy compiles nothing. The queues themselves (committed actions, length, pointer) are
kept in NumPy on the host by the rules of `a3_jax.eval.queue` (a decision exactly when the pointer
reaches the committed length), so they compile nothing either. Keys follow the jitted harness
(`decision_key` of the episode id and its decision count; the default ids are the environment
indices i, as there), so an environment that behaves the same gives the same decisions in both
runners, and episodes run in several batches with distinct ids get distinct keys, and a decision with a non-finite action stops its
environment as a failure (`EpisodeStats.failure`) as it does there.

**Autoreset.** gymnasium ≥ 1.0 vector environments restart finished sub-environments in the mode
`vec_env.metadata["autoreset_mode"]` (`AutoresetMode` or its string value; NEXT_STEP when absent):
- NEXT_STEP: the terminating step's outputs are the episode's; the environment restarts on its next
  step, whose outputs the runner ignores.
- SAME_STEP (MetaWorld's default): the terminating step already returns the next episode's reset
  observation and info; the episode's own info is `info["final_info"]` (rows marked by
  `info["_final_info"]`), and success is read there.
- DISABLED: a finished environment may not be stepped before it is reset, so the runner resets
  those it would step with `vec_env.reset(options={"reset_mask": ended})` and ignores them.
An episode ends at its first `terminated | truncated`; nothing after it counts, in every mode.

**Active mask** (an optional extension of the vector API). A vector environment with attribute
`supports_active = True` accepts `step(actions, active=mask)`, `mask (N,) bool`: inactive
environments are not simulated; their observation is returned unchanged, reward 0, terminated and
truncated False. The runner then passes `active = ~finished` (finished: ended, or stopped by a
non-finite action), so finished episodes cost no simulation and are never reset.

**Episode ids at reset** (another optional extension). A vector environment with attribute
`supports_episode_ids = True` is reset with `reset(seed=seed, episode_ids=episode_ids)` (the run's
seed, None or an int, and the `(N,)` ids) instead of gymnasium's per-environment seed list, for
environments whose episodes are a function of (seed, episode id) (`a3_jax.metaworld`).

**Observation context.** `observe(obs_i, ctx) -> policy observation` runs inside the vmapped jit
with `ctx = EnvContext(episode_id, seed, task_id)`, int32 scalars: episode ids and task ids from
`run_host`'s arguments, else the vector environment's `episode_ids` / `task_ids` attributes, else
`arange(N)` and zeros. With `seed` given, environment i is reset with seed `seed + episode_id[i]`
(gymnasium's per-environment seed list; with the default ids that is gymnasium's own `seed + i`),
so an episode id plays the same episode in whichever slot it runs; without `seed` the environments
seed themselves and `ctx.seed` is −1.

**Inference delay.** `delay=d > 0` simulates a decision computed while the previous one executes,
by the rules of the jitted harness (`a3_jax.eval.delay`): the decision sees the observation of the
step where d actions of the previous one remained, `plan_delayed` gets those d actions, and the
chunk executes from position d; equal to the jitted harness's on the same episodes (tested).

**Stopping.** Ctrl-C (KeyboardInterrupt) during a run stops stepping and returns what was
reached: `HostRun.interrupted` is True and `HostRun.finished` marks the episodes that had ended;
the statistics of the others cover their steps so far.
"""

import functools
import time
from typing import Any, Callable, NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np
from tqdm.auto import tqdm

from a3_jax import absorbing
from a3_jax.eval import delay as delays
from a3_jax.eval.rollout import NONFINITE_ACTION, EpisodeStats, decision_key
from a3_jax.frozen import Frozen

Array = jax.Array

_COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration",
                   "/jax/core/compile/jaxpr_to_mlir_module_duration",
                   "/jax/core/compile/backend_compile_duration")
"""jax.monitoring duration events of tracing, lowering and compiling a program (the last one once
per program compiled)."""


class VectorEnv(Protocol):
    """The gymnasium `VectorEnv` API that the runner uses (gymnasium ≥ 1.0), and its extensions.

    Optional attributes: `metadata["autoreset_mode"]` (default NEXT_STEP); `supports_active = True`,
    then `step(actions, active=mask)` with `mask (N,) bool` must leave inactive environments
    unsimulated (observation unchanged, reward 0, terminated and truncated False); `episode_ids` and
    `task_ids`, `(N,)` ints, the defaults of `run_host`'s arguments. `reset` is called with
    `seed` None or a list of N ints, and under DISABLED with `options={"reset_mask": (N,) bool}`;
    with `supports_episode_ids = True`, as `reset(seed=None | int, episode_ids=(N,) int32)`.
    """

    num_envs: int

    def reset(self, *, seed: list[int] | None = None,
              options: dict | None = None) -> tuple[np.ndarray, dict]: ...

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, Any, np.ndarray, np.ndarray, dict]: ...


class EnvContext(NamedTuple):
    """What `observe` learns of its environment, int32 each: `episode_id`, `seed` (the reset seed,
    −1 where the environment seeded itself) and `task_id`."""

    episode_id: Any
    seed: Any
    task_id: Any


class HostTiming(NamedTuple):
    """Where a run's time went, in seconds, and the number of programs it compiled.

    Attributes:
      wall_s: the whole run.
      simulator_s: inside `vec_env.reset` and `vec_env.step`.
      policy_s: inside the batched plan calls (transfers and device sync included), compilation
        excluded.
      compile_s: tracing, lowering and compiling JAX programs while the run went on (jax.monitoring
        events of this process).
      compiles: XLA programs compiled while the run went on (0 for a repeated identical run).
    """

    wall_s: float
    simulator_s: float
    policy_s: float
    compile_s: float
    compiles: int


class HostRun(NamedTuple):
    """Result of `run_host`.

    Attributes:
      stats: `EpisodeStats` as NumPy arrays, `(N,)` each (`horizon_counts (N, H)`).
      timing: `HostTiming`.
      finished: `(N,)` bool, the episode reached its end (terminated, truncated, stopped by a
        non-finite action, or the time limit T); False only for episodes cut short by Ctrl-C.
      interrupted: the run was stopped by KeyboardInterrupt.
    """

    stats: EpisodeStats
    timing: HostTiming
    finished: np.ndarray
    interrupted: bool

    @property
    def decisions_per_s(self) -> float:
        """Strategy decisions per second of policy time."""
        return float(self.stats.decisions.sum()) / max(self.timing.policy_s, 1e-12)

    @property
    def env_steps_per_s(self) -> float:
        """Environment steps (of running episodes) per second of wall time."""
        return float(self.stats.steps.sum()) / max(self.timing.wall_s, 1e-12)


def default_success(info: dict, terminated: np.ndarray) -> np.ndarray:
    """Success per environment: `info["success"]` or `info["is_success"]`, else `terminated`."""
    for name in ("success", "is_success"):
        if name in info:
            return np.asarray(info[name], bool)
    return np.asarray(terminated, bool)


def identity_observe(obs, ctx: EnvContext):
    """The default `observe`: the environment's observation as it is."""
    del ctx
    return obs


def _bucket(count: int, num_envs: int) -> int:
    return min(num_envs, 1 << max(0, (count - 1).bit_length()))


def _autoreset_mode(vec_env) -> str:
    mode = getattr(vec_env, "metadata", {}).get("autoreset_mode", "NextStep")
    mode = getattr(mode, "value", mode)
    if mode not in ("NextStep", "SameStep", "Disabled"):
        raise ValueError(f"unknown autoreset_mode {mode!r}; expected NextStep, SameStep, Disabled")
    return mode


@functools.lru_cache(maxsize=32)
def _compiled_plan(strategy, observe: Callable, delayed: bool = False) -> Callable:
    """The jitted batched plan of `strategy` behind `observe`, shared by every run that uses them.

    `plan(params, obs, ctx, key, episode_ids, decisions, state)`: `obs`, `ctx`, `state` leaves and
    the int32 `episode_ids` (the keys' environment index), `decisions` lead with the batch `(B,)`;
    `key` is the run's key. `delayed`: `strategy.plan_delayed`, with a last argument `frozen`
    (`Frozen`, leaves `(B, …)`).
    """
    def plan_one(params, obs, ctx, plan_root, env_id, decision, state, *frozen):
        key = decision_key(plan_root, env_id, decision)
        if delayed:
            return strategy.plan_delayed(params, observe(obs, ctx), key, state, *frozen)
        return strategy.plan(params, observe(obs, ctx), key, state)

    def plan(params, obs, ctx, key, env_ids, decisions, state, *frozen):
        _, plan_root = jax.random.split(key)
        return jax.vmap(plan_one, in_axes=(None, 0, 0, None, 0, 0, 0) + (0,) * len(frozen))(
            params, obs, ctx, plan_root, env_ids, decisions, state, *frozen)

    return jax.jit(plan)


class _Clock:
    """Seconds spent compiling (jax.monitoring events) while it is open, and programs compiled."""

    def __init__(self):
        self.compile_s, self.compiles = 0.0, 0

    def __call__(self, event: str, duration: float, **_):
        if event in _COMPILE_EVENTS:
            self.compile_s += duration
            self.compiles += event == _COMPILE_EVENTS[-1]

    def __enter__(self):
        jax.monitoring.register_event_duration_secs_listener(self)
        return self

    def __exit__(self, *_):
        jax.monitoring.unregister_event_duration_listener(self)


def _ids(given, vec_env, name: str, default: np.ndarray) -> np.ndarray:
    ids = given if given is not None else getattr(vec_env, name, default)
    ids = np.asarray(ids)
    if ids.shape != default.shape or not np.issubdtype(ids.dtype, np.integer):
        raise ValueError(f"{name} must be {default.shape} ints, got {ids.dtype} {ids.shape}")
    if (ids < 0).any() or (ids > np.iinfo(np.int32).max).any():
        raise ValueError(f"{name} must lie in 0 … 2³¹−1, got {ids}")
    return ids.astype(np.int32)


def run_host(vec_env: VectorEnv, strategy, params, key: Array, control_steps: int, *,
             seed: int | None = None, episode_ids=None, task_ids=None,
             observe: Callable[[Any, EnvContext], Any] = identity_observe,
             success_fn: Callable[[dict, np.ndarray], np.ndarray] = default_success,
             progress: bool = False, delay: int = 0) -> HostRun:
    """Runs one episode in each of the vector environment's N environments.

    Args:
      vec_env: a gymnasium-style vector environment (`VectorEnv`; observations `(N, …)`, actions
        `(N, A)` float32).
      strategy: a `Strategy` (hashable, as every strategy value is); its policy's chunks `(H, A)`.
      params: the policy's parameters.
      key: the run's key; split as in the jitted harness (reset half unused here: the
        environment seeds itself from `seed`).
      control_steps: T, control steps at most (the time limit).
      seed: environment i is reset with seed `seed + episode_ids[i]`; None: unseeded.
      episode_ids: `(N,)` ints in 0 … 2³¹−1; default `vec_env.episode_ids`, else `arange(N)`.
      task_ids: `(N,)` ints in 0 … 2³¹−1; default `vec_env.task_ids`, else zeros.
      observe: `(obs_i, EnvContext) -> policy observation`, traced inside the jitted plan (a
        hashable function: the compiled plan is cached on it); default identity.
      success_fn: `(info, terminated) -> (N,) bool`, applied to the step's info (its
        `final_info` for the environments that ended under SAME_STEP).
      progress: show a progress bar over steps (env-steps/s and finished episodes).
      delay: d, the inference delay in control steps (`a3_jax.eval.delay`); 0: none.

    Returns:
      `HostRun`: the `EpisodeStats`, the timing, which episodes finished and whether Ctrl-C cut the
      run short. An environment whose strategy returns a non-finite action is stopped there, its
      `failure` set to `NONFINITE_ACTION`.
    """
    start = time.perf_counter()
    n, h, a = vec_env.num_envs, strategy.policy.horizon, strategy.policy.action_dim
    mode = _autoreset_mode(vec_env)
    masked = getattr(vec_env, "supports_active", False) is True
    episode_ids = _ids(episode_ids, vec_env, "episode_ids", np.arange(n))
    task_ids = _ids(task_ids, vec_env, "task_ids", np.zeros(n, int))
    seeds = (np.full(n, -1, np.int64) if seed is None else int(seed) + episode_ids.astype(np.int64))
    if seeds.max() > np.iinfo(np.int32).max:
        raise ValueError(f"seed + episode_ids must fit int32, got seed {seed}")
    ctx_all = EnvContext(episode_ids, seeds.astype(np.int32), task_ids)
    d = delays.check(strategy, delay)
    plan = _compiled_plan(strategy, observe, bool(d))
    env_index = np.arange(n, dtype=np.int32)
    state = jax.tree_util.tree_map(
        lambda x: np.broadcast_to(np.asarray(x), (n,) + np.shape(x)).copy(), strategy.init())
    queue_actions = np.zeros((n, h, a), np.float32)  # the queue (`a3_jax.eval.queue`) in NumPy
    queue_length, queue_pointer = np.zeros(n, np.int32), np.zeros(n, np.int32)
    done, success, ended = np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, bool)
    steps, decisions, horizon_sum, nfe, failure = (np.zeros(n, np.int32) for _ in range(5))
    counts = np.zeros((n, h), np.int32)
    simulator_s = policy_s = policy_compile_s = 0.0
    interrupted = False

    with _Clock() as clock, tqdm(total=control_steps, disable=not progress, desc="host rollout",
                                 unit="step") as bar:
        try:
            tick = time.perf_counter()
            if getattr(vec_env, "supports_episode_ids", False) is True:
                obs, _ = vec_env.reset(seed=seed, episode_ids=episode_ids)
            else:
                obs, _ = vec_env.reset(seed=None if seed is None else seeds.tolist())
            simulator_s += time.perf_counter() - tick
            snapshot = jax.tree_util.tree_map(lambda x: np.zeros_like(np.asarray(x)), obs) if d else None
            for _ in range(control_steps):
                halted = done | (failure > 0)
                if halted.all():
                    break
                lanes = np.flatnonzero((queue_pointer >= queue_length) & ~halted)
                if lanes.size:
                    padded = np.concatenate([lanes, np.full(_bucket(lanes.size, n) - lanes.size,
                                                            lanes[0])])
                    seen, extra = obs, ()
                    if d:  # the first decision of an episode is delay-free
                        started = decisions[padded] > 0
                        seen = jax.tree_util.tree_map(lambda now, old: np.where(
                            started.reshape((-1,) + (1,) * (np.ndim(now) - 1)), old[padded],
                            np.asarray(now)[padded]), obs, snapshot)
                        queued, length = queue_actions[padded], queue_length[padded]
                        extra = (Frozen(delays.frozen_actions(queued, length, d), started,
                                        *delays.overlap(queued, length, d)),)
                    else:
                        seen = jax.tree_util.tree_map(lambda x: np.asarray(x)[padded], obs)
                    tick, compiled_before = time.perf_counter(), clock.compile_s
                    commitment, new_state = plan(
                        params, seen,
                        EnvContext(*(x[padded] for x in ctx_all)), key, episode_ids[padded],
                        decisions[padded], jax.tree_util.tree_map(lambda x: x[padded], state), *extra)
                    commitment, new_state = jax.device_get((commitment, new_state))
                    policy_s += time.perf_counter() - tick
                    policy_compile_s += clock.compile_s - compiled_before
                    actions = commitment.actions[: lanes.size]
                    finite = np.isfinite(actions).all(axis=(1, 2))
                    horizon = np.where(finite, commitment.horizon[: lanes.size], 0).astype(np.int32)
                    queue_actions[lanes] = np.where(finite[:, None, None], actions, 0.0)
                    queue_length[lanes], queue_pointer[lanes] = horizon, 0
                    if d:  # executed positions first … end − 1; the statistics count end − first
                        first, end = delays.window(horizon, decisions[lanes] > 0, d, h)
                        first, end = np.where(finite, first, 0), np.where(finite, end, 0)
                        queue_length[lanes], queue_pointer[lanes] = end, first
                        horizon = end - first
                    for leaf, new in zip(jax.tree_util.tree_leaves(state),
                                         jax.tree_util.tree_leaves(new_state)):
                        leaf[lanes] = new[: lanes.size]
                    decisions[lanes] += 1
                    nfe[lanes] += commitment.info.nfe[: lanes.size]
                    horizon_sum[lanes[finite]] += horizon[finite]
                    counts[lanes[finite], horizon[finite] - 1] += 1
                    failure[lanes[~finite]] = NONFINITE_ACTION
                halted = done | (failure > 0)
                active = ~halted
                if d:  # d actions left: the next decision's computation starts on this observation
                    take = (queue_length - queue_pointer) == d
                    snapshot = jax.tree_util.tree_map(lambda now, old: np.where(
                        take.reshape((-1,) + (1,) * (np.ndim(now) - 1)), np.asarray(now), old), obs, snapshot)
                action = queue_actions[env_index, np.minimum(queue_pointer, h - 1)]
                action = np.where(active[:, None], action, 0.0).astype(np.float32)
                tick = time.perf_counter()
                if masked:
                    out = vec_env.step(action, active=active)
                else:
                    if mode == "Disabled" and ended.any():
                        vec_env.reset(options={"reset_mask": ended.copy()})
                    out = vec_env.step(action)
                simulator_s += time.perf_counter() - tick
                obs, _, terminated, truncated, info = out
                ended = np.asarray(terminated, bool) | np.asarray(truncated, bool)
                now = np.asarray(success_fn(info, np.asarray(terminated)), bool)
                if mode == "SameStep" and "final_info" in info:
                    final = np.asarray(success_fn(info["final_info"], np.asarray(terminated)), bool)
                    now = np.where(np.asarray(info["_final_info"], bool), final, now)
                success = absorbing.latch_success(success, halted, now)
                steps += active
                queue_pointer += active
                done |= active & ended  # last: an episode counts as finished once all is recorded
                if progress:
                    rate = steps.sum() / (time.perf_counter() - start)
                    bar.set_postfix(done=f"{int((done | (failure > 0)).sum())}/{n}",
                                    env_steps_s=f"{rate:.0f}", refresh=False)
                    bar.update()
            finished = np.ones(n, bool)
        except KeyboardInterrupt:
            interrupted, finished = True, done | (failure > 0)
    timing = HostTiming(time.perf_counter() - start, simulator_s, policy_s - policy_compile_s,
                        clock.compile_s, clock.compiles)
    stats = EpisodeStats(success, steps, decisions, horizon_sum, nfe, counts, failure)
    return HostRun(stats, timing, finished, interrupted)


class JaxVectorEnv:
    """A suite (JAX) environment behind the gymnasium vector API, stepped from the host.

    Environment i is reset with `reset_key(split(key)[0], i)`, as in the jitted harness, so both
    runners see the same episodes. `terminated` is the environment's `done`, `truncated` is always
    False (the environment enforces its own time limit), and `info["success"]` its success flag.
    """

    def __init__(self, env, key: Array, num_envs: int):
        from a3_jax.eval.rollout import reset_key

        self.env, self.num_envs = env, num_envs
        reset_root, _ = jax.random.split(key)
        ids = jnp.arange(num_envs, dtype=jnp.int32)
        self._reset = jax.jit(lambda: jax.vmap(lambda i: env.reset(reset_key(reset_root, i)))(ids))
        self._step = jax.jit(jax.vmap(env.step))
        self.state = None

    def reset(self, *, seed=None, options=None):
        del seed, options  # episodes are seeded by the key given at construction
        self.state = self._reset()
        return np.asarray(self.state.obs), {}

    def step(self, actions: np.ndarray):
        self.state = self._step(self.state, jnp.asarray(actions))
        s = self.state
        return (np.asarray(s.obs), np.asarray(s.reward), np.asarray(s.done),
                np.zeros(self.num_envs, bool), {"success": np.asarray(s.success)})
