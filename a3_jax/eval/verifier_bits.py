"""What a quantised verifier (`A3Config.verifier_bits`, the paper's W4A4 verifier) does to A³'s
decisions: the same observations and keys decided with the full-precision verifier and with each
quantised one, so every difference is the verifier's (the candidates and the draft are the
full-precision policy's in all of them).

`agreement` is pure NumPy over the horizons; `along_expert` makes the decisions on the states the
scripted expert visits (`mode_structure.expert_decisions`), with the task's bundled policy.
"""

import dataclasses

import jax
import numpy as np

from a3_jax import strategies
from a3_jax.eval.mode_structure import expert_decisions
from a3_jax.eval.tasks import load_task


def agreement(full: np.ndarray, quantized: np.ndarray) -> dict:
    """Horizons `(M,)` of M decisions with the full-precision and a quantised verifier:
    `{"decisions", "same", "mean_full", "mean_quantized", "mean_abs_diff", "shorter", "longer"}`
    (`same`, `shorter`, `longer`: fractions of the decisions; `shorter`: the quantised l* is shorter)."""
    full, quantized = np.asarray(full, np.int64), np.asarray(quantized, np.int64)
    if full.shape != quantized.shape or full.ndim != 1 or not full.size:
        raise ValueError(f"need two (M,) horizon arrays of one shape, got {full.shape}, {quantized.shape}")
    return {"decisions": int(full.size), "same": float(np.mean(full == quantized)),
            "mean_full": float(full.mean()), "mean_quantized": float(quantized.mean()),
            "mean_abs_diff": float(np.abs(full - quantized).mean()),
            "shorter": float(np.mean(quantized < full)), "longer": float(np.mean(quantized > full))}


def along_expert(task: str, bits: list[int], episodes: int, steps: int, every: int, spec: str = "a3",
                 seed: int = 0) -> list[dict]:
    """`agreement` of `spec` with `verifier_bits=b` against `spec` itself, for each b of `bits`, on
    the decisions every `every` control steps of `episodes` expert rollouts of `task`; one row each
    (`task`, `spec`, `bits` added)."""
    setup = load_task(task)
    base = strategies.parse(spec, setup.policy)
    if not hasattr(base, "config"):
        raise ValueError(f"{spec!r} is not an A³ strategy")
    variants = [base] + [dataclasses.replace(base, config=dataclasses.replace(base.config, verifier_bits=b))
                         for b in bits]
    plans = [jax.jit(jax.vmap(lambda obs, key, s=s: s.plan(setup.params, setup.observe(obs), key, ())[0].horizon))
             for s in variants]

    def decide(obs, keys):
        return [np.asarray(plan(obs, keys)) for plan in plans]

    horizons = [np.concatenate(h) for h in zip(*expert_decisions(setup, decide, episodes, steps, every, seed))]
    return [{"task": task, "spec": spec, "bits": b, **agreement(horizons[0], h)}
            for b, h in zip(bits, horizons[1:])]
