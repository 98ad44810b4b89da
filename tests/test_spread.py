"""spread.py and A3Config.devices: one decision split over local devices is the same decision."""

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import pytest

from a3_jax import A3Config, commit, spread
from toy_policies import TargetPolicy

SCRIPT = textwrap.dedent("""
    import dataclasses
    import jax, jax.numpy as jnp, numpy as np
    jax.config.update("jax_num_cpu_devices", 2)
    assert jax.local_device_count() == 2, jax.devices()
    from a3_jax import A3Config, commit, models, spread
    from a3_jax.frozen import Frozen

    # batch_map is vmap: an odd batch (padded, then cut), a closure over a traced value, a tuple out.
    rows, scale = jnp.arange(15.0).reshape(5, 3), jnp.float32(2.0)
    def both(s, rows):
        return spread.batch_map(lambda r: (r * s, jnp.sum(r)), rows, devices=2)
    split = jax.jit(spread.over_devices(both, 2))(scale, rows)
    plain = jax.vmap(lambda r: (r * scale, jnp.sum(r)))(rows)
    for a, b in zip(split, plain):
        np.testing.assert_array_equal(a, b)

    # The bundled policy's decision, unsplit and split; K = 5 pads the samples to 6.
    policy, params = models.load("pick_place")
    dim = models.info("pick_place")["model"]["obs_dim"]
    keys = jax.random.split(jax.random.key(3), 12)
    frozen = Frozen(actions=jnp.full((2, policy.action_dim), 0.1), valid=jnp.bool_(True))
    for config, kwargs in [(A3Config(), {}), (A3Config(num_samples=5, suffix_rounds=1), {}),
                           (A3Config(num_samples=4), {"frozen": frozen})]:
        run = {d: jax.jit(lambda o, k, c=dataclasses.replace(config, devices=d):
                          commit(params, o, k, policy=policy, config=c, **kwargs)) for d in (1, 2)}
        horizons = []
        for key in keys:
            obs = models.make_obs(jax.random.normal(key, (dim,)))
            one, two = run[1](obs, key), run[2](obs, key)
            assert int(one.horizon) == int(two.horizon), (config, int(one.horizon), int(two.horizon))
            np.testing.assert_allclose(one.actions, two.actions, atol=1e-5)
            np.testing.assert_array_equal(one.info.v_inv, two.info.v_inv)
            np.testing.assert_array_equal(one.info.v_seq, two.info.v_seq)
            horizons.append(int(one.horizon))
        assert len(set(horizons)) > 1, horizons  # the decisions differ, so the equality means something

    # Parameters committed to one device (a training step's outputs) enter after `replicate`.
    pinned = jax.device_put(params, jax.devices()[0])
    obs = models.make_obs(jnp.zeros(dim))
    try:
        commit(pinned, obs, keys[0], policy=policy, config=A3Config(devices=2))
    except ValueError as error:
        assert "incompatible devices" in str(error), error
    else:
        raise AssertionError("committed parameters entered a 2-device decision")
    out = commit(spread.replicate(pinned, 2), obs, keys[0], policy=policy, config=A3Config(devices=2))
    assert int(out.horizon) == int(commit(params, obs, keys[0], policy=policy).horizon)
    print("OK")
""")


def test_split_decision_equals_unsplit_on_two_devices():
    env = dict(os.environ, JAX_PLATFORMS="cpu",
               PYTHONPATH=os.pathsep.join([os.path.dirname(__file__),
                                           os.path.dirname(os.path.dirname(os.path.abspath(__file__)))]))
    env.pop("XLA_FLAGS", None)
    out = subprocess.run([sys.executable, "-c", "import a3_jax\na3_jax.set_cpu_flags()\n" + SCRIPT], env=env,
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "OK" in out.stdout


def test_more_devices_than_the_process_has_is_one_clear_error():
    policy = TargetPolicy(horizon=4, action_dim=2)
    too_many = jax.local_device_count() + 1
    with pytest.raises(ValueError, match="jax_num_cpu_devices"):
        commit(None, jnp.zeros(2), jax.random.key(0), policy=policy, config=A3Config(devices=too_many))


@pytest.mark.parametrize("bad", [0, -1])
def test_devices_below_one_is_refused(bad):
    with pytest.raises(ValueError, match="devices must be ≥ 1"):
        A3Config(devices=bad)


def test_one_device_is_plain_vmap():
    rows = jnp.arange(6.0).reshape(3, 2)
    assert jnp.array_equal(spread.batch_map(jnp.sum, rows), jax.vmap(jnp.sum)(rows))
