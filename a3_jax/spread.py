"""One decision spread over local devices, for its latency on a multi-core CPU.

XLA:CPU runs the small dense layers of a decision (80–200 rows, width 128) on one core: a batch of
K = 8 samples takes twice a batch of 4. With two host devices
(`jax.config.update("jax_num_cpu_devices", 2)` before JAX starts) and `A3Config(devices=2)`, every
device runs the whole decision (`over_devices`: a `shard_map` with everything replicated), and its
two batched stages, the K samples and the 2H verification queries, are shared out: each device
computes its slice of the batch and the slices are gathered (`batch_map`). The small rest (encode,
clustering, selection) is computed on every device alike, so nothing else crosses between them.
The decision takes about 0.6× its time (benchmarks/results/perf_cpu.md) and is the same decision:
the noises are drawn before the split, and the results equal the unsplit ones to float rounding
(tested: same horizons, actions to 1e-5). On a GPU, or in an evaluation that vmaps or shards over
environments, keep `devices=1`: the batch is wide there.
"""

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, PartitionSpec

Array = jax.Array
AXIS = "batch"


def mesh(devices: int) -> Mesh:
    """A 1-D mesh named `AXIS` over the first `devices` local devices; a clear error if too few."""
    local = jax.local_devices()
    if devices > len(local):
        raise ValueError(
            f"devices={devices} but this process has {len(local)} local device(s); on a CPU run "
            f"jax.config.update('jax_num_cpu_devices', {devices}) before JAX starts (or set "
            f"XLA_FLAGS=--xla_force_host_platform_device_count={devices})")
    return Mesh(np.array(local[:devices]), (AXIS,))


def over_devices(fn: Callable, devices: int) -> Callable:
    """`fn` run on every one of `devices` local devices at once, its inputs and outputs replicated.

    Inside it, `batch_map(..., devices=devices)` shares a batch out between the devices; whatever
    else `fn` computes, each device computes alike, so the outputs agree on every device.
    """
    return jax.shard_map(fn, mesh=mesh(devices), in_specs=PartitionSpec(),
                         out_specs=PartitionSpec(), check_vma=False)


def batch_map(fn: Callable, *batched: Array, devices: int = 1):
    """`jax.vmap(fn)(*batched)`, each of `devices` devices computing its slice of the batch.

    Args:
      fn: the per-row function; it may close over traced values.
      batched: arrays with one leading batch axis of size B, the same on every device.
      devices: 1: plain `jax.vmap`. More: called inside `over_devices(..., devices)` (the mesh axis
        `AXIS` bound); B is padded up to a multiple of it with copies of row 0, each device maps
        its B / devices rows, and the slices are gathered in order, the padding dropped.

    Returns:
      `fn`'s outputs stacked over B, as `jax.vmap` gives them, on every device.
    """
    if devices == 1:
        return jax.vmap(fn)(*batched)
    size = batched[0].shape[0]
    pad = -size % devices
    share = (size + pad) // devices
    start = jax.lax.axis_index(AXIS) * share
    rows = [jax.lax.dynamic_slice_in_dim(
        jnp.concatenate([x, jnp.broadcast_to(x[:1], (pad,) + x.shape[1:])]) if pad else x,
        start, share) for x in batched]
    out = jax.lax.all_gather(jax.vmap(fn)(*rows), AXIS, tiled=True)
    return jax.tree.map(lambda y: y[:size], out)


def replicate(tree, devices: int):
    """`tree`'s arrays copied onto every device of `mesh(devices)`, for arguments of a spread call.

    Arrays already committed to one device (the outputs of a jitted training step, say) cannot
    enter a computation over several devices; `models.load`'s are uncommitted and need no copy.
    """
    sharding = jax.sharding.NamedSharding(mesh(devices), PartitionSpec())
    return jax.device_put(tree, sharding)
