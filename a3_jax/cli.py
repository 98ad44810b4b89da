"""The `a3` command. Each subcommand parses its arguments and calls the library; logic lives there."""

import argparse
import sys


def _add_commands(sub: argparse._SubParsersAction) -> None:
    """Registers every subcommand; each sets `func(args) -> int` as its handler."""
    del sub  # subcommands are added by the issues that build them (demo, collect, train, eval, plot)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="a3", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_commands(sub)
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
