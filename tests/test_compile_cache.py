"""compile_cache.py and the `a3` command's use of it: where the cache lives, that a command writes
it and a rerun reads it back, that `--no-compile-cache` keeps it off, and that a cache JAX was
already given is kept."""

import os
import re
import subprocess
import sys

import jax
import pytest

from a3_jax import compile_cache

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# `a3 demo --analytic` with its work replaced by one small jitted program: the CLI's wiring of the
# cache, in seconds rather than minutes.
TINY_DEMO = '''
import sys
import jax, jax.numpy as jnp
from a3_jax import cli
from a3_jax.eval import demo
demo.analytic = lambda seed: str(jax.jit(lambda x: jnp.sin(x) * 2 + seed)(jnp.arange(3.0)))
sys.exit(cli.main(sys.argv[1:]))
'''


def a3(argv: list[str], cache, code: str | None = None) -> str:
    """Runs `a3 ARGV` (or `code` with ARGV) in a fresh interpreter with `A3_JAX_CACHE=cache` and
    compile logging on; returns stdout and stderr together."""
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env.update(JAX_PLATFORMS="cpu", PYTHONPATH=ROOT, A3_JAX_CACHE=str(cache), JAX_LOG_COMPILES="1")
    command = ["-c", code] if code else ["-m", "a3_jax.cli"]
    out = subprocess.run([sys.executable, *command, *argv], env=env, capture_output=True, text=True,
                         timeout=600, cwd=cache.parent)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout + out.stderr


def hits(log: str) -> list[str]:
    return re.findall(r"Persistent compilation cache hit for '([^']+)'", log)


def test_default_dir_follows_a3_jax_cache_then_xdg(monkeypatch, tmp_path):
    monkeypatch.setenv("A3_JAX_CACHE", str(tmp_path / "mine"))
    assert compile_cache.default_dir() == tmp_path / "mine"
    monkeypatch.delenv("A3_JAX_CACHE")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert compile_cache.default_dir() == tmp_path / "xdg" / "a3_jax" / "jax"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert compile_cache.default_dir() == tmp_path / "home" / ".cache" / "a3_jax" / "jax"


def test_a_cache_jax_already_has_is_kept(tmp_path):
    given = jax.config.jax_compilation_cache_dir  # conftest's per-session cache
    assert given
    assert compile_cache.enable(tmp_path) == type(tmp_path)(given)
    assert jax.config.jax_compilation_cache_dir == given


def test_a_command_writes_the_cache_a_rerun_reads_and_the_flag_keeps_it_off(tmp_path):
    cache = tmp_path / "cache"
    first = a3(["demo", "--analytic"], cache, TINY_DEMO)
    written = sorted(p.name for p in cache.iterdir())
    assert any(name.startswith("jit_") and "lambda" in name for name in written), written
    second = a3(["demo", "--analytic"], cache, TINY_DEMO)
    assert "jit__lambda" in hits(second) and "jit__lambda" not in hits(first)
    assert sorted(p.name for p in cache.iterdir()) == written  # nothing new to compile

    off = tmp_path / "off"
    for argv in (["--no-compile-cache", "demo", "--analytic"], ["demo", "--analytic", "--no-compile-cache"]):
        log = a3(argv, off, TINY_DEMO)
        assert not off.exists() and not hits(log)


@pytest.mark.slow
def test_a_second_eval_reads_its_rollout_from_the_cache(tmp_path):
    cache = tmp_path / "cache"
    argv = ["eval", "--task", "reach", "--strategy", "fixed:5", "--episodes", "1", "--no-timing",
            "--out", str(tmp_path / "out")]
    assert "jit_run" not in hits(a3(argv, cache))
    assert "jit_run" in hits(a3(argv, cache))
