"""The network work of one chunk evaluation of the reference action expert, from its architecture.

What a decision's floor is computed from (`benchmarks/perf.py`, `benchmarks/commit_latency.py`): a
decision evaluates `A3Config.nfe(H)` chunks in `num_steps + verify_steps` dependent steps.
"""

import jax.numpy as jnp

from a3_jax.models.config import ModelConfig


def chunk_cost(config: ModelConfig) -> dict:
    """FLOPs of one velocity evaluation of an (H, A) chunk and the weight bytes it streams.

    Blocks: `2·H·(4 + 2r)·w²` FLOPs per block for the q/k/v/out projections and the MLP of ratio r,
    `4·H·(S + H)·w` for attention over the S = P + 1 prefix and H action keys; the time path's `10·w²`
    weights once per evaluation. The action in/out layers (`w·A` each) are left out (under 1 % here).

    Returns:
      `chunk_flops` (blocks + time path), `block_flops`, `time_path_flops`, and `step_weight_bytes`
      (every block and time-path weight once, in the computation dtype).
    """
    w, h, d, s, r = config.width, config.horizon, config.depth, config.prefix_length, config.mlp_ratio
    block_weights, time_weights = (4 + 2 * r) * w * w * d, 10 * w * w
    block = 2 * h * block_weights + 4 * h * (s + h) * w * d
    time_path = 2 * time_weights
    return {"chunk_flops": block + time_path, "block_flops": block, "time_path_flops": time_path,
            "step_weight_bytes": (block_weights + time_weights) * jnp.dtype(config.dtype).itemsize}
