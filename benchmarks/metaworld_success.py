"""Quick success check of a MetaWorld policy: episodes per task through `run_host` with `Fixed(policy, l)`.

    python benchmarks/metaworld_success.py --tasks reach-v3,push-v3 --episodes 10 --seed 1000

Runs in the MetaWorld environment (docs/metaworld.md). Each task's episodes run in one
`MetaWorldVectorEnv` (episode ids 0 … N−1 of `--seed`; seed 0 holds the demonstrations' goals, so
another seed gives goals the policy was not trained on), ended at their first success. The policy
reads the task id from its own task list. Prints one line per task; the full `a3 eval` on MetaWorld
comes with the host runner's per-environment context.
"""

import argparse
import sys
import time

import jax
import numpy as np

from a3_jax import Fixed, models
from a3_jax.eval.host import run_host
from a3_jax.metaworld import MetaWorldVectorEnv, metaworld_name
from a3_jax.models.policy import make_obs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="metaworld_mt10", help="bundled policy name or directory")
    parser.add_argument("--tasks", default="reach-v3,drawer-close-v3,push-v3", help="MetaWorld names")
    parser.add_argument("--episodes", type=int, default=10, help="episodes per task")
    parser.add_argument("--seed", type=int, default=1000)
    parser.add_argument("--horizon", type=int, help="fixed execution horizon l (default: the policy's)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    policy, params = models.load(args.policy)
    horizon = args.horizon or policy.default_horizon
    known = [metaworld_name(t) for t in models.info(args.policy)["tasks"]]
    for task in args.tasks.split(","):
        task_id = known.index(metaworld_name(task))
        tic = time.perf_counter()
        with MetaWorldVectorEnv([task], np.zeros(args.episodes, np.int64), num_workers=args.workers,
                                seed=args.seed, terminate_on_success=True) as env:
            stats = run_host(env, Fixed(policy, horizon), params, jax.random.key(args.seed),
                             env.max_episode_steps, observe=lambda o, t=task_id: make_obs(o, t))
        print(f"{task}: success {int(stats.success.sum())}/{args.episodes}, mean steps "
              f"{stats.steps.mean():.0f}, decisions {stats.decisions.mean():.0f} (l = {horizon}), "
              f"{time.perf_counter() - tic:.0f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
