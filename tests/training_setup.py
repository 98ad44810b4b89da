"""One small multi-task training setup shared by the training, checkpoint and CLI tests.

Every test that trains uses this dataset pair and this `TrainConfig` (or stops it early with
`until_step`), so `train_steps` and `validation_loss` compile once per test session.
"""

import functools

import jax

from a3_jax.train import fit, recipe, synthetic

H = 8
GAINS = {"slow": 0.1, "fast": 0.2}
OBS_DIMS = {"slow": 2, "fast": 3}
STEPS = 800
CONFIG = recipe.make_config("tiny", steps=STEPS, batch_size=64, horizon=H)
SEED = 0


@functools.lru_cache(maxsize=None)
def datasets():
    """Two tasks with different gains and obs dims; 10 % of episodes failed (random actions)."""
    return tuple(synthetic.linear_demos(jax.random.key(i + 1), 48, 40, obs_dim=OBS_DIMS[task],
                                        gain=GAINS[task], success_rate=0.9, task=task)
                 for i, task in enumerate(GAINS))


@functools.lru_cache(maxsize=None)
def trained():
    """`(params, metrics)` of the full run, uninterrupted, without checkpoints."""
    return fit(CONFIG, list(datasets()), jax.random.key(SEED), progress=False)
