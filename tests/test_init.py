"""a3_jax/__init__.py: every public name resolves, and `evaluate` loads the harness only when used."""

import os
import subprocess
import sys

import a3_jax

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_every_public_name_resolves():
    for name in a3_jax.__all__:
        assert getattr(a3_jax, name) is not None, name
    assert a3_jax.evaluate is a3_jax.eval.evaluate.evaluate


def test_evaluate_is_imported_on_first_use():
    code = ("import sys, a3_jax\n"
            "assert 'a3_jax.eval.evaluate' not in sys.modules\n"
            "a3_jax.evaluate\n"
            "assert 'a3_jax.eval.evaluate' in sys.modules\n")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=ROOT),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
