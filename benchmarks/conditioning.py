"""How strongly A³'s verification queries condition on their contexts: hard vs guided inpainting.

    python benchmarks/conditioning.py [--tasks push stack pick_place] [--observations 64] \
        [--steps 3 5 10] [--out benchmarks/results/conditioning.json]

(a) The exact field of an AR(1) Gaussian over H = 10 positions (ρ = 0.9), held positions at 2.0:
the re-decoded free positions' mean against the exact conditional mean (`a3_jax.eval.conditioning.
gaussian_table`). (b) Each task's bundled policy at `--observations` states drawn from its scripted
expert's rollouts: per-position pass rate and mean |re-decoded − draft| with no context, the prefix
held, all other positions held and the invariance context (`policy_conditioning`).
"""

import argparse
import json
import os

import a3_jax
import jax
import numpy as np

from a3_jax.data import collect
from a3_jax.envs import experts
from a3_jax.eval import conditioning
from a3_jax.eval.tasks import load_task
from a3_jax.provenance import provenance


def expert_observations(task: str, count: int, episodes: int, seed: int):
    """`count` observations drawn uniformly from the steps of `episodes` expert rollouts."""
    setup = load_task(task)
    data = collect(setup.env, experts.make(setup.env), episodes, seed, progress=False)
    steps = np.random.default_rng(seed).choice(len(data.obs), count, replace=False)
    return setup, jax.vmap(setup.observe)(data.obs[np.sort(steps)])


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["push", "stack", "pick_place"])
    parser.add_argument("--observations", type=int, default=64)
    parser.add_argument("--episodes", type=int, default=16, help="expert rollouts the observations come from")
    parser.add_argument("--steps", type=int, nargs="+", default=[3, 5, 10])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/results/conditioning.json")
    args = parser.parse_args()

    toy = conditioning.gaussian_table(steps=args.steps, seed=args.seed)
    print("Gaussian AR(1) field, ρ = 0.9, H = 10, held at 2.0: error | fraction of the exact shift")
    for r in toy:
        print(f"  {r['context']:7s} {r['inpainting']:6s} N={r['steps']:2d}  "
              f"{r['error']:.3f} | {r['fraction']:.2f}  (exact free mean {r['exact_free_mean']:.2f})")
    rows = []
    for task in args.tasks:
        setup, observations = expert_observations(task, args.observations, args.episodes, args.seed)
        for r in conditioning.policy_conditioning(setup.policy, setup.params, observations,
                                                  jax.random.key(args.seed), steps=args.steps):
            rows.append({"task": task, **r})
            print(f"{task:10s} {r['inpainting']:6s} N={r['steps']:2d}  pass "
                  + " ".join(f"{c}={v:.3f}" for c, v in r["pass_rate"].items())
                  + "  |dev| " + " ".join(f"{c}={v:.3f}" for c, v in r["deviation"].items())
                  + f"  l*={r['a3_horizon']:.2f}", flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": provenance(observations=args.observations, episodes=args.episodes,
                                      steps=args.steps, seed=args.seed),
                   "gaussian": toy, "policies": rows}, f, indent=1)


if __name__ == "__main__":
    main()
