"""JAX's persistent compilation cache for the `a3` command: `enable()` (on by default there).

A compiled program is written to disk and read back by the next process that compiles the same
program, so a second `a3 eval` skips XLA's compile (the rollout's is most of a cold run's time on
a CPU). JAX's default thresholds keep programs that compiled in under a second and let the backend
raise the size threshold; both are set to cache every program, since on a CPU the many small
programs add up. The directory is `$A3_JAX_CACHE` if set, else `$XDG_CACHE_HOME/a3_jax/jax`
(`~/.cache/a3_jax/jax`); a cache JAX was already given is used instead. The library never turns
it on by itself; `a3 --no-compile-cache` keeps it off.
"""

import os
from pathlib import Path


def default_dir() -> Path:
    """`$A3_JAX_CACHE`, else `$XDG_CACHE_HOME/a3_jax/jax`, else `~/.cache/a3_jax/jax`."""
    if os.environ.get("A3_JAX_CACHE"):
        return Path(os.environ["A3_JAX_CACHE"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base).expanduser() / "a3_jax" / "jax"


def enable(directory: str | Path | None = None) -> Path:
    """Turns JAX's persistent compilation cache on in `directory` (default `default_dir()`), for
    every program whatever its compile time or size; returns the directory. Call it before the
    first compile; imports JAX.

    A cache JAX already has (`JAX_COMPILATION_CACHE_DIR`, or a program's own
    `jax.config.update("jax_compilation_cache_dir", …)`) is kept as configured, and returned.
    """
    import jax  # noqa: PLC0415  (the CLI imports this module before it knows it needs JAX)

    if jax.config.jax_compilation_cache_dir:
        return Path(jax.config.jax_compilation_cache_dir)
    path = Path(directory) if directory is not None else default_dir()
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return path
