"""a3_jax: A³ (Adaptive Action Acceptance) for flow-matching action-chunking policies, in JAX.

`a3_jax.commit(params, obs, key, policy=..., config=A3Config())` samples K chunks, picks the medoid
of the dominant mode as the draft and commits its longest prefix that survives two batched
inpainting checks. See DESIGN.md §4 for the stages and README.md for a tour.
"""

from a3_jax import _xla_flags

_xla_flags.set_cpu_flags()  # before JAX creates its CPU client; see _xla_flags for why.

from a3_jax.commit import commit  # noqa: E402
from a3_jax.commitment import CommitInfo, Commitment  # noqa: E402
from a3_jax.config import A3Config  # noqa: E402
from a3_jax.policy import FlaxPolicy, FlowPolicy, Normalization, PolicyParams, normalization  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "A3Config", "CommitInfo", "Commitment", "commit",
    "FlaxPolicy", "FlowPolicy", "Normalization", "PolicyParams", "normalization",
]
