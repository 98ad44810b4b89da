"""Trains the retrained baselines' policies with the data and budget of a task's reference policy.

    python benchmarks/train_baselines.py --task push --kinds weak                # push_weak (BID)
    python benchmarks/train_baselines.py --task push --kinds moh,adahorizon      # push_moh, push_adahorizon
    python benchmarks/train_baselines.py --task push --kinds moh --steps 20 --episodes 8 \\
        --bundle-root /tmp/baselines                                            # a smoke run

The reference is the bundled policy of the task (`--reference`, default the task's name): its
training.json gives the recipe (episodes collected by the scripted expert, seed, and the whole
TrainConfig: steps, batch, schedule, model). Each kind changes one thing:

    moh          the model trains the Mixture-of-Horizons option (horizons, default 2, 4, …, H
                 in five steps) with MoH's loss: for the `moh:` strategy
    adahorizon   the model trains a 256-bin discrete action head beside the flow: for `adahorizon:`
    weak         the reference run itself, stopped at 5 % of its steps (`--weak-fraction`): the
                 early checkpoint BID's forward contrast needs (`bid:weak=TASK_weak`)

Policies go to `<bundle-root>/<task>_<kind>/` with training.json, which records the reference it
copies and whether the collected data is the reference's byte for byte (`reference.same_data`: the
content hash; MJX collection on another backend may differ in the last bits). `--steps`,
`--episodes` and `--batch-size` override the reference (for smoke runs; the record says so).
Datasets and training checkpoints stay under `--work` (rerunning resumes there, bit-identical to a
run that never stopped); `--checkpoint-every` saves more often, for long runs that may be stopped.
"""

import argparse
import dataclasses
import pathlib
import sys

import a3_jax
from a3_jax.data import as_dataset, content_hash
from a3_jax.models import bundle
from a3_jax.train import recipe


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", required=True, help="a task of the suite, e.g. push")
    parser.add_argument("--kinds", default=",".join(recipe.BASELINE_KINDS),
                        help=f"comma-separated, of {', '.join(recipe.BASELINE_KINDS)} (default: all)")
    parser.add_argument("--reference", help="the reference policy (default: the task's bundled one)")
    parser.add_argument("--horizons", help="MoH's horizons, comma-separated, ending at H (default: "
                        "five evenly spaced)")
    parser.add_argument("--weak-fraction", type=float, default=recipe.WEAK_FRACTION)
    parser.add_argument("--steps", type=int, help="override the reference's steps (smoke runs)")
    parser.add_argument("--episodes", type=int, help="override the reference's episodes (smoke runs)")
    parser.add_argument("--batch-size", type=int, help="override the reference's batch (smoke runs)")
    parser.add_argument("--checkpoint-every", type=int,
                        help="save training state every N steps, a multiple of the run's steps per call "
                        "(what is kept, not what is computed: for long CPU runs that may be stopped)")
    parser.add_argument("--work", default="runs/baselines", help="datasets and checkpoints")
    parser.add_argument("--bundle-root", default=str(bundle.bundled_root()),
                        help="where the policies go (default: the package's checkpoints/)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    kinds = args.kinds.split(",")
    for kind in kinds:
        if kind not in recipe.BASELINE_KINDS:
            parser.error(f"unknown kind {kind!r}; choose from {', '.join(recipe.BASELINE_KINDS)}")
    a3_jax.set_cpu_flags()  # before JAX creates its CPU backend (collection batches MJX)

    reference = args.reference or args.task
    record = bundle.info(reference).get("training")
    if record is None:
        parser.error(f"the reference {reference!r} has no training.json to copy the recipe from")
    ref = recipe.reference_recipe(record)
    if ref["tasks"] != [args.task]:
        parser.error(f"the reference {reference!r} was trained on {ref['tasks']}, not on [{args.task!r}]")
    config = ref["config"]
    config, overrides = recipe.shortened(config, args.steps, args.batch_size)
    if args.checkpoint_every is not None:
        try:
            config = dataclasses.replace(config, checkpoint_every=args.checkpoint_every).validate()
        except ValueError as error:
            parser.error(f"--checkpoint-every: {error}")
    episodes = args.episodes or ref["num_episodes"]
    work, root = pathlib.Path(args.work) / args.task, pathlib.Path(args.bundle_root)
    data_dir = work / "data" / args.task
    if not (data_dir / "meta.json").is_file():
        recipe.collect_demos(args.task, episodes, ref["seed"], data_dir, progress=not args.no_progress)
    same_data = content_hash(as_dataset(data_dir)) == ref["content_hashes"][0]
    horizons = tuple(int(h) for h in args.horizons.split(",")) if args.horizons else None
    command = " ".join(["python", "benchmarks/train_baselines.py", *(argv if argv is not None else sys.argv[1:])])
    for kind in kinds:
        variant, until = recipe.baseline_recipe(config, kind, horizons=horizons, weak_fraction=args.weak_fraction)
        name = f"{args.task}_{kind}"
        directory, metrics = recipe.train_policy(
            [args.task], out=work / kind, data_dirs=[data_dir], seed=ref["seed"], config=variant,
            progress=not args.no_progress, policy_dir=root / name, until_step=until,
            data_sources=[f"collected by the scripted expert, {episodes} episodes, seed {ref['seed']}"],
            record={"command": command, "baseline": kind,
                    "reference": {"policy": reference, "same_data": same_data,
                                  "overrides": {**overrides, **({"episodes": episodes} if args.episodes else {})}}})
        print(f"{name}: step {metrics['step']} of {variant.steps}, train loss {metrics['final_train_loss']:.4f}, "
              f"same data as {reference}: {same_data} -> {directory}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
