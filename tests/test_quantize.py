"""a3_jax/quantize.py and A3Config.verifier_bits: simulated integer quantisation of the linear layers
against a NumPy transcription, and the quantised verifier of `commit` (the paper's W4A4 verifier)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import A3Config, commit, models, quantize, strategies
from toy_policies import TargetPolicy


def np_quantize(x: np.ndarray, bits: int, axes: tuple) -> np.ndarray:
    """Symmetric round-to-nearest, one scale per slice: s = max|x| / (2^{b−1} − 1) over `axes`,
    q = clip(round(x / s), ±(2^{b−1} − 1)), x̂ = q·s; a zero slice stays 0."""
    levels = 2 ** (bits - 1) - 1
    peak = np.abs(x).max(axis=axes, keepdims=True)
    scale = np.where(peak > 0, peak / levels, 1.0)
    return np.clip(np.round(x / scale), -levels, levels) * scale


def test_fake_quantize_is_the_transcription():
    x = np.array(jax.random.normal(jax.random.key(0), (5, 7)), np.float32)
    x[2] = 0.0  # an all-zero row
    for bits in (2, 4, 8):
        for axes in ((1,), (0,), (0, 1)):
            got = np.asarray(quantize.fake_quantize(jnp.asarray(x), bits, axes))
            np.testing.assert_allclose(got, np_quantize(x, bits, axes), rtol=1e-6, atol=1e-7)
    rows = np.asarray(quantize.fake_quantize(jnp.asarray(x), 4, (1,)))
    assert np.all(rows[2] == 0)
    assert all(len(np.unique(np.abs(r))) <= 8 for r in rows)  # at most 2^{b−1} magnitudes, 0 included
    np.testing.assert_allclose(quantize.fake_quantize(jnp.asarray(rows), 4, (1,)), rows, rtol=1e-6)  # idempotent
    for bits in (1, 17, 4.0):
        with pytest.raises(ValueError, match="bits"):
            quantize.fake_quantize(jnp.asarray(x), bits, (1,))


def test_quantized_dot_general_rounds_rows_and_output_columns():
    """Dense (`x (T, I) · W (I, O)`) and DenseGeneral with two contracted axes: the activations get
    one scale per token, the weights one per output channel (over the contracted dims)."""
    k1, k2 = jax.random.split(jax.random.key(1))
    x, w = np.asarray(jax.random.normal(k1, (6, 4, 3))), np.asarray(jax.random.normal(k2, (4, 3, 5)))
    dot = quantize.dot_general(4)
    dims = (((1, 2), (0, 1)), ((), ()))
    got = dot(jnp.asarray(x), jnp.asarray(w), dims)
    want = np.einsum("tij,ijo->to", np_quantize(x, 4, (1, 2)), np_quantize(w, 4, (0, 1)))
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
    dense = dot(jnp.asarray(x[:, :, 0]), jnp.asarray(w[:, 0]), (((1,), (0,)), ((), ())))
    np.testing.assert_allclose(dense, np_quantize(x[:, :, 0], 4, (1,)) @ np_quantize(w[:, 0], 4, (0,)),
                               rtol=1e-5, atol=1e-5)


CONFIG = models.preset("tiny", horizon=4, action_dim=3, obs_dim=3, num_tasks=1)


def test_a_quantised_action_expert_has_the_same_variables_and_converges_with_bits():
    policy = models.make_policy(CONFIG)
    params = models.init_params(CONFIG, jax.random.key(0))
    leaves, tree = jax.tree.flatten(params.variables["params"])
    noisy = [x + 0.3 * jax.random.normal(jax.random.key(i), x.shape) for i, x in enumerate(leaves)]
    params = models.with_weights(params, jax.tree.unflatten(tree, noisy))  # no zero gate hides a layer
    obs = models.make_obs(np.array([0.1, -0.2, 0.3], np.float32))
    x, t = jax.random.normal(jax.random.key(2), (4, 3)), jnp.float32(0.4)
    full = policy.velocity(params, policy.encode(params, obs), x, t)
    errors = []
    for bits in (4, 8, 16):
        q = policy.quantized(bits)
        assert q.module.quant_bits == bits and q.horizon == policy.horizon and q != policy
        errors.append(float(jnp.abs(q.velocity(params, q.encode(params, obs), x, t) - full).max()))
    scale = float(jnp.abs(full).max())
    assert errors[0] > errors[1] > errors[2] and errors[0] > 0.05 * scale and errors[2] < 0.01 * scale
    off = policy.quantized(0)
    np.testing.assert_array_equal(off.velocity(params, off.encode(params, obs), x, t), full)
    assert not hasattr(TargetPolicy(), "quantized")


def test_commit_with_verifier_bits_verifies_with_the_quantised_policy():
    """`verifier_bits=b` is `verifier=policy.quantized(b)`, bit for bit: the same candidates (the
    full-precision policy's), the quantised model's checks. A policy that cannot quantise itself is
    refused with a message that says what to do."""
    policy = models.make_policy(CONFIG)
    params = models.init_params(CONFIG, jax.random.key(3))
    obs, key = models.make_obs(np.array([0.5, 0.0, -0.5], np.float32)), jax.random.key(4)
    config = A3Config(num_samples=4, num_steps=4, verify_steps=2, verifier_bits=4)
    implicit = commit(params, obs, key, policy=policy, config=config)
    explicit = commit(params, obs, key, policy=policy, config=A3Config(num_samples=4, num_steps=4, verify_steps=2),
                      verifier=policy.quantized(4))
    for a, b in zip(jax.tree.leaves(implicit), jax.tree.leaves(explicit)):
        np.testing.assert_array_equal(a, b)
    plain = commit(params, obs, key, policy=policy, config=A3Config(num_samples=4, num_steps=4, verify_steps=2))
    np.testing.assert_array_equal(plain.actions, implicit.actions)  # the draft: the full-precision candidates'
    np.testing.assert_array_equal(plain.info.labels, implicit.info.labels)
    with pytest.raises(ValueError, match="quantized"):
        commit(None, jnp.zeros(3), key, policy=TargetPolicy(horizon=4, action_dim=3), config=config)
    value = strategies.parse("a3:verifier_bits=4", policy)
    assert value.config.verifier_bits == 4 and value.name == "a3:verifier_bits=4"
    for bad in (1, 17):
        with pytest.raises(ValueError, match="verifier_bits"):
            A3Config(verifier_bits=bad)
