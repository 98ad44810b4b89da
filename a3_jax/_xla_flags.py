"""XLA flags that keep batched MJX usable on the CPU backend.

With jax 0.10 on CPU, batched MJX was seen to hang inside `block_until_ready` at batch >= 512 and to
slow sharply with joint-chain depth; turning off XLA:CPU's fusion emitters and its
concurrency-optimised scheduler cured both. The flags name only the CPU backend, so they are inert on
GPU. They must be in the environment before JAX creates its CPU client, which is why `a3_jax` sets
them on import; a flag the user already set (to any value) is left as it is.
"""

import os

CPU_FLAGS = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_cpu_enable_concurrency_optimized_scheduler=false",
)


def with_cpu_flags(xla_flags: str) -> str:
    """Returns `xla_flags` with every flag of `CPU_FLAGS` the string does not already name appended."""
    present = {token.split("=", 1)[0] for token in xla_flags.split()}
    missing = [flag for flag in CPU_FLAGS if flag.split("=", 1)[0] not in present]
    return " ".join([xla_flags.strip(), *missing]).strip()


def set_cpu_flags() -> None:
    """Adds `CPU_FLAGS` to `os.environ['XLA_FLAGS']` without clobbering flags already there."""
    os.environ["XLA_FLAGS"] = with_cpu_flags(os.environ.get("XLA_FLAGS", ""))
