"""The strategy interface: a policy call turned into a committed prefix (DESIGN §5).

A strategy is a frozen, hashable object with
  `init() -> state`: its per-environment memory at the start of an episode (a pytree, maybe empty);
  `plan(params, obs, key, state) -> (Commitment, state)`: one decision for one environment.
The rollout harness vmaps `plan` over the environments that need a decision, so every strategy is
measured the same way (success, committed horizons, forward calls, NFE).
"""

from typing import Any, NamedTuple, Protocol

import jax

from a3_jax.commit import Commitment
from a3_jax.policy import FlowPolicy

Array = jax.Array


class Strategy(Protocol):
    name: str
    policy: FlowPolicy

    def init(self) -> Any: ...

    def plan(self, params: Any, obs: Any, key: Array, state: Any) -> tuple[Commitment, Any]: ...


class SampleInfo(NamedTuple):
    """Diagnostics of strategies that draw one chunk: `nfe` () int32 velocity evaluations."""

    nfe: Array
