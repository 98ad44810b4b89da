"""Flow-matching training of the action expert: data, optimiser, jitted steps, checkpoints, `fit`.

Datasets are read, validated and summarised by `a3_jax.data` (the one owner of the format).
"""

from a3_jax.models.serialization import CheckpointError
from a3_jax.train.checkpoint import Checkpointer, restore_policy
from a3_jax.train.chunks import ChunkData, chunk_batch, prepare
from a3_jax.train.config import TrainConfig
from a3_jax.train.fit import fit, resolve_model
from a3_jax.train.order import batch_indices
from a3_jax.train.state import TrainState, create_state, make_optimizer
from a3_jax.train.step import chunk_loss, train_steps, validation_loss

__all__ = [
    "CheckpointError", "Checkpointer", "ChunkData", "TrainConfig", "TrainState",
    "batch_indices", "chunk_batch", "chunk_loss", "create_state", "fit", "make_optimizer",
    "prepare", "resolve_model", "restore_policy", "train_steps", "validation_loss",
]
