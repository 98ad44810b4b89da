"""The frozen prefix of a decision under inference delay, held in its chunk by inpainting.

On a robot the next decision is computed while the current commitment executes (real-time
chunking, Black et al. 2025). With an inference delay of d control steps, the chunk predicted from
the observation at time τ covers τ … τ + H − 1, but its actions can start only at τ + d: positions
0 … d − 1 are the previous decision's actions that execute during the computation. A delay-aware
strategy freezes them into the new chunk (`Frozen.actions`), so the positions it will execute
continue them; the harness (`a3_jax.eval.delay`) executes the chunk from position d on.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from a3_jax import flow
from a3_jax.policy import Normalization
from a3_jax.spread import batch_map

Array = jax.Array

INPAINTINGS = ("hard", "guided")


OVERLAPS = ("exp", "linear", "none")


class Frozen(NamedTuple):
    """The actions that execute while a decision is computed, and the previous chunk beyond them.

    Attributes:
      actions: `(d, A)` float32, denormalised (the queue's units): the previous decision's actions
        at times τ … τ + d − 1, in order.
      valid: () bool, there is a previous decision (False at an episode's first decision, which is
        computed before the episode starts: nothing executes during it, nothing is frozen).
      overlap: `(H, A)` float32 denormalised or None: the previous decision's whole chunk aligned to
        this one (position i holds its prediction for time τ + i; the first d are `actions`), zeros
        past `overlap_end`. What real-time chunking's soft mask pulls toward (`weights`). The
        harnesses always fill it; None: the frozen actions only.
      overlap_end: () int32 or None: the positions 0 … overlap_end − 1 that `overlap` covers
        (H − s, s the actions executed between the two decisions' observations).
    """

    actions: Array
    valid: Array
    overlap: Array | None = None
    overlap_end: Array | None = None


def weights(d: int, end: Array, horizon: int, schedule: str) -> Array:
    """`(H,)` real-time chunking's guidance weights (Black et al. 2025, Eq. 5): 1 on the d frozen
    positions; on the overlap d ≤ i < end, `c_i·(e^{c_i} − 1)/(e − 1)` (`"exp"`) or `c_i`
    (`"linear"`) with `c_i = (end − i)/(end − d + 1)`, decaying from below 1 toward 0; 0 from `end` on
    (and on the overlap for `"none"`: RTC's hard masking). `end` is clipped to d … H."""
    if schedule not in OVERLAPS:
        raise ValueError(f"overlap schedule must be one of {OVERLAPS}, got {schedule!r}")
    i = jnp.arange(horizon, dtype=jnp.float32)
    end = jnp.clip(jnp.asarray(end, jnp.float32), d, horizon)
    c = jnp.clip((end - i) / (end - d + 1.0), 0.0, 1.0)
    soft = {"exp": c * jnp.expm1(c) / (jnp.e - 1.0), "linear": c, "none": jnp.zeros_like(c)}[schedule]
    return jnp.where(i < d, 1.0, jnp.where(i < end, soft, 0.0))


def guidance(frozen: Frozen, horizon: int, norm: Normalization, schedule: str) -> tuple[Array, Array]:
    """The previous chunk as a guidance target of an `(H, A)` chunk, in normalised units.

    Returns:
      `(known, w)`: `(H, A)` the frozen actions then the previous chunk's overlap (`frozen.overlap`;
      the frozen actions alone where it is None), `(H,)` `weights` (all 0 where not `frozen.valid`).
    """
    known, held = context(frozen, horizon, norm)
    d = frozen.actions.shape[0]
    if frozen.overlap is None:
        return known, held.astype(jnp.float32)
    aligned = jnp.where((jnp.arange(horizon) < d)[:, None], known, norm.normalize(frozen.overlap))
    return aligned, jnp.where(frozen.valid, weights(d, frozen.overlap_end, horizon, schedule), 0.0)


def context(frozen: Frozen, horizon: int, norm: Normalization) -> tuple[Array, Array]:
    """The frozen actions as an inpainting context of an `(H, A)` chunk, in normalised units.

    Returns:
      `(known, held)`: `(H, A)` the frozen actions normalised at positions 0 … d − 1 (zeros after),
      `(H,)` bool, positions held (the first d where `frozen.valid`, none otherwise).
    """
    d, a = frozen.actions.shape
    if d > horizon:
        raise ValueError(f"a frozen prefix of {d} actions does not fit a chunk of H={horizon}")
    known = jnp.zeros((horizon, a), jnp.float32).at[:d].set(norm.normalize(frozen.actions))
    held = (jnp.arange(horizon) < d) & frozen.valid
    return known, held


def hold(chunk: Array, frozen: Frozen) -> Array:
    """`(H, A)` denormalised `chunk` with its first d positions set to `frozen.actions` exactly (where
    `frozen.valid`): what a decision returns holds the actions that really execute, bit for bit."""
    d = frozen.actions.shape[0]
    held = (jnp.arange(chunk.shape[0]) < d) & frozen.valid
    padded = jnp.zeros_like(chunk).at[:d].set(frozen.actions.astype(chunk.dtype))
    return jnp.where(held[:, None], padded, chunk)


def sample_with_prefix(velocity_fn: flow.VelocityFn, key: Array, num_samples: int, known: Array,
                       held: Array, num_steps: int, inpainting: str = "hard",
                       max_guidance: float = 5.0, unroll: bool = False,
                       guide: Array | None = None, devices: int = 1) -> Array:
    """K chunks inpainted on a held prefix; the held positions equal `known` exactly.

    The noise is drawn as `sample.sample_chunks` draws it, so with nothing held the hard variant
    returns its chunks. `"hard"`: `flow.inpaint` (replacement before every velocity call);
    `"guided"`: `flow.guided_inpaint` with the weights `guide` (default: 1 on the held positions, 0
    elsewhere, real-time chunking's hard masking; `weights` gives its soft mask), then the held
    positions set.

    Args:
      velocity_fn: `(x_t (H, A), t ()) -> (H, A)`.
      key: PRNG key of the K noises.
      num_samples: K ≥ 1 (static).
      known: `(H, A)` normalised; held `(H,)` bool (see `context`).
      num_steps: Euler steps (static).
      inpainting: `"hard"` or `"guided"`; max_guidance: β of `"guided"`.
      unroll: unroll the Euler loop (see `flow.sample`).
      guide: `(H,)` the guidance weights of `"guided"` on `known` (see `guidance`); ignored by `"hard"`.
      devices: devices sharing the K samples (inside `spread.over_devices`; 1: plain vmap).

    Returns:
      `(K, H, A)` normalised chunks.
    """
    if inpainting not in INPAINTINGS:
        raise ValueError(f"inpainting must be one of {INPAINTINGS}, got {inpainting!r}")
    h, a = known.shape
    noise = jax.random.normal(key, (num_samples, h, a))

    def one(eps):
        if inpainting == "hard":
            return flow.inpaint(velocity_fn, eps, known, held, num_steps, unroll)
        w = held.astype(known.dtype) if guide is None else guide
        out = flow.guided_inpaint(velocity_fn, eps, known, w, num_steps, max_guidance, unroll)
        return jnp.where(held[:, None], known, out)

    return batch_map(one, noise, devices=devices)
