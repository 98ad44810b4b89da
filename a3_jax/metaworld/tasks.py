"""MetaWorld task names, as a3_jax spells them, and the goal configuration of an episode.

MetaWorld draws each task's goal configurations (object and goal positions) in sets of 50:
`metaworld.MT1(name, seed=s).train_tasks`. a3_jax gives episode `e` of seed `s` the goal
`e % 50` of set `e // 50`, set 0 being MetaWorld's own `MT1(name, seed=s)` (the usual evaluation
set) and set b ≥ 1 `MT1(name, seed=SeedSequence((s, b)))`: an episode's configuration is a pure
function of (task, seed, episode id), and there are as many distinct ones as episodes.
"""

import numpy as np

from a3_jax.task_names import METAWORLD_PREFIX as PREFIX
from a3_jax.task_names import MT10_NAME
MT10 = ("reach-v3", "push-v3", "pick-place-v3", "door-open-v3", "drawer-open-v3",
        "drawer-close-v3", "button-press-topdown-v3", "peg-insert-side-v3", "window-open-v3",
        "window-close-v3")
"""The MT10 tasks in MetaWorld 3.1.1's order (`metaworld.MT10().train_classes`), task ids 0..9."""
GOALS_PER_SET = 50
"""Goal configurations MetaWorld draws per benchmark construction (`metaworld._N_GOALS`)."""


def qualified(name: str) -> str:
    """`reach-v3` → `metaworld/reach-v3` (a qualified name is returned unchanged)."""
    return name if name.startswith(PREFIX) else PREFIX + name


def metaworld_name(name: str) -> str:
    """`metaworld/reach-v3` → `reach-v3`, MetaWorld's own name (a bare name is returned unchanged)."""
    return name[len(PREFIX):] if name.startswith(PREFIX) else name


def expand(name: str) -> tuple[str, ...]:
    """MetaWorld names a task argument stands for: `mt10` → the ten, `metaworld/X` → (X,)."""
    if name in (MT10_NAME, PREFIX + MT10_NAME):
        return MT10
    if not name.startswith(PREFIX) or len(name) == len(PREFIX):
        raise ValueError(f"{name!r} is not a MetaWorld task: write metaworld/<name> (e.g. "
                         f"metaworld/reach-v3) or {MT10_NAME}")
    return (metaworld_name(name),)


def goal(seed: int, episode_id: int) -> tuple[int, int]:
    """`(set_seed, index)`: episode `episode_id` of `seed` runs `MT1(name, seed=set_seed).train_tasks[index]`.

    Args:
      seed: the run's seed, an int ≥ 0.
      episode_id: the episode, an int ≥ 0.

    Returns:
      The seed of its goal set (an int < 2**32, what `np.random.seed` takes) and its index in the set.
    """
    if seed < 0 or episode_id < 0:
        raise ValueError(f"seed and episode id must be >= 0, got {seed}, {episode_id}")
    block, index = divmod(int(episode_id), GOALS_PER_SET)
    if block == 0:
        return int(seed), index
    return int(np.random.SeedSequence((int(seed), block)).generate_state(1)[0]), index
