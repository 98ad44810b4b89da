"""Provenance of a results file: what code, on what machine, when.

Every results file the package or its benchmarks write carries `provenance(...)` under the key
`"meta"` (an evaluation's results file, each benchmark's JSON, a policy's `training.json`), so one
reader (`a3_jax.eval.run.merged_meta`, the benchmark tables) finds the same keys everywhere.
"""

import importlib.metadata
import os
import platform
import time
from typing import Any

import jax

KEYS = ("a3_jax", "jax", "jaxlib", "mujoco", "python", "platform", "device", "device_count",
        "process_count", "os", "processor", "cpu", "cpu_count", "xla_flags", "date")
"""The keys `provenance` always writes, in order."""


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def cpu_model(cpuinfo: str = "/proc/cpuinfo") -> str:
    """The CPU's model name and its widest vector extension, e.g. "AMD EPYC (avx512f)", from
    `cpuinfo` (else `platform.processor()`). XLA compiles CPU code for the host's instruction
    set, so two machines that differ here may round float sums differently."""
    try:
        with open(cpuinfo) as f:
            lines = f.read().splitlines()
    except OSError:
        return platform.processor() or platform.machine()
    fields = {key.strip(): value.strip() for key, value in (line.split(":", 1) for line in lines if ":" in line)}
    name = fields.get("model name") or platform.machine()  # the last core's entry; all alike
    flags = fields.get("flags", "").split()
    widest = next((f for f in ("avx512f", "avx2", "avx", "sse4_2", "asimd") if f in flags), None)
    return f"{name} ({widest})" if widest else name


def provenance(**fields: Any) -> dict[str, Any]:
    """The run's provenance, then `fields` (what was run: task, seed, episodes, ...).

    Keys (`KEYS`): `a3_jax`, `jax`, `jaxlib`, `mujoco` (versions; `mujoco` None where it is not
    installed; read from package metadata, so nothing is imported), `python`, `platform` (JAX backend
    of the default device: cpu, gpu, tpu), `device` (its `device_kind`, e.g. "NVIDIA H100 80GB HBM3"),
    `device_count` (all processes), `process_count`, `os` (`platform.platform()`), `processor`,
    `cpu` (`cpu_model()`), `cpu_count`, `xla_flags` (the `XLA_FLAGS` environment variable), `date` (local time,
    "YYYY-MM-DD HH:MM:SS").

    Raises:
      ValueError: a field would overwrite one of `KEYS`.
    """
    import a3_jax

    device = jax.devices()[0]
    record = {
        "a3_jax": a3_jax.__version__, "jax": jax.__version__, "jaxlib": _version("jaxlib"),
        "mujoco": _version("mujoco"), "python": platform.python_version(),
        "platform": device.platform, "device": device.device_kind, "device_count": jax.device_count(),
        "process_count": jax.process_count(), "os": platform.platform(),
        "processor": platform.processor() or platform.machine(), "cpu": cpu_model(), "cpu_count": os.cpu_count(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""), "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }
    clash = sorted(set(fields) & set(record))
    if clash:
        raise ValueError(f"fields {clash} would overwrite provenance keys; choose other names")
    return {**record, **fields}
