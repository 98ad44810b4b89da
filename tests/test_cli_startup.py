"""`a3 --help` and every subcommand's help import neither JAX nor MuJoCo (so they are quick), and
still list everything, task names included (`import a3_jax` alone: tests/test_init.py)."""

import os
import subprocess
import sys

import pytest

from a3_jax.task_names import NAMES

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
HEAVY = ("jax", "jaxlib", "mujoco", "mujoco_mjx", "flax", "optax", "orbax", "numpy")

LOADED = '''
import sys
from a3_jax import cli
try:
    cli.main(sys.argv[1:])
except SystemExit as done:
    assert done.code == 0, done.code
print("LOADED", sorted({m.split(".")[0] for m in sys.modules} & set(HEAVY)))
'''


def heavy_modules_after(argv: list[str]) -> tuple[list[str], str]:
    """The heavy top-level packages loaded by `a3 ARGV` in a fresh interpreter, and what it printed."""
    code = f"HEAVY = {HEAVY!r}\n" + LOADED
    out = subprocess.run([sys.executable, "-c", code, *argv], env=dict(os.environ, PYTHONPATH=ROOT),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    loaded = out.stdout.rsplit("LOADED ", 1)[1]
    return eval(loaded), out.stdout  # noqa: S307  (a list literal this test printed)


@pytest.mark.parametrize("argv", [["--help"], ["eval", "--help"], ["collect", "--help"], ["demo", "--help"],
                                  ["train", "--help"], ["plot", "--help"], ["bench", "--help"]])
def test_help_imports_no_jax_or_mujoco(argv):
    loaded, printed = heavy_modules_after(argv)
    assert loaded == [], f"a3 {' '.join(argv)} imported {loaded}"
    assert "usage: a3" in printed


def test_help_still_lists_every_command_task_and_global_flag():
    _, main_help = heavy_modules_after(["--help"])
    for command in ("demo", "collect", "train", "eval", "plot", "bench"):
        assert command in main_help
    assert "--no-compile-cache" in main_help and "--debug" in main_help
    for argv in (["eval", "--help"], ["collect", "--help"]):
        _, printed = heavy_modules_after(argv)
        flat = " ".join(printed.split())
        assert all(name in flat for name in NAMES), printed
