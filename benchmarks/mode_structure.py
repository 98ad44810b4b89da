"""How A³'s K samples cluster: does the mode stage find modes, or is every sample its own cluster?

    python benchmarks/mode_structure.py --tasks push stack --specs a3,a3:cluster_threshold=4 \
        [--episodes 64] [--steps 80] [--every 8] [--out benchmarks/results/mode_structure.json]

Along the scripted expert's trajectories (the states the bundled policies were trained on), every
`--every` control steps, each environment asks the A³ variant for a decision with its task's
bundled policy. Reported per task and variant: the number of clusters among the K samples, the
size of the dominant mode (the cluster the draft comes from), the share of decisions where every
sample is a singleton (then the draft is sample 0, by the tie rule: the mode stage is inert), the
share where a singleton outscores a cluster of several samples (the draft is an outlier: the
dispersion penalty Disp/τ of the cluster exceeds its log-mass gain), and the mean committed
horizon (`a3_jax.eval.mode_structure`). The paper gives no values for the clustering threshold ε and τ
(`A3Config.cluster_threshold`, `temperature`); this is the evidence for choosing them.
"""

import argparse
import json
import os

import a3_jax
from a3_jax.eval.mode_structure import along_expert
from a3_jax.provenance import provenance


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["push", "pick_place", "stack", "peg_insert"])
    parser.add_argument("--specs", default="a3", help="comma-separated A³ strategy specs")
    parser.add_argument("--episodes", type=int, default=64)
    parser.add_argument("--steps", type=int, default=80, help="control steps of each expert rollout")
    parser.add_argument("--every", type=int, default=8, help="a decision every this many steps")
    parser.add_argument("--out", default="benchmarks/results/mode_structure.json")
    args = parser.parse_args()
    rows = []
    print(f"{'task':12s} {'spec':40s} clusters  dominant  all-singleton  outlier-draft  l*")
    for task in args.tasks:
        for spec in args.specs.split(","):
            r = along_expert(task, spec, args.episodes, args.steps, args.every)
            rows.append(r)
            print(f"{task:12s} {spec:40s} {r['mean_clusters']:8.2f}  {r['mean_dominant_size']:8.2f}  "
                  f"{r['all_singletons']:13.2f}  {r['singleton_over_cluster']:13.2f}  {r['mean_horizon']:.2f}", flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": provenance(episodes=args.episodes, steps=args.steps, every=args.every), "rows": rows}, f,
                  indent=1)


if __name__ == "__main__":
    main()
