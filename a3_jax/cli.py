"""The `a3` command. Each subcommand parses its arguments and calls the library; logic lives there."""

import argparse
import sys


def _demo(args: argparse.Namespace) -> int:
    from a3_jax import demo

    print(demo.run(decisions=args.decisions, seed=args.seed))
    return 0


def _add_commands(sub: argparse._SubParsersAction) -> None:
    """Registers every subcommand; each sets `func(args) -> int` as its handler."""
    p = sub.add_parser("demo", help="A³ decisions on an analytic policy with a known answer")
    p.add_argument("--decisions", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=_demo)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="a3", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_commands(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
