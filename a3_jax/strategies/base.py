"""The strategy interface: a policy call turned into a committed prefix (DESIGN §5).

A strategy is a frozen, hashable value (the harness takes it as a static argument) with
  `name`: its display name, the name results rows carry (`a3_jax.strategies.spec` writes and reads it);
  `kind` and `params`: what results rows record of it (e.g. `"fixed"`, `{"horizon": 5, "num_steps": 10}`);
  `init() -> state`: its per-environment memory at the start of an episode (a pytree, maybe empty);
  `plan(params, obs, key, state) -> (Commitment, state)`: one decision for one environment;
and, where it can run under an inference delay d > 0 (`a3_jax.eval.delay`), the optional
  `plan_delayed(params, obs, key, state, frozen) -> (Commitment, state)`: the same decision computed
    while the previous one still executes, `frozen` (`a3_jax.frozen.Frozen`) the d actions that
    execute meanwhile; the harness executes the chunk from position d on. `Fixed` ignores them
    (the naive baseline), `RTC` and `A3` inpaint them.
The rollout harness vmaps `plan` over the environments that need a decision, so every strategy is
measured the same way (success, committed horizons, forward calls, NFE).
"""

from typing import Any, Protocol

import jax

from a3_jax.commitment import Commitment
from a3_jax.policy import FlowPolicy

Array = jax.Array


class Strategy(Protocol):
    """What the harness needs of a commitment strategy (see the module docstring).

    `plan(params, obs, key, state) -> (Commitment, state)`: `params` the policy's, `obs` one
    environment's observation (the policy's form), `key` a PRNG key, `state` the strategy's pytree
    from `init()` or the last `plan`; the `Commitment` holds `actions (H, A)` denormalised,
    `horizon ()` int32 and `mask (H,)`. vmapped by the harness, so shapes carry no batch axis.
    """

    name: str
    kind: str
    params: dict[str, Any]
    policy: FlowPolicy

    def init(self) -> Any:
        """The per-environment memory at the start of an episode (a pytree, maybe `()`)."""

    def plan(self, params: Any, obs: Any, key: Array, state: Any) -> tuple[Commitment, Any]:
        """One decision for one environment: `Commitment` (actions `(H, A)`, horizon `()`, mask
        `(H,)`) and the next state."""


class Named:
    """Mixin for strategy dataclasses with a `label` field: `name` is the label, else the canonical spec."""

    @property
    def name(self) -> str:
        from a3_jax.strategies import spec

        return self.label or spec.name(self)


def check_num_steps(num_steps: Any) -> None:
    """Raises ValueError unless `num_steps` (Euler steps per chunk) is an int ≥ 1."""
    if not isinstance(num_steps, int) or num_steps < 1:
        raise ValueError(f"num_steps must be an int ≥ 1, got {num_steps!r}")


def check_horizon_bounds(kind: str, min_horizon: Any, max_horizon: Any, horizon: int) -> None:
    """Raises ValueError unless 1 ≤ `min_horizon` ≤ `max_horizon` ≤ `horizon` (the policy's H, in
    actions), all ints, `max_horizon` None meaning H; `kind` names the strategy in the message."""
    if not (isinstance(min_horizon, int) and 1 <= min_horizon <= horizon):
        raise ValueError(f"{kind} min_horizon must be an int in 1…{horizon} (the policy's H), got {min_horizon!r}")
    if max_horizon is not None and not (isinstance(max_horizon, int) and min_horizon <= max_horizon <= horizon):
        raise ValueError(f"{kind} max_horizon must be an int in {min_horizon}…{horizon} "
                         f"(min_horizon … the policy's H) or None, got {max_horizon!r}")
