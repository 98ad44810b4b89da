"""Test set-up: CPU only, the XLA:CPU flags that keep batched MJX from hanging, and the xdist groups."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import a3_jax  # noqa: E402

a3_jax.set_cpu_flags()

# --- MJX environments (tests/test_envs.py, test_experts.py, test_data.py, test_perturb.py) ---------
# MJX programs take tens of seconds to compile on CPU. JAX's persistent compilation cache (here in a
# per-session temporary directory unless A3_JAX_TEST_COMPILATION_CACHE names a lasting one) lets a
# task and its dynamic variant, whose step programs are identical, compile once.
import atexit  # noqa: E402
import functools  # noqa: E402
import shutil  # noqa: E402
import tempfile  # noqa: E402

import jax  # noqa: E402
import pytest  # noqa: E402

_cache_dir = os.environ.get("A3_JAX_TEST_COMPILATION_CACHE")
if not _cache_dir:
    _cache_dir = tempfile.mkdtemp(prefix="a3_jax_test_jax_cache_")
    atexit.register(shutil.rmtree, _cache_dir, ignore_errors=True)
jax.config.update("jax_compilation_cache_dir", _cache_dir)
jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)

EXPERT_EPISODES = 64  # distinct episodes per task in the shared expert rollouts
REPEATED = 16  # the first REPEATED keys appear again at the end of the batch (determinism checks)

@functools.lru_cache(maxsize=None)
def _scan_o1():
    """`a3_jax.envs.play`'s episode scan compiled at LLVM -O1: about 20 % less compile time than
    the default -O2, the same run time on these small batches."""
    from a3_jax.envs import play

    return jax.jit(play._scan, static_argnums=(0, 1), compiler_options={"xla_backend_optimization_level": 1})


@functools.lru_cache(maxsize=None)
def _expert_rollout(name: str):
    import numpy as np

    from a3_jax import envs
    from a3_jax.envs import experts, play

    env = envs.make(name)
    index = jax.numpy.concatenate([jax.numpy.arange(EXPERT_EPISODES), jax.numpy.arange(REPEATED)])
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(2024), i))(index)
    result = _scan_o1()(env, experts.make(env), play._reset_jit(env, keys), keys)
    return env, keys, jax.tree_util.tree_map(np.asarray, result)


@pytest.fixture(scope="session")
def expert_rollout():
    """`expert_rollout(name) -> (env, keys, Rollout as numpy)`, computed once per session.

    64 scripted-expert episodes with distinct keys, followed by 16 repeating the first 16 keys.
    """
    return _expert_rollout


# --- pytest-xdist (the README's `-n 2 --dist loadgroup`) -------------------------------------------
EXPERT_ROLLOUT_FILES = {"test_envs.py", "test_experts.py"}  # the users of `expert_rollout`


def pytest_collection_modifyitems(items):
    """One xdist group a test file, so that one worker runs it and computes its fixtures once; the
    files that share the expert rollouts (tens of seconds of MJX compilation a task) in one group."""
    for item in items:
        name = item.path.name
        item.add_marker(pytest.mark.xdist_group("expert_rollouts" if name in EXPERT_ROLLOUT_FILES else name))
