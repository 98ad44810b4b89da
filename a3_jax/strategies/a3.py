"""`a3(config)`: A³'s commitment decision as a strategy (paper defaults or the released-code options)."""

import dataclasses

import jax

from a3_jax.commit import A3Config, Commitment, commit
from a3_jax.policy import FlowPolicy

Array = jax.Array


@dataclasses.dataclass(frozen=True)
class A3:
    """A³ (`a3_jax.commit`); memoryless, so its state is the empty tuple."""

    policy: FlowPolicy
    config: A3Config = A3Config()
    label: str | None = None  # the name results carry, e.g. `a3:delta_scale=0.5`; default a3/a3-released

    @property
    def name(self) -> str:
        if self.label:
            return self.label
        return "a3-released" if self.config.verification == "released" else "a3"

    def init(self) -> tuple:
        return ()

    def plan(self, params, obs, key: Array, state: tuple) -> tuple[Commitment, tuple]:
        return commit(params, obs, key, policy=self.policy, config=self.config), state
