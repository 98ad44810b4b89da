"""a3_jax: A³ (Adaptive Action Acceptance) for flow-matching action-chunking policies, in JAX."""

from a3_jax import _xla_flags

_xla_flags.set_cpu_flags()  # before JAX creates its CPU client; see _xla_flags for why.

from a3_jax.policy import FlaxPolicy, FlowPolicy, Normalization, PolicyParams  # noqa: E402

__version__ = "0.1.0"
