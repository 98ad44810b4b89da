"""xla_flags.py: `set_cpu_flags()` adds the MJX CPU flags without clobbering the user's; importing does not."""

import os
import subprocess
import sys

import pytest

from a3_jax import xla_flags

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MINE = "--xla_dump_to=/tmp/x --xla_cpu_use_fusion_emitters=true"


def run_python(code: str, xla_flags_env: str | None) -> subprocess.CompletedProcess:
    """Runs `code` in a fresh interpreter (JAX not yet started) with XLA_FLAGS set or unset."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(JAX_PLATFORMS="cpu", PYTHONPATH=ROOT)
    if xla_flags_env is not None:
        env["XLA_FLAGS"] = xla_flags_env
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    return out


def test_flags_added_to_empty_and_kept_when_user_set_them():
    assert xla_flags.with_cpu_flags("") == " ".join(xla_flags.CPU_FLAGS)
    mine = "--xla_cpu_use_fusion_emitters=true --xla_force_host_platform_device_count=4"
    out = xla_flags.with_cpu_flags(mine)
    assert "--xla_cpu_use_fusion_emitters=true" in out and "--xla_cpu_use_fusion_emitters=false" not in out
    assert "--xla_force_host_platform_device_count=4" in out
    assert "--xla_cpu_enable_concurrency_optimized_scheduler=false" in out
    assert xla_flags.with_cpu_flags(out) == out  # idempotent


@pytest.mark.parametrize("before", [None, MINE])
def test_bare_import_leaves_xla_flags_untouched(before):
    out = run_python("import os, a3_jax, a3_jax.strategies, a3_jax.eval.evaluate\n"
                     "print(repr(os.environ.get('XLA_FLAGS')))", before)
    assert out.stdout.strip() == repr(before)


@pytest.mark.skipif(not xla_flags.needs_cpu_flags(), reason="only jaxlib 0.10 gets the flags")
def test_set_cpu_flags_appends_keeps_the_users_and_is_idempotent():
    out = run_python("import os, a3_jax\n"
                     "a3_jax.set_cpu_flags(); once = os.environ['XLA_FLAGS']\n"
                     "a3_jax.set_cpu_flags(); assert os.environ['XLA_FLAGS'] == once\n"
                     "import jax; jax.devices()\n"
                     "a3_jax.set_cpu_flags()  # nothing missing: fine after JAX started\n"
                     "print(once)", MINE)
    assert out.stdout.strip() == xla_flags.with_cpu_flags(MINE)
    assert "--xla_cpu_use_fusion_emitters=true" in out.stdout  # the user's value wins


@pytest.mark.skipif(not xla_flags.needs_cpu_flags(), reason="only jaxlib 0.10 gets the flags")
def test_set_cpu_flags_after_jax_started_raises():
    out = run_python("import jax, a3_jax\njax.devices()\n"
                     "try:\n    a3_jax.set_cpu_flags()\nexcept RuntimeError as e:\n    print(e)", None)
    assert "must run before JAX creates its backends" in out.stdout


def test_only_jaxlib_0_10_gets_them():
    assert xla_flags.needs_cpu_flags("0.10.2")
    assert not xla_flags.needs_cpu_flags("0.11.2")  # aborts on the unknown fusion-emitter flag
    assert not xla_flags.needs_cpu_flags("0.9.0")


def test_a3_deterministic_sets_the_gpu_flag_before_the_backend_and_keeps_the_users():
    """`a3 --deterministic COMMAND` (or after the command) puts --xla_gpu_deterministic_ops=true in
    XLA_FLAGS before the command runs, keeping the user's flags; once named, it is not repeated;
    after the backends exist, `set_deterministic` refuses."""
    code = ("import os, sys\nfrom a3_jax import cli\n"
            "cli._plot = lambda args: print(os.environ.get('XLA_FLAGS', '')) or 0\n"
            "cli.main(sys.argv[1:])\n")
    out = run_python(code.replace("sys.argv[1:]", "['--deterministic', 'plot', 'x.json']"), "--xla_dump_to=/tmp/x")
    flags = out.stdout.split()
    assert "--xla_dump_to=/tmp/x" in flags and flags.count(xla_flags.DETERMINISTIC_FLAG) == 1
    out = run_python(code.replace("sys.argv[1:]", "['plot', 'x.json', '--deterministic']"),
                     "--xla_gpu_deterministic_ops=false")
    assert "--xla_gpu_deterministic_ops=false" in out.stdout and xla_flags.DETERMINISTIC_FLAG not in out.stdout
    out = run_python(code.replace("sys.argv[1:]", "['plot', 'x.json']"), None)
    assert xla_flags.DETERMINISTIC_FLAG not in out.stdout
    out = run_python("import jax\nfrom a3_jax import xla_flags\njax.devices()\n"
                     "try:\n    xla_flags.set_deterministic()\nexcept RuntimeError as e:\n    print(e)", None)
    assert "must run before JAX creates its backends" in out.stdout
