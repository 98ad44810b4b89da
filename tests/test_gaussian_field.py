"""gaussian_field.py: the exact flow of a correlated Gaussian and its conditional mean."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import flow
from a3_jax.eval.gaussian_field import GaussianField, ar1

H = 6


def test_velocity_at_noise_is_x_minus_mean_and_sampling_reproduces_the_gaussian():
    field = GaussianField(jnp.linspace(-1, 1, H), ar1(H, 0.8).cov * 0.5)
    x = jax.random.normal(jax.random.key(0), (H, 2))
    np.testing.assert_allclose(field.velocity(x, jnp.float32(1.0)), x - field.mean[:, None], rtol=1e-6)
    noise = jax.random.normal(jax.random.key(1), (20_000, H, 1))
    out = np.asarray(jax.vmap(lambda e: flow.sample(field.velocity, e, 100))(noise))[..., 0]
    np.testing.assert_allclose(out.mean(0), field.mean, atol=0.03)
    np.testing.assert_allclose(np.cov(out.T), field.cov, atol=0.03)


def test_conditional_mean_of_ar1_is_markov():
    """AR(1) is Markov: holding position 2 at c gives E[a_j] = ρ^|j − 2|·c on both sides."""
    field = ar1(H, 0.7)
    known = np.zeros((H, 2))
    known[2] = [1.5, -2.0]
    mask = np.arange(H) == 2
    got = field.conditional_mean(known, mask)
    want = 0.7 ** np.abs(np.arange(H) - 2)[:, None] * known[2]
    np.testing.assert_allclose(got, want, rtol=1e-6)
    # Holding 0 … 3 leaves 4, 5 depending on position 3 alone.
    known[:4] = np.arange(4)[:, None]
    got = field.conditional_mean(known, np.arange(H) < 4)
    np.testing.assert_allclose(got[4:], [[0.7 * 3] * 2, [0.49 * 3] * 2], rtol=1e-6)
    np.testing.assert_array_equal(got[:4], known[:4])
    # Nothing held: the prior mean.
    np.testing.assert_array_equal(field.conditional_mean(known, np.zeros(H, bool)), np.zeros((H, 2)))


def test_ar1_rejects_bad_arguments():
    with pytest.raises(ValueError, match="rho"):
        ar1(H, 1.0)
