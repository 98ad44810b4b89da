"""Inference delay in both harnesses: a decision's observation is d control steps old when its
actions start (the setting of real-time chunking), the rules `rollout` and `host` share.

The robot computes one decision at a time, and the computation takes d steps. Decision n is
computed from the observation at time τ_n; its chunk position j stands for time τ_n + j, and its
actions start at τ_n + d. While it is computed the robot executes the previous decision's actions
for τ_n … τ_n + d − 1, and a delay-aware strategy freezes exactly those into the new chunk
(`a3_jax.frozen.Frozen`, through `plan_delayed`). The rules:

- **Execution window.** A decision with committed horizon l (an end position, counted from its
  observation's time, as without delay) executes chunk positions `start … end − 1`:
  `start = d`, `end = max(l, 2d)`. An episode's first decision is computed before the episode starts
  (the robot waits for it, nothing moves): `start = 0`, `end = max(l, d)`. With d = 0 that is
  `0 … l − 1`, today's rule.
- **A commitment shorter than the delay.** The next computation can start only when this decision's
  actions start (one computation at a time), so it ends d steps later: the robot must have d actions
  to execute. When l ends earlier (`end` above exceeds l), it keeps executing this decision's
  uncommitted predictions up to `end` (the chunk's best guess for those steps, rather than holding
  still, which a delta action cannot express without a model of the dynamics). Hence `2d ≤ H`.
- **The observation.** The next decision is computed from the observation at the step where d of
  this decision's actions remain (`end − d` from its start), and the actions it freezes are
  positions `end − d … end − 1` of this chunk, the ones that execute during the computation.
- **Statistics.** Under delay the horizon statistics (`horizon_sum`, `horizon_counts`, the trace)
  count the actions each decision executed, `end − start`: steps per forward call. The committed
  horizon itself is the strategy's (`Commitment.horizon`).

Which strategies: those with `plan_delayed` (`Fixed`: the naive baseline, blind to the frozen
actions; `RTC`; `A3`). Others (ensembling's once-per-step buffer, BID's backward coherence,
AutoHorizon) assume the decision sees the current observation and are refused under delay.
With d = 0 neither harness runs any of this: the delay-free code path is the one of before.
"""

from typing import Any

import numpy as np


def check(strategy: Any, delay: int) -> int:
    """`delay` as an int after checking it fits `strategy`; ValueError naming the problem."""
    if not isinstance(delay, (int, np.integer)) or isinstance(delay, bool) or delay < 0:
        raise ValueError(f"delay must be an int ≥ 0 (control steps), got {delay!r}")
    delay = int(delay)
    if delay == 0:
        return 0
    h = strategy.policy.horizon
    if 2 * delay > h:
        raise ValueError(f"delay {delay} needs chunks of at least 2·delay = {2 * delay} actions "
                         f"(d frozen, d executed while the next decision is computed); the policy's H is {h}")
    if not callable(getattr(strategy, "plan_delayed", None)):
        raise ValueError(f"strategy {strategy.name!r} cannot run under inference delay (it has no "
                         "plan_delayed); use fixed:L (naive), rtc:L or an A³ strategy")
    return delay


def window(horizon, started, delay: int, chunk: int, xp=np):
    """`(start, end)`: the chunk positions a decision executes, `start … end − 1` (the rule above).

    Args:
      horizon: `(B,)` int committed horizons l.
      started: `(B,)` bool, the episode has had a decision before this one.
      delay: d ≥ 1 (static).
      chunk: H.
      xp: `numpy` (host runner) or `jax.numpy` (jitted harness).
    """
    start = xp.where(started, delay, 0).astype(np.int32)
    end = xp.minimum(xp.maximum(horizon, start + delay), chunk).astype(np.int32)
    return start, end


def overlap(actions, length, delay: int, xp=np):
    """`((B, H, A), (B,))`: each queued chunk `(B, H, A)` aligned to the next decision, and the end
    of the alignment (`a3_jax.frozen.Frozen.overlap`, `.overlap_end`). The next decision observes the
    time of queue position `s = length − d`, so its position i is the queued chunk's `s + i`, for
    i < H − s; zeros after (`length (B,)` the queues' end positions; rows where no chunk is queued
    mean nothing)."""
    h = actions.shape[1]
    shift = xp.maximum(length - delay, 0)
    index = shift[:, None] + xp.arange(h)[None, :]
    aligned = xp.take_along_axis(actions, xp.minimum(index, h - 1)[:, :, None], axis=1)
    aligned = xp.where((index < h)[:, :, None], aligned, 0.0).astype(actions.dtype)
    return aligned, (h - shift).astype(np.int32)


def frozen_actions(actions, length, delay: int, xp=np):
    """`(B, d, A)`: positions `length − d … length − 1` of each queued chunk `(B, H, A)`, the actions
    that execute while the next decision is computed (`length (B,)` the queues' end positions;
    clipped at 0 where no chunk is queued, whose rows mean nothing)."""
    index = xp.maximum(length[:, None] - delay + xp.arange(delay)[None, :], 0)
    return xp.take_along_axis(actions, index[:, :, None], axis=1)
