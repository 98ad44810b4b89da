"""Test-time observation perturbations: wrappers that change what the policy sees, not the physics.

They stand in for the paper's image masking and blur (Table 4) on our state observations:

    env = perturb.Noise(env, scale=0.02)         # obs + N(0, 0.02^2), fresh every step
    env = perturb.Mask(env, fraction=0.3)        # 30 % of the obs dims zeroed
    env = perturb.Stale(env, delay=3)            # the policy sees the obs from 3 steps ago
    env = perturb.wrap(env, "noise:0.02+stale:3")   # the same from a spec string (CLI)

A wrapper has the interface of the env it wraps (`reset`, `step`, `name`, `obs_dim`, `action_dim`,
`action_scale`, ..., `unwrapped`) and is itself a frozen, hashable dataclass. The inner env is
reset with the *same* key as without the wrapper, and `step` passes the action through unchanged,
so physics, rewards, success and every inner `info` entry are bit-identical to the unwrapped env's;
only `state.obs` differs. Wrappers compose: each perturbs its inner env's observation (so in
`"noise:0.01+stale:2"` the policy sees two-step-old noisy observations). The innermost wrapper keeps
the true observation in `info["clean_obs"]`; each wrapper keeps its own state in namespaced `info`
entries:

  - `Noise`: additive Gaussian noise of std `scale`, in observation units (metres for positions),
    on every dimension, redrawn every step (including at reset); key in `info["noise_key"]`.
  - `Mask`: `round(fraction * obs_dim)` dimensions set to 0 (their raw value, i.e. a dropped sensor
    reading). The subset is drawn at reset and fixed for the episode (`per_step=False`, default) or
    redrawn every step (`per_step=True`, spec `"mask:0.3:step"`); `info["obs_mask"]` (obs_dim,) bool,
    True where the dimension is kept.
  - `Stale`: the policy sees the observation from `delay` control steps ago (the initial
    observation until `delay` steps have passed). A ring buffer of the last `delay + 1` inner
    observations lives in `info["stale_buffer"]` ((delay + 1, obs_dim) float32).

Once `done`, a wrapped env is absorbing like the env itself: its state, observation included, no
longer changes. Nesting two wrappers of the same kind is rejected (their info entries would clash).
"""

import dataclasses
import functools
from typing import Any, Callable, ClassVar

import jax
import jax.numpy as jnp

from a3_jax import absorbing
from a3_jax.envs.base import State

_SALT = 0x0B5  # folded into the reset key for the wrapper's own randomness


@dataclasses.dataclass(frozen=True)
class ObservationWrapper:
    """Base of the perturbation wrappers; forwards every attribute it does not define to `env`."""

    env: Any

    KEYS: ClassVar[tuple[str, ...]] = ()  # info entries this wrapper owns

    def __getattr__(self, name):
        if name.startswith("__") or name == "env":
            raise AttributeError(name)
        return getattr(self.env, name)

    @property
    def unwrapped(self):
        return self.env.unwrapped

    def _init(self, key: jax.Array, obs: jax.Array) -> dict[str, jax.Array]:
        """The wrapper's info entries at reset, given the inner env's first observation."""
        return {}

    def _observe(self, obs: jax.Array, info: dict[str, jax.Array]) -> tuple[jax.Array, dict[str, jax.Array]]:
        """(inner env's observation, info) -> (observation the policy sees, updated info)."""
        raise NotImplementedError

    def reset(self, key: jax.Array) -> State:
        state = self.env.reset(key)
        clash = sorted(set(type(self).KEYS) & set(state.info))
        if clash:
            raise ValueError(f"{type(self).__name__} wraps an env that already has info {clash}; "
                             "nest at most one wrapper of each kind")
        info = dict(state.info)
        info.setdefault("clean_obs", state.obs)
        info.update(self._init(jax.random.fold_in(key, _SALT), state.obs))
        obs, info = self._observe(state.obs, info)
        return state.replace(obs=obs.astype(jnp.float32), info=info)

    def step(self, state: State, action: jax.Array) -> State:
        inner = self.env.step(state, action)
        info = dict(inner.info)
        if not isinstance(self.env, ObservationWrapper):  # innermost wrapper: record the truth
            info["clean_obs"] = inner.obs
        obs, info = self._observe(inner.obs, info)
        new = inner.replace(obs=obs.astype(jnp.float32), info=info)
        return absorbing.hold_finished(state.done, state, new)


@dataclasses.dataclass(frozen=True)
class Noise(ObservationWrapper):
    """Additive Gaussian observation noise of std `scale` (observation units), fresh every step."""

    scale: float = 0.0
    KEYS = ("noise_key",)

    def __post_init__(self):
        _check_scale(self.scale)

    def _init(self, key, obs):
        return {"noise_key": key}

    def _observe(self, obs, info):
        key, sub = jax.random.split(info["noise_key"])
        noisy = obs + self.scale * jax.random.normal(sub, obs.shape, obs.dtype)
        return noisy, {**info, "noise_key": key}


@dataclasses.dataclass(frozen=True)
class Mask(ObservationWrapper):
    """Zeroes `round(fraction * obs_dim)` observation dimensions, per episode or per step."""

    fraction: float = 0.0
    per_step: bool = False
    KEYS = ("obs_mask", "mask_key")

    def __post_init__(self):
        _check_fraction(self.fraction)

    @property
    def num_masked(self) -> int:
        return int(round(self.fraction * self.env.obs_dim))

    def _draw(self, key):
        order = jax.random.permutation(key, self.env.obs_dim)
        return order >= self.num_masked  # True = kept; exactly num_masked dims dropped

    def _init(self, key, obs):
        key, sub = jax.random.split(key)
        return {"obs_mask": self._draw(sub), "mask_key": key}

    def _observe(self, obs, info):
        if self.per_step:
            key, sub = jax.random.split(info["mask_key"])
            info = {**info, "obs_mask": self._draw(sub), "mask_key": key}
        return jnp.where(info["obs_mask"], obs, 0.0), info


@dataclasses.dataclass(frozen=True)
class Stale(ObservationWrapper):
    """The policy sees the observation from `delay` control steps ago."""

    delay: int = 0
    KEYS = ("stale_buffer",)

    def __post_init__(self):
        _check_delay(self.delay)

    def _init(self, key, obs):
        return {"stale_buffer": jnp.tile(obs[None], (self.delay + 1, 1))}

    def _observe(self, obs, info):
        # slot of step t is t mod (delay + 1); the oldest slot (t - delay) is the next one
        size = self.delay + 1
        t = info["step"]
        buffer = info["stale_buffer"].at[jnp.mod(t, size)].set(obs)
        return buffer[jnp.mod(t + 1, size)], {**info, "stale_buffer": buffer}


def _check_scale(scale):
    if not scale >= 0:
        raise ValueError(f"noise scale must be >= 0, got {scale}")


def _check_fraction(fraction):
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"mask fraction must be in [0, 1], got {fraction}")


def _check_delay(delay):
    if not (isinstance(delay, int) and delay >= 0):
        raise ValueError(f"stale delay must be an int >= 0, got {delay!r}")


FORMS = (
    "noise:SCALE          Gaussian noise of std SCALE (observation units)",
    "mask:FRACTION        zero that fraction of obs dims (subset fixed per episode)",
    "mask:FRACTION:step   ... subset redrawn every step",
    "stale:K              observation from K control steps ago",
    "none                 no perturbation",
)


def _parse_one(part: str):
    kind, *args = part.split(":")
    if kind == "none" and not args:
        return None
    if kind == "noise" and len(args) == 1:
        scale = float(args[0])
        _check_scale(scale)
        return functools.partial(Noise, scale=scale)
    if kind == "mask" and (len(args) == 1 or (len(args) == 2 and args[1] == "step")):
        fraction = float(args[0])
        _check_fraction(fraction)
        return functools.partial(Mask, fraction=fraction, per_step=len(args) == 2)
    if kind == "stale" and len(args) == 1:
        delay = int(args[0])
        _check_delay(delay)
        return functools.partial(Stale, delay=delay)
    raise ValueError("malformed")


def parse(spec: str) -> Callable[[Any], Any]:
    """Parses a perturbation spec into `wrap_fn(env) -> wrapped env`.

    Args:
      spec: one or more of `noise:SCALE`, `mask:FRACTION`, `mask:FRACTION:step`, `stale:K`, `none`,
        joined by `+` (applied left to right, the first innermost), e.g. `"noise:0.01+stale:2"`.

    Raises:
      ValueError: unknown kind or malformed or out-of-range value, with the valid forms.
    """
    makers = []
    for part in [p.strip() for p in spec.split("+") if p.strip()]:
        try:
            maker = _parse_one(part)
        except ValueError as err:
            detail = "" if str(err) == "malformed" else f" ({err})"
            raise ValueError(
                f"bad perturbation spec {part!r}{detail}; valid forms, joined by '+':\n  " + "\n  ".join(FORMS)
            ) from None
        if maker is not None:
            makers.append(maker)

    def wrap_fn(env):
        for make in makers:
            env = make(env)
        return env

    return wrap_fn


def wrap(env, spec: str):
    """`parse(spec)(env)`: the env with the perturbations of `spec` applied."""
    return parse(spec)(env)
