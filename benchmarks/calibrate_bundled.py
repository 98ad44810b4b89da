"""Declares A³'s calibrated mode scale and the default horizon in bundled policies trained before both existed.

    python benchmarks/calibrate_bundled.py [--names push,stack] [--episodes 16]

For each bundled policy: `--episodes` expert episodes of each of its tasks (the states it was trained
on), then `a3_jax.train.recipe.calibrate_mode_scale` on 256 of their observations, and
`mode_scale` and `default_horizon` (H/2) written into its policy.json. Policies trained by
`a3_jax.train` since get both at training time; this is for older checkpoints.
"""

import argparse

import a3_jax
import jax

from a3_jax import models
from a3_jax.train import recipe


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--names", help="comma-separated bundled policies (default: all)")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    for name in args.names.split(",") if args.names else models.available():
        policy, params = models.load(name)
        meta = models.info(name)
        demos = [recipe.collect_demos(task, args.episodes, args.seed + i)
                 for i, task in enumerate(meta["tasks"])]
        scale = recipe.calibrate_mode_scale(policy.module.config, params, demos,
                                            int(meta.get("gripper_dims", 1)), jax.random.key(args.seed))
        horizon = recipe.default_horizon(policy.horizon)
        models.bundle.declare(name, mode_scale=scale, default_horizon=horizon)
        print(f"{name}: mode_scale {scale:.4g}, default_horizon {horizon}", flush=True)


if __name__ == "__main__":
    main()
