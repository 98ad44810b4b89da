"""MuJoCo is an extra: everything but the MJX suite imports and runs without it (in a subprocess that
cannot import `mujoco`), and the suite says how to install it."""

import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

NO_MUJOCO = '''
import importlib.abc, sys

class NoMuJoCo(importlib.abc.MetaPathFinder):
    """Finds `mujoco`, `mujoco.*` and `mujoco_mjx` nowhere, as if they were not installed."""

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("mujoco", "mujoco_mjx"):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, NoMuJoCo())
'''

SCRIPT = NO_MUJOCO + '''
import jax, jax.numpy as jnp
import a3_jax, a3_jax.strategies, a3_jax.models, a3_jax.train, a3_jax.data, a3_jax.eval, a3_jax.eval.host
from a3_jax import cli
from toy_policies import TargetPolicy

policy = TargetPolicy(horizon=4, action_dim=2)
decision = a3_jax.commit(None, jnp.ones(2), jax.random.key(0), policy=policy,
                         config=a3_jax.A3Config(num_samples=2, num_steps=2, verify_steps=1))
assert int(decision.horizon) == 4, decision.horizon
assert a3_jax.Fixed(policy, 2).name and callable(a3_jax.evaluate)
try:
    cli.main(["--help"])
except SystemExit as e:
    assert e.code == 0, e.code
assert not [m for m in sys.modules if m.split(".")[0] in ("mujoco", "mujoco_mjx")]
try:
    import a3_jax.envs
except ImportError as e:
    print("ENVS:", e)
'''


def test_core_runs_without_mujoco_and_envs_name_the_extra():
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join([ROOT, os.path.join(ROOT, "tests")]))
    out = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "ENVS: a3_jax.envs needs MuJoCo" in out.stdout and "pip install 'a3_jax[mjx]'" in out.stdout
