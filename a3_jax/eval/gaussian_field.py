"""The exact flow of a correlated Gaussian over a chunk's H positions, whose conditionals are known.

Data `a ~ N(μ, Σ)` over positions (μ `(H,)`, Σ `(H, H)`), the same law independently for every action
dim. In openpi time (`x_t = t·ε + (1 − t)·a`, `t = 1` noise) the marginal is
`x_t ~ N((1 − t)·μ, S_t)`, `S_t = t²·I + (1 − t)²·Σ`, and the exact velocity `v = E[ε − a | x_t]` is
linear in `x_t`:

    v(x, t) = (t·I − (1 − t)·Σ) · S_t⁻¹ · (x − (1 − t)·μ) − μ.

Holding positions C at values c, the exact conditional mean of the free positions F is
`μ_F + Σ_FC · Σ_CC⁻¹ · (c − μ_C)`: the reference against which inpainting is measured
(`a3_jax.eval.conditioning`).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array


class GaussianField(NamedTuple):
    """A Gaussian over positions and its exact flow-matching velocity.

    Attributes:
      mean: `(H,)` float32, μ.
      cov: `(H, H)` float32, Σ, symmetric positive definite.
    """

    mean: Array
    cov: Array

    def velocity(self, x_t: Array, t: Array) -> Array:
        """The exact velocity `E[ε − a | x_t]` at `x_t (H, A)`, flow time `t ∈ (0, 1]`, `(H, A)`."""
        h = self.mean.shape[0]
        s_t = t**2 * jnp.eye(h) + (1.0 - t) ** 2 * self.cov
        y = jnp.linalg.solve(s_t, x_t - (1.0 - t) * self.mean[:, None])
        return (t * jnp.eye(h) - (1.0 - t) * self.cov) @ y - self.mean[:, None]

    def conditional_mean(self, known: np.ndarray, mask: np.ndarray) -> np.ndarray:
        """`E[a | a_C = known_C]`, `(H, A)` (NumPy, float64): `known` on C, the exact mean on F.

        Args:
          known: `(H, A)` values of the held positions (only rows in `mask` are read).
          mask: `(H,)` bool, True = held (C).
        """
        mu, cov = np.asarray(self.mean, np.float64), np.asarray(self.cov, np.float64)
        known, c = np.asarray(known, np.float64), np.asarray(mask, bool)
        out = np.broadcast_to(mu[:, None], known.shape).copy()
        out[c] = known[c]
        if c.any():
            f = ~c
            gain = cov[np.ix_(f, c)] @ np.linalg.inv(cov[np.ix_(c, c)])
            out[f] += gain @ (known[c] - mu[c][:, None])
        return out


def ar1(horizon: int, rho: float) -> GaussianField:
    """Zero mean, unit variances, `Σ_ij = ρ^|i − j|`: neighbouring positions correlate by ρ."""
    if not (horizon >= 1 and 0 <= rho < 1):
        raise ValueError(f"need horizon ≥ 1 and 0 ≤ rho < 1, got {horizon}, {rho}")
    pos = np.arange(horizon)
    cov = rho ** np.abs(pos[:, None] - pos[None, :])
    return GaussianField(jnp.zeros((horizon,), jnp.float32), jnp.asarray(cov, jnp.float32))
