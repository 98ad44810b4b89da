"""Scripted-expert success rate per task: `python benchmarks/experts.py --out benchmarks/results/experts.json`.

Runs every registered task's expert on N episodes (default 4096, one batch on a GPU) and writes the
success rate and episode lengths with the provenance (`a3_jax.provenance`). Logic: `a3_jax.envs.play.play_stats`.
With --merge the tasks run are added to an existing results file of the same device and settings.
"""

import argparse
import json
import os

import a3_jax
import jax

from a3_jax import envs
from a3_jax.envs import experts, play
from a3_jax.provenance import provenance


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default="benchmarks/results/experts.json")
    parser.add_argument("--episodes", type=int, default=4096, help="episodes per task (default 4096)")
    parser.add_argument("--chunk-size", type=int, default=4096, help="episodes per compiled batch")
    parser.add_argument("--tasks", nargs="+", default=list(envs.names()), choices=envs.names(), metavar="TASK")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--merge", action="store_true", help="add to an existing --out of the same device")
    args = parser.parse_args()

    results = {"meta": provenance(episodes=args.episodes, seed=args.seed), "tasks": {}}
    if args.merge and os.path.exists(args.out):
        with open(args.out) as f:
            old = json.load(f)
        same = all(old.get("meta", {}).get(k) == results["meta"][k] for k in ("device", "episodes", "seed"))
        if not same:
            raise SystemExit(f"--merge: {args.out} has another device, episode count or seed")
        results["tasks"] = old.get("tasks", {})
    for name in args.tasks:
        env = envs.make(name)
        stats = play.play_stats(env, experts.make(env), args.episodes, jax.random.PRNGKey(args.seed),
                                args.chunk_size)
        results["tasks"][name] = {**stats, "episode_limit": env.episode_length}
        print(f"{name:20s} success {stats['success_rate']:.4f}  mean length {stats['mean_length']:.1f}  "
              f"({stats['seconds']:.1f} s)", flush=True)
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:  # rewritten after every task, so a cut-off run keeps its results
            json.dump(results, f, indent=1)


if __name__ == "__main__":
    main()
