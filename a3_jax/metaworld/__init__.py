"""MetaWorld (Sawyer arm, 39-dim observations, 4-dim actions) for a3_jax, in its own environment.

MetaWorld pins a MuJoCo other than the MJX suite's, so it is the `metaworld` extra, installed in a
virtual environment of its own (docs/metaworld.md). Importing this package imports neither MetaWorld
nor MuJoCo: the environments run in worker processes (`vector_env`, `worker`), and `demos` imports
MetaWorld's scripted policies when called.

    from a3_jax import metaworld as mw
    with mw.MetaWorldVectorEnv(mw.MT10, task_ids=np.repeat(np.arange(10), 4), num_workers=2) as env:
        obs, info = env.reset(seed=0)
        obs, reward, terminated, truncated, info = env.step(actions)   # actions (40, 4)
    ds = mw.collect_demos("reach-v3", num_episodes=50, seed=0, out="data/reach-v3")
"""

from a3_jax.metaworld.demos import DEFAULT_NOISE, POST_SUCCESS_STEPS, collect_demos
from a3_jax.metaworld.tasks import MT10, MT10_NAME, PREFIX, expand, goal, metaworld_name, qualified
from a3_jax.metaworld.vector_env import MetaWorldVectorEnv

__all__ = ["DEFAULT_NOISE", "MT10", "MT10_NAME", "POST_SUCCESS_STEPS", "PREFIX", "MetaWorldVectorEnv",
           "collect_demos", "expand", "goal", "metaworld_name", "qualified"]
