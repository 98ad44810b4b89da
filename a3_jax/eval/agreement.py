"""Does a cheaper A³ decide as A³ does? The same observations and keys decided by a reference A³
and by variants of it (fewer samples or Euler steps, a quantised verifier, another computation
dtype), on the states the scripted expert visits, with the task's bundled policy.

Beside the variants stands the reference decided again with other keys (`FRESH`): how many of its
own decisions a redraw of the noise moves. That is the tolerance a variant is judged by: one that
moves no more decisions than the noise does changes nothing that more episodes of the reference
would not change too.

A variant is `SPEC[@DTYPE]`: an A³ spec of the strategy grammar (`a3:verify_steps=2`), optionally
computed in another dtype (`models.with_compute`; `a3@bfloat16`: every network evaluation of the
decision in bf16, parameters as stored). `agreement` is pure NumPy over the horizons.
"""

import jax
import numpy as np

from a3_jax import models, strategies
from a3_jax.eval.mode_structure import expert_decisions
from a3_jax.eval.tasks import TaskSetup, load_task
from a3_jax.policy import FlowPolicy

FRESH = "fresh-noise"
"""The variant name of the reference decided with other keys (its tolerance)."""


def agreement(reference: np.ndarray, variant: np.ndarray) -> dict:
    """Horizons `(M,)` of M decisions by the reference and by a variant:
    `{"decisions", "same", "mean_reference", "mean_variant", "mean_abs_diff", "shorter", "longer"}`
    (`same`, `shorter`, `longer`: fractions of the decisions; `shorter`: the variant's l* is shorter)."""
    reference, variant = np.asarray(reference, np.int64), np.asarray(variant, np.int64)
    if reference.shape != variant.shape or reference.ndim != 1 or not reference.size:
        raise ValueError(f"need two (M,) horizon arrays of one shape, got {reference.shape}, {variant.shape}")
    return {"decisions": int(reference.size), "same": float(np.mean(reference == variant)),
            "mean_reference": float(reference.mean()), "mean_variant": float(variant.mean()),
            "mean_abs_diff": float(np.abs(reference - variant).mean()),
            "shorter": float(np.mean(variant < reference)), "longer": float(np.mean(variant > reference))}


def parse_variant(name: str, policy: FlowPolicy):
    """The A³ strategy of the variant `SPEC[@DTYPE]` on `policy` (recomputed in DTYPE if given).

    Raises:
      ValueError: SPEC is not an A³ spec, or `models.with_compute` refuses DTYPE or the policy.
    """
    spec, _, dtype = name.partition("@")
    if dtype:
        policy = models.with_compute(policy, dtype=dtype)
    strategy = strategies.parse(spec, policy)
    if not hasattr(strategy, "config"):
        raise ValueError(f"{spec!r} is not an A³ strategy")
    return strategy


def decisions(setup: TaskSetup, strategy, fresh: bool = False):
    """Jitted `(obs (B, …), keys (B,)) -> Commitment` (batched): the A³ `strategy`'s decisions on
    the task `setup`'s observations (A³ keeps no state); `fresh`: each key is folded with 1 first,
    so the same call draws other noise."""
    def decide(obs, key):
        key = jax.random.fold_in(key, 1) if fresh else key
        return strategy.plan(setup.params, setup.observe(obs), key, ())[0]
    return jax.jit(jax.vmap(decide))


def along_expert(task: str, variants: list[str], episodes: int, steps: int, every: int,
                 reference: str = "a3", seed: int = 0) -> list[dict]:
    """`agreement` of each variant (a name as `parse_variant` reads it, or `FRESH`) against
    `reference`, on the decisions every `every` control steps of `episodes` expert rollouts of
    `task`; one row each, with `task`, `reference`, `variant` and the decisions' network work
    (`nfe`: velocity evaluations per decision, the reference's as `nfe_reference`)."""
    setup = load_task(task)
    base = parse_variant(reference, setup.policy)
    chosen = [base if name == FRESH else parse_variant(name, setup.policy) for name in variants]
    plans = [decisions(setup, base)] + [decisions(setup, s, fresh=name == FRESH) for s, name in zip(chosen, variants)]

    def decide(obs, keys):
        return [np.asarray(plan(obs, keys).horizon) for plan in plans]

    horizons = [np.concatenate(h) for h in zip(*expert_decisions(setup, decide, episodes, steps, every, seed))]
    chunk = setup.policy.horizon
    return [{"task": task, "reference": reference, "variant": name, "nfe": s.config.nfe(chunk),
             "nfe_reference": base.config.nfe(chunk), **agreement(horizons[0], h)}
            for name, s, h in zip(variants, chosen, horizons[1:])]
