"""Analytic flow policies whose A³ decision is known, shared by the tests."""

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from a3_jax.policy import Normalization


@dataclasses.dataclass(frozen=True)
class TargetPolicy:
    """Flows every noise exactly onto `target = obs` broadcast over the chunk: deterministic.

    Positions ≥ `scatter_from` get the zero field instead, so they stay at their noise: samples
    agree up to `scatter_from` and scatter (std 1, normalised units) beyond it.
    """

    horizon: int = 8
    action_dim: int = 4
    scatter_from: int | None = None

    def encode(self, params, obs):
        return jnp.broadcast_to(obs, (self.horizon, self.action_dim))

    def velocity(self, params, ctx, x_t, t):
        v = (x_t - ctx) / t
        if self.scatter_from is None:
            return v
        free = jnp.arange(self.horizon)[:, None] >= self.scatter_from
        return jnp.where(free, 0.0, v)


@dataclasses.dataclass(frozen=True)
class BimodalPolicy:
    """Noise with first entry above `split` flows to mode +c, the rest to mode −c.

    P(mode +c) = P(ε > split) for ε ~ N(0, 1); each sample's mode is the sign of its first entry.
    """

    horizon: int = 8
    action_dim: int = 3
    split: float = -0.674  # P(ε > split) ≈ 0.75
    c: float = 2.0

    def encode(self, params, obs):
        return obs

    def velocity(self, params, ctx, x_t, t):
        target = jnp.where(x_t[0, 0] > self.split, self.c, -self.c) * jnp.ones_like(x_t)
        return (x_t - target) / t


@dataclasses.dataclass(frozen=True)
class NormalizedTargetPolicy(TargetPolicy):
    """`TargetPolicy` with action normalisation carried in its params."""

    def normalization(self, params):
        return Normalization(params["mean"], params["std"])


@dataclasses.dataclass(frozen=True)
class NanPolicy(TargetPolicy):
    def velocity(self, params, ctx, x_t, t):
        return jnp.full_like(x_t, jnp.nan)


@dataclasses.dataclass(frozen=True)
class ParamTargetPolicy(TargetPolicy):
    """Target = params["target"]: separate verifier params can disagree with the sampler."""

    def velocity(self, params, ctx, x_t, t):
        return (x_t - params["target"]) / t


@dataclasses.dataclass(frozen=True)
class CoupledTargetPolicy(TargetPolicy):
    """`TargetPolicy` plus a pull of every position toward the chunk mean: positions see each other,
    so what a verification query holds changes its re-decoding, and few Euler steps leave samples
    that re-decode differently (verification fails at varying positions)."""

    def velocity(self, params, ctx, x_t, t):
        return (x_t - ctx) / t + jnp.tanh(x_t.mean(0, keepdims=True) - x_t)


@dataclasses.dataclass(frozen=True)
class RampPolicy:
    """Flows every noise exactly onto `obs[0] + j` at position j, every dim: deterministic, and
    each entry tells which decision (obs) and which position produced it."""

    horizon: int = 4
    action_dim: int = 2

    def encode(self, params, obs):
        ramp = obs[0] + jnp.arange(self.horizon, dtype=jnp.float32)
        return jnp.broadcast_to(ramp[:, None], (self.horizon, self.action_dim))

    def velocity(self, params, ctx, x_t, t):
        return (x_t - ctx) / t


def keys(n, seed=0):
    return jax.random.split(jax.random.key(seed), n)


@dataclasses.dataclass(frozen=True)
class _Wrapper:
    """A policy built on `base`: its horizon H and action dimension A are base's."""

    base: Any

    @property
    def horizon(self):
        return self.base.horizon

    @property
    def action_dim(self):
        return self.base.action_dim


@dataclasses.dataclass(frozen=True)
class NonFiniteMidway(_Wrapper):
    """`base`'s plans (a `toy_env.PointPolicy`), but every action `value` (NaN or ±inf) once a point
    whose goal has x > 0 is within `radius` of it: those `PointReach` environments break mid-episode
    (or at their first decision if they start that close), the others (goal x ≤ 0) never do."""

    radius: float = 0.6
    value: float = float("nan")

    def encode(self, params, obs):
        broken = (obs[2] > 0) & (jnp.linalg.norm(obs[2:] - obs[:2]) < self.radius)
        return self.base.encode(params, obs), broken

    def velocity(self, params, ctx, x_t, t):
        plan, broken = ctx
        return jnp.where(broken, self.value, self.base.velocity(params, plan, x_t, t))


@dataclasses.dataclass(frozen=True)
class AttentivePolicy(_Wrapper):
    """`base`'s chunks, plus a hand-made action self-attention whose AutoHorizon answer is known.

    `attention(params, ctx, x_t, t) -> (2, H, H)`: head 0 follows the diagonal up to query k − 1,
    and every query from k on attends to column k − 1; head 1 is the diagonal. So the head-averaged
    centroid advances by 1 per query before k and by 1/2 from k on: a threshold in (1/2, 1] commits
    k, one ≤ 1/2 commits H. `k = clip(collapse_at + round(drift·(1 − t)), 1, H)`: with drift = N
    the Euler step s reads k = collapse_at + s.
    """

    collapse_at: int = 2
    drift: float = 0.0

    def encode(self, params, obs):
        return self.base.encode(params, obs)

    def velocity(self, params, ctx, x_t, t):
        return self.base.velocity(params, ctx, x_t, t)

    def attention(self, params, ctx, x_t, t):
        h = self.horizon
        k = jnp.clip(self.collapse_at + jnp.round(self.drift * (1.0 - t)), 1, h).astype(jnp.int32)
        queries = jnp.arange(h)
        collapse = jax.nn.one_hot(jnp.where(queries < k, queries, k - 1), h)
        return jnp.stack([collapse, jnp.eye(h)])
