"""Trains the bundled MetaWorld MT10 policy: one multi-task policy, H = 5, on scripted-policy demos.

    python benchmarks/train_metaworld.py                                     # GPU-size run
    python benchmarks/train_metaworld.py --episodes 50 --steps 6000 --workers 2   # CPU-size run
    python benchmarks/train_metaworld.py --data-root runs/metaworld/data     # DIR/<name>/ datasets
    python benchmarks/train_metaworld.py --data-root runs/metaworld/data --steps 4000 --batch-size 128 \
        --until-step 200 --name metaworld_mt10_weak                          # BID's weak policy (5 %)
    python benchmarks/train_metaworld.py --data-root runs/metaworld/data --baseline moh
                                      # metaworld_mt10_moh: metaworld_mt10's recipe, MoH's horizons

Runs in the MetaWorld environment (docs/metaworld.md). Demonstrations (`a3_jax.metaworld.collect_demos`:
successful episodes of each MT10 task's scripted policy with Gaussian noise on its xyz deltas) are
collected into `--work/data/<name>/` unless they are there already or `--data-root` is given; one
policy is trained on all of them (task id = MT10 order) and exported to
`a3_jax/checkpoints/<--name>/` with `training.json` recording data (content hashes, episodes,
collection settings), model size, steps, losses, wall time and this command. The policy declares
the paper's default execution horizon for MetaWorld, 3 of H = 5.

`--baseline moh|adahorizon` trains a baseline's variant of `--reference` (default metaworld_mt10)
instead: that policy's recipe from its training.json (tasks, episodes, seed, the whole TrainConfig)
with the one model option changed (`a3_jax.train.recipe.baseline_recipe`), written as
`<reference>_<kind>` for the `moh` and `adahorizon` strategies; its record says whether the data is
the reference's byte for byte. `--steps`/`--batch-size` then shorten that recipe (smoke runs).
"""

import argparse
import pathlib
import sys

from a3_jax import data
from a3_jax import metaworld as mw
from a3_jax.models import bundle
from a3_jax.train import recipe


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", default=mw.MT10_NAME,
                        help="mt10, or comma-separated MetaWorld names (default mt10)")
    parser.add_argument("--name", default="metaworld_mt10", help="name of the bundled policy")
    parser.add_argument("--episodes", type=int, help="successful episodes per task (default 100; "
                        "with --baseline, the reference's)")
    parser.add_argument("--seed", type=int, help="seed of the demonstrations and the training (default 0; "
                        "with --baseline, the reference's)")
    parser.add_argument("--noise", type=float, default=mw.DEFAULT_NOISE, help="xyz action noise std")
    parser.add_argument("--workers", type=int, default=1, help="MetaWorld worker processes")
    parser.add_argument("--envs", type=int, default=8, help="environments stepped together")
    parser.add_argument("--data-root", help="read DIR/<name>/ datasets instead of collecting")
    parser.add_argument("--preset", default="small", choices=sorted(recipe.PRESET_TRAINING))
    parser.add_argument("--steps", type=int, help="optimiser steps (default: the preset's x 4)")
    parser.add_argument("--batch-size", type=int, help="batch size (default: the preset's)")
    parser.add_argument("--horizon", type=int, default=5, help="chunk length H (the paper's 5)")
    parser.add_argument("--default-horizon", type=int, default=3,
                        help="execution horizon the policy declares (the paper's 3)")
    parser.add_argument("--work", default="runs/metaworld", help="datasets and checkpoints")
    parser.add_argument("--bundle-root", default=str(bundle.bundled_root()),
                        help="where the policy goes (default: the package's checkpoints/)")
    parser.add_argument("--until-step", type=int,
                        help="stop at this step and export it: an early checkpoint of the --steps run "
                             "(BID's weak policy: --until-step 200 --name metaworld_mt10_weak)")
    parser.add_argument("--baseline", choices=("moh", "adahorizon"),
                        help="train this baseline's variant of --reference with its recipe")
    parser.add_argument("--reference", default="metaworld_mt10",
                        help="the policy whose recipe --baseline copies (default metaworld_mt10)")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)

    names = mw.MT10 if args.tasks == mw.MT10_NAME else tuple(args.tasks.split(","))
    config = reference = None
    if args.baseline:  # the reference's recipe, one model option changed
        training = bundle.info(args.reference).get("training")
        if training is None:
            parser.error(f"the reference {args.reference!r} has no training.json to copy the recipe from")
        reference = recipe.reference_recipe(training)
        tasks = tuple(mw.metaworld_name(task) for task in reference["tasks"])
        if args.tasks != parser.get_default("tasks") and names != tasks:
            parser.error(f"the reference {args.reference!r} was trained on {', '.join(tasks)}; "
                         "a baseline keeps its tasks (leave --tasks out)")
        names = tasks
        config, overrides = recipe.shortened(reference["config"], args.steps, args.batch_size)
        config, _ = recipe.baseline_recipe(config, args.baseline)
        args.episodes = args.episodes or reference["num_episodes"]
        args.seed = reference["seed"] if args.seed is None else args.seed
        if args.name == parser.get_default("name"):
            args.name = f"{args.reference}_{args.baseline}"
    args.episodes = args.episodes or 100
    args.seed = 0 if args.seed is None else args.seed
    work = pathlib.Path(args.work)
    data_root = pathlib.Path(args.data_root) if args.data_root else work / "data"
    for name in names:
        if not (data_root / name / "meta.json").is_file():
            if args.data_root:
                raise SystemExit(f"{data_root / name} holds no dataset")
            mw.collect_demos(name, args.episodes, args.seed, data_root / name, noise=args.noise,
                             num_envs=args.envs, num_workers=args.workers,
                             progress=not args.no_progress)
    demos, hashes = {}, []
    for name in names:
        dataset = data.load(data_root / name)
        meta = dataset.meta
        hashes.append(data.content_hash(dataset))
        demos[name] = {key: meta.get(key) for key in ("expert", "expert_noise", "post_success_steps",
                                                      "expert_success_rate", "num_episodes",
                                                      "metaworld_version")}
    steps = args.steps or 4 * recipe.PRESET_TRAINING[args.preset]["steps"]
    record = {"command": " ".join(["python", "benchmarks/train_metaworld.py", *(argv or sys.argv[1:])]),
              "benchmark": "MetaWorld (metaworld 3.1.1), scripted-policy demonstrations",
              "demonstrations": demos}
    if reference:
        record |= {"baseline": args.baseline, "reference": {
            "policy": pathlib.Path(args.reference).name, "same_data": hashes == reference["content_hashes"],
            "overrides": overrides}}
    directory, metrics = recipe.train_policy(
        [mw.qualified(n) for n in names], out=work / args.name, steps=steps,
        data_dirs=[data_root / n for n in names], model_preset=args.preset, seed=args.seed,
        batch_size=args.batch_size, horizon=args.horizon, progress=not args.no_progress,
        until_step=args.until_step, policy_dir=pathlib.Path(args.bundle_root) / args.name, record=record,
        config=config)
    bundle.declare(str(directory), default_horizon=args.default_horizon)
    bundle.seal(directory)
    val = metrics["final_val_loss"]  # None when the run stopped before its first validation
    print(f"{args.name}: {metrics['step']} steps, {metrics['num_parameters']} parameters, val loss "
          f"{'n/a' if val is None else f'{val:.4f}'} -> {directory}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
