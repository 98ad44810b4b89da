"""a3_jax/__init__.py: every public name resolves, names load their modules only when used (a bare
`import a3_jax` loads no JAX), and loading a submodule does not rebind a public name."""

import os
import subprocess
import sys

import a3_jax

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run_fresh(code: str) -> None:
    """Runs `code` in a new interpreter on this checkout's a3_jax; fails with its stderr if it fails."""
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, JAX_PLATFORMS="cpu", PYTHONPATH=ROOT),
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]


def test_every_public_name_resolves():
    for name in a3_jax.__all__:
        assert getattr(a3_jax, name) is not None, name
    assert a3_jax.evaluate is a3_jax.eval.evaluate.evaluate


def test_evaluate_is_imported_on_first_use():
    code = ("import sys, a3_jax\n"
            "assert 'a3_jax.eval.evaluate' not in sys.modules\n"
            "a3_jax.evaluate\n"
            "assert 'a3_jax.eval.evaluate' in sys.modules\n")
    run_fresh(code)


def test_bare_import_loads_no_jax_until_a_name_is_used():
    code = ("import sys, a3_jax\n"
            "assert 'jax' not in sys.modules, 'import a3_jax loaded jax'\n"
            "a3_jax.A3Config\n"
            "assert 'jax' in sys.modules\n"
            "import a3_jax.commit  # loading the submodule must not rebind the function's name\n"
            "assert callable(a3_jax.commit) and a3_jax.commit.__module__ == 'a3_jax.commit'\n"
            "assert sorted(a3_jax.__all__) == sorted(n for n in dir(a3_jax) if n in a3_jax.__all__)\n")
    run_fresh(code)
