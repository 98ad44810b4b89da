"""What the paper's quantised verifier does to A³'s horizons: the same decisions with the
full-precision verifier and with `verifier_bits` = 8 and 4 (W8A8, the paper's W4A4).

    python benchmarks/verifier_bits.py --tasks push stack [--bits 8,4] [--episodes 32] [--steps 80] \
        [--every 8] [--out benchmarks/results/verifier_bits.json]

Along the scripted expert's trajectories (the states the bundled policies were trained on), every
`--every` control steps, each environment's decision is made by `a3` with each verifier on the same
observation and key, so the candidates and the draft are the same and every difference in l* is the
verifier's (`a3_jax.eval.verifier_bits`). Reported per task and bit width: the share of decisions
with the same l*, the mean l* of both, the mean |Δl*| and the shares shorter and longer. The
quantisation is simulated (`a3_jax.quantize`): this measures its effect on decisions, not its speed.
Success with a quantised verifier is an `a3 eval --strategy a3,a3:verifier_bits=4` away.
"""

import argparse
import json
import os

import a3_jax
from a3_jax.eval.verifier_bits import along_expert
from a3_jax.provenance import provenance


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["push", "pick_place", "stack", "peg_insert"])
    parser.add_argument("--bits", default="8,4", help="comma-separated verifier bit widths")
    parser.add_argument("--episodes", type=int, default=32)
    parser.add_argument("--steps", type=int, default=80, help="control steps of each expert rollout")
    parser.add_argument("--every", type=int, default=8, help="a decision every this many steps")
    parser.add_argument("--out", default="benchmarks/results/verifier_bits.json")
    args = parser.parse_args()
    bits = [int(b) for b in args.bits.split(",")]
    rows = []
    print(f"{'task':12s} bits  decisions  same l*  mean l* (full → quantised)  mean |Δl*|  shorter  longer")
    for task in args.tasks:
        for r in along_expert(task, bits, args.episodes, args.steps, args.every):
            rows.append(r)
            print(f"{task:12s} {r['bits']:4d}  {r['decisions']:9d}  {r['same']:7.2f}  "
                  f"{r['mean_full']:8.2f} → {r['mean_quantized']:5.2f}{'':13s}  {r['mean_abs_diff']:10.2f}  "
                  f"{r['shorter']:7.2f}  {r['longer']:6.2f}", flush=True)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump({"meta": provenance(episodes=args.episodes, steps=args.steps, every=args.every, bits=bits),
                   "rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
