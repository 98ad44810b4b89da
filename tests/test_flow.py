"""flow.py: Euler sampling, hard inpainting, guided inpainting, the loss; openpi time convention."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import flow

H, A = 6, 3


def exact_field(target):
    """The exact velocity toward one target: x_t − a = t·(ε − a), so v = (x_t − a)/t."""
    return lambda x, t: (x - target) / t


@pytest.mark.parametrize("num_steps", [1, 2, 3, 5, 10, 37])
def test_sample_linear_field_returns_target(num_steps):
    key_a, key_e = jax.random.split(jax.random.key(num_steps))
    target = jax.random.normal(key_a, (H, A))
    noise = jax.random.normal(key_e, (H, A))
    out = jax.jit(flow.sample, static_argnums=(0, 2))(exact_field(target), noise, num_steps)
    np.testing.assert_allclose(out, target, atol=2e-6)
    # The constant field ε − a is integrated exactly too.
    out = flow.sample(lambda x, t: noise - target, noise, num_steps)
    np.testing.assert_allclose(out, target, atol=2e-6)


def test_euler_times_run_from_noise_to_data():
    np.testing.assert_allclose(flow.euler_times(4), [1.0, 0.75, 0.5, 0.25])


def test_sample_matches_numpy_euler_loop():
    w = np.array(jax.random.normal(jax.random.key(1), (A, A))) * 0.3
    field = lambda x, t: jnp.tanh(x @ w) * (1 + t)
    noise = np.array(jax.random.normal(jax.random.key(2), (H, A)))
    x = noise.copy()
    for n in range(7):
        t = 1.0 - n / 7
        x = x - (1 / 7) * np.tanh(x @ w) * (1 + t)
    np.testing.assert_allclose(flow.sample(field, noise, 7), x, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("mask_kind", ["positions", "entries"])
def test_inpaint_holds_known_bit_exactly_and_replaces_before_each_call(mask_kind):
    keys = jax.random.split(jax.random.key(3), 3)
    known = jax.random.normal(keys[0], (H, A))
    noise = jax.random.normal(keys[1], (H, A))
    if mask_kind == "positions":
        mask = jnp.array([True, False, True, False, False, True])
        full = jnp.broadcast_to(mask[:, None], (H, A))
    else:
        full = mask = jax.random.bernoulli(keys[2], 0.5, (H, A))
    seen = []

    def field(x, t):
        seen.append(None)  # traced once per scan body
        # The known entries the model sees must be exactly t·ε + (1 − t)·known.
        return jnp.sin(x) + t + 10.0 * jnp.where(full, x - (t * noise + (1 - t) * known), 0.0)

    out = flow.inpaint(field, noise, known, mask, 5)
    assert np.array_equal(np.asarray(out)[np.asarray(full)], np.asarray(known)[np.asarray(full)])
    # With the replacement in place the penalty term vanishes, so the free entries equal a plain
    # Euler loop on sin(x) + t where the known entries follow their noised path.
    x = np.array(noise)
    for n in range(5):
        t = 1 - n / 5
        x = np.where(full, t * np.array(noise) + (1 - t) * np.array(known), x)
        x = x - 0.2 * (np.sin(x) + t)
    np.testing.assert_allclose(np.asarray(out)[~np.asarray(full)], x[~np.asarray(full)], rtol=1e-5, atol=1e-6)


def test_inpaint_with_empty_mask_is_sample():
    noise = jax.random.normal(jax.random.key(4), (H, A))
    field = lambda x, t: jnp.cos(x) * t
    np.testing.assert_array_equal(flow.inpaint(field, noise, noise * 0, jnp.zeros((H,), bool), 4),
                                  flow.sample(field, noise, 4))


def test_guidance_weight_is_clipped_and_matches_rtc_formula():
    beta = 5.0
    t = jnp.array([1.0, 0.9, 0.5, 0.2, 0.05])
    tau = 1 - np.asarray(t)
    with np.errstate(divide="ignore"):
        r2 = (1 - tau) ** 2 / (tau**2 + (1 - tau) ** 2)
        want = np.minimum(beta, (1 - tau) / (tau * r2))
    np.testing.assert_allclose(flow.guidance_weight(t, beta), want, rtol=1e-6)
    assert float(flow.guidance_weight(jnp.float32(1.0), beta)) == beta


def test_guided_inpaint_pulls_weighted_positions_toward_known():
    """Guidance alone, with a field that ignores `known`, moves weighted positions toward it.

    The field v = x − b is elementwise, so its denoised estimate â_0 = (1 − t)·x + t·b has a
    diagonal Jacobian: unweighted positions receive no guidance and must equal plain sampling.
    """
    keys = jax.random.split(jax.random.key(5), 3)
    b = jax.random.normal(keys[0], (H, A))
    noise = jax.random.normal(keys[1], (H, A))
    field = lambda x, t: x - b
    plain = flow.sample(field, noise, 10)
    known = plain + 2.0
    weights = jnp.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    guided = flow.guided_inpaint(field, noise, known, weights, 10, max_guidance=5.0)
    err_plain = float(jnp.abs(plain[:3] - known[:3]).mean())
    err_guided = float(jnp.abs(guided[:3] - known[:3]).mean())
    assert err_guided < 0.5 * err_plain
    np.testing.assert_allclose(guided[3:], plain[3:], atol=1e-6)
    # Zero weights everywhere: guidance is off and the result is plain sampling.
    np.testing.assert_allclose(flow.guided_inpaint(field, noise, known, 0 * weights, 10), plain, atol=1e-6)


def test_guided_inpaint_unrolled_equals_the_loop():
    keys = jax.random.split(jax.random.key(9), 2)
    known, noise = jax.random.normal(keys[0], (H, A)), jax.random.normal(keys[1], (H, A))
    field = lambda x, t: jnp.tanh(x - x.mean(0, keepdims=True)) * t + x
    weights = jnp.array([1.0, 1.0, 0.0, 0.0, 0.5, 0.0])
    np.testing.assert_allclose(flow.guided_inpaint(field, noise, known, weights, 5, unroll=True),
                               flow.guided_inpaint(field, noise, known, weights, 5), rtol=1e-5, atol=1e-6)


def test_sample_time_is_beta_1p5_1_on_open_interval():
    t = np.asarray(flow.sample_time(jax.random.key(6), (200_000,)))
    assert t.min() > 0.0009 and t.max() <= 1.0
    raw = (t - 0.001) / 0.999
    assert abs(raw.mean() - 0.6) < 0.005  # Beta(1.5, 1) mean = 1.5 / 2.5
    assert abs(np.mean(raw < 0.5) - 0.5**1.5) < 0.005  # CDF x^1.5


def test_flow_matching_loss_matches_numpy_and_is_zero_for_the_true_field():
    key = jax.random.key(7)
    actions = jax.random.normal(jax.random.key(8), (16, H, A))
    noise_key, time_key = jax.random.split(key)
    noise = np.asarray(jax.random.normal(noise_key, actions.shape))
    t = np.asarray(flow.sample_time(time_key, (16,)))
    model = lambda x, t: 0.5 * x + t[:, None, None]
    x_t = t[:, None, None] * noise + (1 - t[:, None, None]) * np.asarray(actions)
    want = np.mean((0.5 * x_t + t[:, None, None] - (noise - np.asarray(actions))) ** 2)
    np.testing.assert_allclose(flow.flow_matching_loss(model, actions, key), want, rtol=1e-5)
    truth = lambda x, t: (x - actions) / t[:, None, None]
    assert float(flow.flow_matching_loss(truth, actions, key)) < 1e-8
    # Weights drop entries from the mean.
    weights = jnp.zeros((16, H, 1)).at[:, :2].set(1.0)
    err = (0.5 * x_t + t[:, None, None] - (noise - np.asarray(actions))) ** 2
    np.testing.assert_allclose(flow.flow_matching_loss(model, actions, key, weights),
                               err[:, :2].mean(), rtol=1e-5)
