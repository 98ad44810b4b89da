"""a3_jax: A³ (Adaptive Action Acceptance) for flow-matching action-chunking policies, in JAX.

`a3_jax.commit(params, obs, key, policy=..., config=A3Config())` samples K chunks, picks the medoid
of the dominant mode as the draft and commits its longest prefix that survives two batched
inpainting checks. `Fixed` and `A3` are the commitment strategies; `evaluate` (loaded on first use)
runs them on an environment. Programs that batch MJX on a CPU call `set_cpu_flags()` first (see
`a3_jax.xla_flags`); importing `a3_jax` leaves `XLA_FLAGS` alone. See DESIGN.md §4 for the stages,
README.md for a tour and docs/architecture.md for the layout.
"""

from a3_jax.commit import commit
from a3_jax.commitment import CommitInfo, Commitment
from a3_jax.config import A3Config
from a3_jax.policy import FlaxPolicy, FlowPolicy, Normalization, PolicyParams, normalization
from a3_jax.strategies import A3, Fixed, Strategy
from a3_jax.xla_flags import set_cpu_flags

__version__ = "0.1.0"

__all__ = [
    "A3Config", "CommitInfo", "Commitment", "commit",
    "FlaxPolicy", "FlowPolicy", "Normalization", "PolicyParams", "normalization",
    "A3", "Fixed", "Strategy",
    "evaluate",
    "set_cpu_flags",
]


def __getattr__(name: str):
    """`evaluate` is imported on first use: it pulls in the evaluation harness."""
    if name == "evaluate":
        from a3_jax.eval.evaluate import evaluate

        globals()["evaluate"] = evaluate
        return evaluate
    raise AttributeError(f"module 'a3_jax' has no attribute {name!r}")
