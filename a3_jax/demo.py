"""`a3 demo`: A³ decisions on an analytic flow policy whose right answer is known.

The policy flows noise exactly onto a fixed plan for the first `agree` positions and leaves the
rest at their noise, so its samples agree up to `agree` and scatter beyond: A³ should commit
`agree` actions (occasionally one or two more, when a scattered sample happens to re-confirm).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from a3_jax.commit import A3Config, commit


@dataclasses.dataclass(frozen=True)
class AgreeUpTo:
    """Samples agree on positions < `agree` (all flow to `obs`) and scatter after."""

    horizon: int = 10
    action_dim: int = 4
    agree: int = 4

    def encode(self, params, obs):
        return jnp.broadcast_to(obs, (self.horizon, self.action_dim))

    def velocity(self, params, ctx, x_t, t):
        free = jnp.arange(self.horizon)[:, None] >= self.agree
        return jnp.where(free, 0.0, (x_t - ctx) / t)


def run(decisions: int = 200, seed: int = 0) -> str:
    """Commits `decisions` times for each `agree` in 0 … H and tabulates the committed horizons."""
    lines = ["agree  mean l*  histogram of l* over 1..10 (paper config, K=8)"]
    keys = jax.random.split(jax.random.key(seed), decisions)
    for agree in range(0, 11, 2):
        policy = AgreeUpTo(agree=agree)
        horizons = jax.jit(jax.vmap(lambda k: commit(None, jnp.zeros(4), k, policy=policy,
                                                     config=A3Config()).horizon))(keys)
        hist = np.bincount(np.asarray(horizons), minlength=11)[1:]
        lines.append(f"{agree:>5}  {float(horizons.mean()):7.2f}  {hist.tolist()}")
    return "\n".join(lines)
