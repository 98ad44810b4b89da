"""How strongly verification's inpainting queries condition on their contexts, hard vs guided.

A³'s stage 4 re-decodes each draft position with a context held at the draft; the check only means
"invariant given the context" if the re-decoding actually depends on the context. Two measurements:

- `gaussian_conditioning`: on the exact field of a correlated Gaussian (`gaussian_field`), the
  Monte-Carlo mean of the re-decoded free positions against the exact conditional mean, as a mean
  absolute error and as the fraction of the exact shift `E[a_F | a_C] − E[a_F]` achieved (0 = the
  context is ignored, 1 = exact conditioning).
- `policy_conditioning`: a policy on given observations. A³ (stages 1–3) drafts; every position i
  is then re-decoded under four contexts: none, the prefix `j < i` (= C_seq_i), all others `j ≠ i`,
  and the invariance context C_inv_i. Reported per context: the pass rate of the acceptance test
  and the mean |re-decoded − draft|. A context that conditions raises the first and lowers the
  second relative to none. The four contexts of one position share one noise (common random
  numbers), so their differences are the context's alone.
"""

from typing import Any, NamedTuple, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from a3_jax import select, verify
from a3_jax.commit import commit
from a3_jax.config import A3Config
from a3_jax.eval.gaussian_field import GaussianField, ar1
from a3_jax.flow import VelocityFn
from a3_jax.policy import FlowPolicy, normalization

Array = jax.Array

CONTEXTS = ("none", "prefix", "others", "invariance")


class Shift(NamedTuple):
    """How far a re-decoding's mean moved toward the exact conditional mean.

    Attributes:
      error: mean |mean_F − exact_F| over the free entries, data units.
      fraction: `⟨mean_F − prior_F, s⟩ / ⟨s, s⟩`, `s = exact_F − prior_F`, the share of the exact
        conditional shift achieved along its own direction (NaN when the exact shift is zero).
    """

    error: float
    fraction: float


def shift(mean: np.ndarray, exact: np.ndarray, prior: np.ndarray, mask: np.ndarray) -> Shift:
    """`Shift` of a re-decoded mean `(H, A)` against the exact conditional and prior means `(H, A)`.

    `mask` is `(H,)` bool, True = held; only the free rows are compared.
    """
    free = ~np.asarray(mask, bool)
    got, want, base = (np.asarray(x, np.float64)[free] for x in (mean, exact, prior))
    s = want - base
    norm = float(np.sum(s * s))
    fraction = float(np.sum((got - base) * s) / norm) if norm > 0 else float("nan")
    return Shift(float(np.mean(np.abs(got - want))), fraction)


def redecoded_mean(velocity_fn: VelocityFn, known: Array, mask: Array, key: Array, *,
                   num_samples: int, num_steps: int, inpainting: str,
                   max_guidance: float = 5.0) -> Array:
    """Mean over `num_samples` noises of `verify.reverify` with one context, `(H, A)`.

    Args:
      velocity_fn: `(x_t (H, A), t ()) -> (H, A)`.
      known: `(H, A)` the values held (the "draft").
      mask: `(H,)` bool, True = held.
      key: PRNG key of the noises.
      num_samples, num_steps: static ints.
      inpainting, max_guidance: see `verify.reverify`.
    """
    noise = jax.random.normal(key, (num_samples, *known.shape))
    masks = jnp.broadcast_to(mask, (num_samples, mask.shape[0]))
    out = verify.reverify(velocity_fn, known, masks, noise, num_steps, inpainting=inpainting,
                          max_guidance=max_guidance)
    return out.mean(axis=0)


def gaussian_conditioning(field: GaussianField, known: Array, mask: Array, key: Array, *,
                          num_samples: int, num_steps: int, inpainting: str,
                          max_guidance: float = 5.0) -> Shift:
    """`Shift` of the re-decoded free positions of `field` with `mask` held at `known` `(H, A)`."""
    mean = jax.jit(lambda field, known, mask, key: redecoded_mean(
        field.velocity, known, mask, key, num_samples=num_samples, num_steps=num_steps,
        inpainting=inpainting, max_guidance=max_guidance))(field, known, mask, key)
    prior = np.broadcast_to(np.asarray(field.mean)[:, None], known.shape)
    return shift(np.asarray(mean), field.conditional_mean(known, mask), prior, mask)


def gaussian_table(*, horizon: int = 10, rho: float = 0.9, value: float = 2.0,
                   steps: Sequence[int] = (3, 5, 10), inpaintings: Sequence[str] = verify.INPAINTINGS,
                   num_samples: int = 4096, max_guidance: float = 5.0, seed: int = 0) -> list[dict]:
    """`gaussian_conditioning` on `ar1(horizon, rho)`, one action dim, held positions at `value`.

    Contexts: `first` (position 0 held), `prefix` (the first half held), `others` (all but the
    last held). One row per context, inpainting and step count, with the exact free mean.
    """
    field = ar1(horizon, rho)
    pos = np.arange(horizon)
    contexts = {"first": pos == 0, "prefix": pos < horizon // 2, "others": pos < horizon - 1}
    known = jnp.full((horizon, 1), value, jnp.float32)
    rows = []
    for name, mask in contexts.items():
        exact = field.conditional_mean(known, mask)[~mask]
        for inpainting in inpaintings:
            for n in steps:
                result = gaussian_conditioning(field, known, jnp.asarray(mask), jax.random.key(seed),
                                               num_samples=num_samples, num_steps=n,
                                               inpainting=inpainting, max_guidance=max_guidance)
                rows.append({"context": name, "inpainting": inpainting, "steps": n,
                             "exact_free_mean": float(exact.mean()), **result._asdict()})
    return rows


def context_masks(consensus: Array) -> Array:
    """The four contexts of every position, `(4, H, H)` bool in `CONTEXTS` order.

    `[c, i, j]` is True when context c of the query at position i holds position j.
    """
    inv, seq = verify.contexts(consensus)
    h = consensus.shape[0]
    return jnp.stack([jnp.zeros((h, h), bool), seq, ~jnp.eye(h, dtype=bool), inv])


def deviations(velocity_fn: VelocityFn, draft: Array, consensus: Array, noise: Array, *,
               num_steps: int, inpainting: str, max_guidance: float = 5.0) -> Array:
    """|re-decoded − draft| at each query's own position, `(4, H, A)` (contexts × positions × dims).

    Args:
      velocity_fn: the verifier's velocity on one observation's context.
      draft: `(H, A)` normalised draft.
      consensus: `(H,)` R_j (orders the invariance contexts).
      noise: `(H, H, A)`, one noise per position, shared by its four contexts.
      num_steps, inpainting, max_guidance: see `verify.reverify`.
    """
    h = draft.shape[0]
    masks = context_masks(consensus).reshape(len(CONTEXTS) * h, h)
    out = verify.reverify(velocity_fn, draft, masks, jnp.tile(noise, (len(CONTEXTS), 1, 1)), num_steps,
                          inpainting=inpainting, max_guidance=max_guidance)
    pos = jnp.tile(jnp.arange(h), len(CONTEXTS))
    return jnp.abs(out[jnp.arange(len(CONTEXTS) * h), pos] - draft[pos]).reshape(len(CONTEXTS), h, -1)


def policy_conditioning(policy: FlowPolicy, params: Any, observations: Any, key: Array, *,
                        steps: Sequence[int] = (3, 5, 10),
                        inpaintings: Sequence[str] = verify.INPAINTINGS,
                        config: A3Config = A3Config()) -> list[dict]:
    """Pass rates and deviations of the four contexts on `policy` at each observation.

    Args:
      policy, params: the policy (drafts and verifies).
      observations: a batch of N observations (leading axis N on every leaf), as `commit` takes them.
      key: PRNG key; observation n uses `fold_in(key, n)` for its decision and its noises.
      steps: verification Euler step counts to measure.
      inpaintings: inpainting methods to measure.
      config: the A³ settings of the draft (stages 1–3), δ and the gripper dims.

    Returns:
      One row per inpainting and step count: `pass_rate`, `deviation` (mean |ã − a| over the
      continuous dims, normalised units) and `pass_by_position` `(H,)`, each keyed by context;
      `a3_pass_rate` (invariance and prefix both pass) and `a3_horizon` (mean l*, Eq. 10).
    """
    h, a = policy.horizon, policy.action_dim
    continuous = a - config.gripper_dims
    n = jax.tree_util.tree_leaves(observations)[0].shape[0]
    keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.arange(n))

    @jax.jit
    def drafts(obs, k):
        out = commit(params, obs, jax.random.split(k)[0], policy=policy, config=config)
        return normalization(policy, params).normalize(out.actions), out.info.consensus

    draft, consensus = jax.vmap(drafts)(observations, keys)
    noise = jax.vmap(lambda k: jax.random.normal(jax.random.split(k)[1], (h, h, a)))(keys)
    by_context = lambda f: {c: f(i) for i, c in enumerate(CONTEXTS)}
    rows = []
    for inpainting in inpaintings:
        for num_steps in steps:
            def one(obs, d, r, e):
                ctx = policy.encode(params, obs)
                return deviations(lambda x, t: policy.velocity(params, ctx, x, t), d, r, e,
                                  num_steps=num_steps, inpainting=inpainting,
                                  max_guidance=config.max_guidance)

            dev = np.asarray(jax.jit(jax.vmap(one))(observations, draft, consensus, noise))[..., :continuous]
            passed = np.all(dev < config.delta_scale, axis=-1)  # (N, 4, H)
            inv, seq = passed[:, CONTEXTS.index("invariance")], passed[:, CONTEXTS.index("prefix")]
            horizon = jax.vmap(lambda v, s: select.committed_horizon(v, s, 1, h))(inv, seq)
            rows.append({
                "inpainting": inpainting, "steps": num_steps, "observations": n,
                "pass_rate": by_context(lambda i: float(passed[:, i].mean())),
                "deviation": by_context(lambda i: float(dev[:, i].mean())),
                "pass_by_position": by_context(lambda i: passed[:, i].mean(0).round(4).tolist()),
                "a3_pass_rate": float((inv & seq).mean()), "a3_horizon": float(np.mean(horizon)),
            })
    return rows
