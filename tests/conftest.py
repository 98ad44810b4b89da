"""Test set-up: CPU only, and the XLA:CPU flags that keep batched MJX from hanging."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

from a3_jax import _xla_flags  # noqa: E402

_xla_flags.set_cpu_flags()
