"""XLA flags that keep batched MJX usable on the CPU backend of jaxlib 0.10: `set_cpu_flags()`.

With jax 0.10 on CPU, batched MJX was seen to hang inside `block_until_ready` at batch >= 512 and to
slow sharply with joint-chain depth; turning off XLA:CPU's fusion emitters and its
concurrency-optimised scheduler cured both. XLA reads them from the environment when JAX creates
its CPU client, so `set_cpu_flags()` must run before anything touches a device; importing `a3_jax`
does not set them (the `a3` command, the benchmarks and the tests call it first thing). A flag the
user already set (to any value) is left as it is.

Only jaxlib 0.10 gets them: jaxlib 0.11 (the GPU image, measured on an H100 on 2026-12-13) no longer
knows `--xla_cpu_use_fusion_emitters` and aborts at start-up on an unknown flag ("Unknown flag in
XLA_FLAGS"), so setting it there would break every program.
"""

import importlib.metadata
import os
import sys

CPU_FLAGS = (
    "--xla_cpu_use_fusion_emitters=false",
    "--xla_cpu_enable_concurrency_optimized_scheduler=false",
)


def with_cpu_flags(xla_flags: str) -> str:
    """Returns `xla_flags` with every flag of `CPU_FLAGS` the string does not already name appended."""
    present = {token.split("=", 1)[0] for token in xla_flags.split()}
    missing = [flag for flag in CPU_FLAGS if flag.split("=", 1)[0] not in present]
    return " ".join([xla_flags.strip(), *missing]).strip()


def needs_cpu_flags(jaxlib_version: str | None = None) -> bool:
    """Whether this jaxlib (default: the installed one) is the 0.10 series that needs and knows them."""
    if jaxlib_version is None:
        try:
            jaxlib_version = importlib.metadata.version("jaxlib")
        except importlib.metadata.PackageNotFoundError:
            return False
    return jaxlib_version.split(".")[:2] == ["0", "10"]


def _backends_exist() -> bool:
    """Whether JAX has created its backends; False without importing JAX when it is not loaded."""
    xla_bridge = sys.modules.get("jax._src.xla_bridge")  # private, but the one place JAX says so
    return xla_bridge is not None and xla_bridge.backends_are_initialized()


def set_cpu_flags() -> None:
    """Adds `CPU_FLAGS` to `os.environ['XLA_FLAGS']` on jaxlib 0.10, keeping flags already there.

    Idempotent, and a no-op on other jaxlib versions. Call it before JAX creates a backend (before
    the first array or `jax.devices()`); importing `a3_jax` and `jax` is fine.

    Raises:
      RuntimeError: flags are missing and JAX's backends already exist, so XLA would ignore them.
    """
    if not needs_cpu_flags():
        return
    current = os.environ.get("XLA_FLAGS", "")
    flags = with_cpu_flags(current)
    if flags == current.strip():
        return
    if _backends_exist():
        raise RuntimeError("a3_jax.set_cpu_flags() must run before JAX creates its backends (before the "
                           "first array or jax.devices()); call it first thing, or set XLA_FLAGS="
                           f"{' '.join(CPU_FLAGS)!r} in the environment")
    os.environ["XLA_FLAGS"] = flags


DETERMINISTIC_FLAG = "--xla_gpu_deterministic_ops=true"
"""Deterministic GPU kernels: two runs with one seed then give the same episodes (measured on an
H200, A³ on stack, 1000 episodes: 105 differed without it, 0 with it; README "Reproducibility")."""


def set_deterministic() -> None:
    """Adds `DETERMINISTIC_FLAG` to `os.environ['XLA_FLAGS']` unless the flag is named there already.

    Call it before JAX creates a backend, as `set_cpu_flags`. Harmless on the CPU (already
    deterministic); on a GPU it trades some speed for bit-identical reruns.

    Raises:
      RuntimeError: the flag is missing and JAX's backends already exist, so XLA would ignore it.
    """
    current = os.environ.get("XLA_FLAGS", "")
    name = DETERMINISTIC_FLAG.split("=", 1)[0]
    if name in {token.split("=", 1)[0] for token in current.split()}:
        return
    if _backends_exist():
        raise RuntimeError("a3_jax.xla_flags.set_deterministic() must run before JAX creates its backends; "
                           f"or set XLA_FLAGS={DETERMINISTIC_FLAG!r} in the environment")
    os.environ["XLA_FLAGS"] = f"{current.strip()} {DETERMINISTIC_FLAG}".strip()
