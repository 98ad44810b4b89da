"""Does a cheaper A³ decide as A³ does? Each variant's horizons against the reference's on the same
decisions, beside the reference redrawn with other keys (the tolerance), and each one's network work.

    python benchmarks/agreement.py --tasks push pick_place stack peg_insert \
        --variants fresh-noise,a3:verify_steps=2,a3:num_steps=5,a3@bfloat16,a3:verifier_bits=8 \
        [--reference a3] [--episodes 16] [--steps 80] [--every 8] --out benchmarks/results/agreement_cpu

Along the scripted expert's trajectories (the states the bundled policies were trained on), every
`--every` control steps, each environment's decision is made by the reference and by every variant
on the same observation and key (`a3_jax.eval.agreement`): a variant is an A³ spec, optionally
`@DTYPE` for another computation dtype; `fresh-noise` is the reference with other keys. Reported per
task and variant, and pooled over the tasks: velocity evaluations per decision (and the ratio to the
reference's), the share of decisions with the same l*, the mean l* of both, the mean |Δl*| and the
shares shorter and longer. Writes OUT.json and OUT.md. Closed-loop success of a variant is an
`a3 eval --strategy a3,VARIANT` away (`@DTYPE` variants are Python-only: the dtype is the policy's).
"""

import argparse
import json
import os

import a3_jax
from a3_jax.eval.agreement import along_expert
from a3_jax.provenance import provenance

HEADER = ("| task | variant | NFE/decision | vs reference | same l* | mean l* (reference → variant) "
          "| mean abs Δl* | shorter / longer |\n| --- | --- | --- | --- | --- | --- | --- | --- |")


def pooled(rows: list[dict]) -> list[dict]:
    """One row per variant over every task's decisions (means weighted by decisions)."""
    out = []
    for variant in dict.fromkeys(r["variant"] for r in rows):
        mine = [r for r in rows if r["variant"] == variant]
        n = sum(r["decisions"] for r in mine)

        def mean(field):
            return sum(r[field] * r["decisions"] for r in mine) / n

        out.append({"task": "all", "variant": variant, "decisions": n, "nfe": mean("nfe"),
                    "nfe_reference": mean("nfe_reference"),
                    **{f: mean(f) for f in ("same", "mean_reference", "mean_variant", "mean_abs_diff",
                                            "shorter", "longer")}})
    return out


def table_row(r: dict) -> str:
    return (f"| {r['task']} | `{r['variant']}` | {r['nfe']:.0f} | {r['nfe'] / r['nfe_reference']:.2f}× "
            f"| {r['same']:.2f} | {r['mean_reference']:.2f} → {r['mean_variant']:.2f} "
            f"| {r['mean_abs_diff']:.2f} | {r['shorter']:.2f} / {r['longer']:.2f} |")


def main() -> None:
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--tasks", nargs="+", default=["push", "pick_place", "stack", "peg_insert"])
    parser.add_argument("--variants", default="fresh-noise,a3:verify_steps=2,a3:num_steps=5,a3@bfloat16",
                        help="comma-separated variants: A³ specs, SPEC@DTYPE, or fresh-noise")
    parser.add_argument("--reference", default="a3")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--steps", type=int, default=80, help="control steps of each expert rollout")
    parser.add_argument("--every", type=int, default=8, help="a decision every this many steps")
    parser.add_argument("--out", required=True, help="path without extension: writes OUT.json and OUT.md")
    args = parser.parse_args()
    variants = args.variants.split(",")
    rows = []
    print(HEADER, flush=True)
    for task in args.tasks:
        for r in along_expert(task, variants, args.episodes, args.steps, args.every, args.reference):
            rows.append(r)
            print(table_row(r), flush=True)
    total = pooled(rows)
    meta = provenance(episodes=args.episodes, steps=args.steps, every=args.every, reference=args.reference,
                      variants=variants, tasks=args.tasks)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out + ".json", "w") as f:
        json.dump({"meta": meta, "rows": rows, "pooled": total}, f, indent=1)
    with open(args.out + ".md", "w") as f:
        f.write(f"# `{args.reference}` against cheaper variants, on the same decisions\n\n"
                f"{meta['device']} ({meta['platform']}), jax {meta['jax']}, {meta['date']}; "
                f"{args.episodes} expert rollouts a task, a decision every {args.every} of {args.steps} "
                f"steps. Produced by `python benchmarks/agreement.py`.\n\n{HEADER}\n"
                + "\n".join(table_row(r) for r in rows + total) + "\n")


if __name__ == "__main__":
    main()
