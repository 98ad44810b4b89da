"""The `a3` command. Each subcommand parses its arguments and calls the library; logic lives there."""

import argparse
import sys


def _add_commands(sub: argparse._SubParsersAction) -> None:
    """Registers every subcommand; each sets `func(args) -> int` as its handler."""
    _add_train(sub)


def _add_train(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the action expert by flow matching on demonstrations",
                       description="Train the reference action expert on one task or several "
                       "(multi-task) and export it to OUT/policy (load it with "
                       "a3_jax.models.load_policy). Without --data, demonstrations are collected "
                       "with the suite's scripted expert. Rerunning with the same OUT resumes.")
    p.add_argument("--task", help="task name (single-task policy)")
    p.add_argument("--tasks", help="comma-separated task names (one multi-task policy)")
    p.add_argument("--steps", type=int, help="optimiser steps (default: the preset's)")
    p.add_argument("--out", required=True, help="run directory (data/, checkpoints/, policy/)")
    p.add_argument("--data", nargs="+", metavar="DIR",
                   help="dataset directories, one per task, in task order")
    p.add_argument("--preset", default="small", choices=("tiny", "small", "large"))
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, default=200, help="episodes to collect per task")
    p.add_argument("--batch-size", type=int)
    p.add_argument("--horizon", type=int, help="chunk length H (default: the preset's, 10)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_train)


def _train(args: argparse.Namespace) -> int:
    from a3_jax.train import recipe

    if args.task and args.tasks:
        raise SystemExit("a3 train: give --task or --tasks, not both")
    tasks = [args.task] if args.task else [t for t in (args.tasks or "").split(",") if t]
    if not tasks and not args.data:
        raise SystemExit("a3 train: name the task(s) with --task/--tasks or pass --data")
    directory, metrics = recipe.train_policy(
        tasks or None, out=args.out, steps=args.steps, data_dirs=args.data,
        model_preset=args.preset, seed=args.seed, num_episodes=args.episodes,
        batch_size=args.batch_size, horizon=args.horizon, progress=not args.no_progress)
    val = metrics["final_val_loss"]
    print(f"trained {metrics['step']} steps on {', '.join(metrics['tasks'])}: train loss "
          f"{metrics['final_train_loss']:.4f}, val loss {'-' if val is None else f'{val:.4f}'}; "
          f"policy in {directory}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="a3", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_commands(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
