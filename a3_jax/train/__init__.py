"""Flow-matching training of the action expert: data, optimiser, jitted steps, checkpoints, `fit`."""

from a3_jax.models.serialization import CheckpointError
from a3_jax.train.checkpoint import Checkpointer, restore_policy
from a3_jax.train.chunks import ChunkData, gather, prepare
from a3_jax.train.config import TrainConfig
from a3_jax.train.demos import Demos, as_demos, content_hash, identity, read_demos, write_demos
from a3_jax.train.fit import fit, resolve_model
from a3_jax.train.order import batch_indices
from a3_jax.train.state import TrainState, create_state, make_optimizer
from a3_jax.train.step import chunk_loss, train_steps, validation_loss

__all__ = [
    "CheckpointError", "Checkpointer", "ChunkData", "Demos", "TrainConfig", "TrainState",
    "as_demos", "batch_indices", "chunk_loss", "content_hash", "create_state", "fit", "gather",
    "identity", "make_optimizer", "prepare", "read_demos", "resolve_model", "restore_policy",
    "train_steps", "validation_loss", "write_demos",
]
