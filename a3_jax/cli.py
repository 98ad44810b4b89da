"""The `a3` command. Each subcommand parses its arguments and calls the library; logic lives there."""

import argparse
import sys


def _collect(args: argparse.Namespace) -> int:
    from a3_jax import data, envs  # noqa: PLC0415  (keep `a3 --help` fast)
    from a3_jax.envs import experts, perturb  # noqa: PLC0415

    env = envs.make(args.task)
    expert = experts.make(env, noise=args.noise)
    if args.perturb:
        env = perturb.wrap(env, args.perturb)
    extra = {"expert_noise": args.noise, "perturb": args.perturb or "none"}
    ds = data.collect(env, expert, args.episodes, args.seed, out=args.out, chunk_size=args.chunk_size,
                      overwrite=args.overwrite, extra_meta=extra)
    print(f"{args.out}: {ds.num_episodes} episodes, {ds.obs.shape[0]} steps, "
          f"expert success {ds.meta['expert_success_rate']:.3f}")
    return 0


def _add_commands(sub: argparse._SubParsersAction) -> None:
    """Registers every subcommand; each sets `func(args) -> int` as its handler."""
    from a3_jax.envs import names  # noqa: PLC0415

    p = sub.add_parser("collect", help="collect scripted-expert demonstrations into a dataset directory",
                       description="Runs a task's scripted expert batched and writes DIR/episodes.npz and "
                                   "DIR/meta.json (format: docs/data.md). Reproducible from --seed.")
    p.add_argument("--task", required=True, choices=names(), metavar="NAME", help=f"one of: {', '.join(names())}")
    p.add_argument("--episodes", type=int, required=True, help="number of episodes")
    p.add_argument("--out", required=True, metavar="DIR", help="dataset directory to create")
    p.add_argument("--seed", type=int, default=0, help="PRNG seed (default 0)")
    p.add_argument("--chunk-size", type=int, default=256, help="episodes per compiled batch (default 256)")
    p.add_argument("--noise", type=float, default=0.0, help="expert action noise std, action units (default 0)")
    p.add_argument("--perturb", default="", help="observation perturbation spec, e.g. noise:0.01 (default none)")
    p.add_argument("--overwrite", action="store_true", help="replace DIR if it exists")
    p.set_defaults(func=_collect)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="a3", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_commands(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
