"""One decision's batched stages spread over local devices, for its latency on a multi-core CPU.

XLA:CPU runs the small dense layers of a decision (80–200 rows, width 128) on one core: a batch of
K = 8 samples takes twice a batch of 4. With two host devices
(`jax.config.update("jax_num_cpu_devices", 2)` before JAX starts) and `A3Config(devices=2)`, each
core computes half of the K samples and half of the 2H verification queries at once
(`shard_map`), and the decision takes about 0.6× its time (benchmarks/results/perf_cpu.md). The
split changes where rows are computed, not what: the noises are drawn before it, and the results
equal the unsplit ones to float rounding (tested: same horizons, actions to 1e-5). On a GPU, or in
an evaluation that vmaps or shards over environments, keep `devices=1`: the batch is wide there.
"""

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

Array = jax.Array


def mesh(devices: int) -> Mesh:
    """A 1-D mesh named "batch" over the first `devices` local devices; a clear error if too few."""
    local = jax.local_devices()
    if devices > len(local):
        raise ValueError(
            f"devices={devices} but this process has {len(local)} local device(s); on a CPU run "
            f"jax.config.update('jax_num_cpu_devices', {devices}) before JAX starts (or set "
            f"XLA_FLAGS=--xla_force_host_platform_device_count={devices})")
    return Mesh(np.array(local[:devices]), ("batch",))


def batch_map(fn: Callable, *batched: Array, devices: int = 1):
    """`jax.vmap(fn)(*batched)`, its leading batch axis split over `devices` local devices.

    Args:
      fn: the per-row function; it may close over traced values (they are replicated).
      batched: arrays with one leading batch axis of size B.
      devices: how many local devices share the batch (static, ≥ 1); B is padded up to a multiple
        of it with copies of row 0, and the padding dropped from the outputs.

    Returns:
      `fn`'s outputs stacked over B, as `jax.vmap` gives them.
    """
    if devices == 1:
        return jax.vmap(fn)(*batched)
    size = batched[0].shape[0]
    pad = -size % devices
    if pad:
        batched = tuple(jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])])
                        for x in batched)
    spec = PartitionSpec("batch")
    out = jax.shard_map(jax.vmap(fn), mesh=mesh(devices), in_specs=spec, out_specs=spec,
                        check_vma=False)(*batched)
    return jax.tree.map(lambda y: y[:size], out)


def replicate(tree, devices: int):
    """`tree`'s arrays copied onto every device of `mesh(devices)`, for arguments of a spread call.

    Arrays already committed to one device (the outputs of a jitted training step, say) cannot
    enter a computation over several devices; `models.load`'s are uncommitted and need no copy.
    """
    sharding = jax.sharding.NamedSharding(mesh(devices), PartitionSpec())
    return jax.device_put(tree, sharding)
