"""conditioning.py: the shift measure, the Gaussian measurement against NumPy, the policy measurement."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import A3Config, flow, verify
from a3_jax.eval import conditioning
from a3_jax.eval.gaussian_field import ar1
from toy_policies import TargetPolicy

H = 8


def np_mean_recursion(cov, known, mask, num_steps, inpainting, max_guidance=5.0):
    """The mean of the re-decoded chunk on the zero-mean Gaussian field, in NumPy.

    The field `v = M_t·x`, `M_t = (t·I − (1 − t)·Σ)·S_t⁻¹`, is linear and so is every step of
    both methods (the guided Jacobian `I − t·M_t` is constant in x), so the mean over ε follows
    the same recursion started at E[ε] = 0, with the held positions at their mean `(1 − t)·c`.
    """
    h = len(mask)
    x = np.zeros(h)
    for n in range(num_steps):
        t = 1 - n / num_steps
        m = (t * np.eye(h) - (1 - t) * cov) @ np.linalg.inv(t**2 * np.eye(h) + (1 - t) ** 2 * cov)
        if inpainting == "hard":
            x = np.where(mask, (1 - t) * known, x)
            x = x - m @ x / num_steps
        else:
            jac = np.eye(h) - t * m
            g = jac.T @ (mask * (known - jac @ x))
            tau = 1 - t
            r2 = t**2 / (tau**2 + t**2)
            c = max_guidance if tau == 0 else min(max_guidance, t / (tau * r2))
            x = x - (m @ x - c * g) / num_steps
    return np.where(mask, known, x)


def test_shift_is_zero_for_the_prior_one_for_the_exact_mean_and_nan_without_a_shift():
    mask = np.arange(H) < 2
    prior, exact = np.zeros((H, 1)), np.linspace(0, 1, H)[:, None]
    assert conditioning.shift(exact, exact, prior, mask) == (0.0, 1.0)
    got = conditioning.shift(prior, exact, prior, mask)
    assert got.fraction == 0.0 and got.error == pytest.approx(np.abs(exact[2:]).mean())
    assert conditioning.shift(0.5 * exact, exact, prior, mask).fraction == pytest.approx(0.5)
    assert np.isnan(conditioning.shift(exact, prior, prior, mask).fraction)


@pytest.mark.parametrize("inpainting", verify.INPAINTINGS)
@pytest.mark.parametrize("num_steps", [3, 10])
def test_reverify_on_the_gaussian_field_follows_the_numpy_mean_recursion(inpainting, num_steps):
    """Antithetic noise pairs (ε, −ε) make the sample mean of an affine map exact."""
    field = ar1(H, 0.9)
    known = jnp.full((H, 1), 2.0)
    mask = np.arange(H) < 3
    eps = jax.random.normal(jax.random.key(0), (8, H, 1))
    noise = jnp.concatenate([eps, -eps])
    out = verify.reverify(field.velocity, known, jnp.broadcast_to(mask, (16, H)), noise, num_steps,
                          inpainting=inpainting)
    want = np_mean_recursion(np.asarray(field.cov, np.float64), 2.0, mask, num_steps, inpainting)
    np.testing.assert_allclose(np.asarray(out).mean(0)[:, 0], want, atol=2e-4)


@pytest.mark.parametrize("inpainting", verify.INPAINTINGS)
def test_empty_context_is_plain_sampling(inpainting):
    field = ar1(H, 0.9)
    key = jax.random.key(1)
    got = conditioning.redecoded_mean(field.velocity, jnp.full((H, 1), 2.0), jnp.zeros(H, bool), key,
                                      num_samples=64, num_steps=5, inpainting=inpainting)
    noise = jax.random.normal(key, (64, H, 1))
    want = jax.vmap(lambda e: flow.sample(field.velocity, e, 5))(noise).mean(0)
    np.testing.assert_allclose(got, want, atol=1e-6)


@pytest.mark.parametrize("inpainting", verify.INPAINTINGS)
def test_independent_positions_do_not_shift(inpainting):
    """ρ = 0: the exact conditional of the free positions is the prior; neither method moves them."""
    field = ar1(H, 0.0)
    known = jnp.full((H, 1), 2.0)
    mean = conditioning.redecoded_mean(field.velocity, known, jnp.arange(H) < 4, jax.random.key(2),
                                       num_samples=4096, num_steps=5, inpainting=inpainting)
    assert float(jnp.abs(mean[4:]).max()) < 0.06


def test_guided_conditions_more_than_hard_which_stays_biased_at_many_steps():
    """Hard replacement with a deterministic sampler treats the free positions' own noise as data:
    even at 200 steps it achieves under a quarter of the exact shift from one held position, while
    guidance gets over half of it at 5 steps."""
    field, key = ar1(H, 0.9), jax.random.key(3)
    known, mask = jnp.full((H, 1), 2.0), jnp.arange(H) == 0
    run = lambda how, n: conditioning.gaussian_conditioning(field, known, mask, key, num_samples=4096,
                                                            num_steps=n, inpainting=how)
    hard5, guided5, hard200 = run("hard", 5), run("guided", 5), run("hard", 200)
    assert 0.05 < hard5.fraction < hard200.fraction < 0.25
    assert guided5.fraction > 0.5 and guided5.error < hard5.error


def test_gaussian_table_rows():
    rows = conditioning.gaussian_table(horizon=4, steps=(2,), num_samples=16)
    assert [(r["context"], r["inpainting"]) for r in rows] == [
        (c, m) for c in ("first", "prefix", "others") for m in verify.INPAINTINGS]
    assert rows[0]["exact_free_mean"] == pytest.approx(2.0 * (0.9 + 0.81 + 0.729) / 3, rel=1e-5)


def test_context_masks_are_none_prefix_others_and_invariance():
    consensus = jnp.array([0.2, 0.9, 0.5, 0.9, 0.1, 0.3, 0.7, 0.4])
    masks = np.asarray(conditioning.context_masks(consensus))
    inv, seq = verify.contexts(consensus)
    assert masks.shape == (4, H, H) and not masks[0].any()
    np.testing.assert_array_equal(masks[1], seq)
    np.testing.assert_array_equal(masks[2], ~np.eye(H, dtype=bool))
    np.testing.assert_array_equal(masks[3], inv)


@pytest.mark.parametrize("scatter_from", [None, 3])
def test_policy_conditioning_on_a_policy_without_coupling(scatter_from):
    """Exact positions always re-decode the draft; scattered ones ignore every context alike."""
    policy = TargetPolicy(horizon=H, action_dim=3, scatter_from=scatter_from)
    obs = jax.random.normal(jax.random.key(4), (5, 3))
    config = A3Config(num_samples=4, num_steps=3)
    rows = conditioning.policy_conditioning(policy, None, obs, jax.random.key(5), steps=(2, 3),
                                            config=config)
    want = [(m, n) for m in verify.INPAINTINGS for n in (2, 3)]
    assert [(r["inpainting"], r["steps"]) for r in rows] == want
    for r in rows:
        assert set(r["pass_rate"]) == set(conditioning.CONTEXTS) and r["observations"] == 5
        by_position = np.array([r["pass_by_position"][c] for c in conditioning.CONTEXTS])
        assert by_position.shape == (4, H)
        if scatter_from is None:
            assert all(v == 1.0 for v in r["pass_rate"].values()) and r["a3_horizon"] == H
            assert max(r["deviation"].values()) < 1e-5
        else:
            assert (by_position[:, :3] == 1.0).all()
            assert len(set(r["pass_rate"].values())) == 1 and len(set(r["deviation"].values())) == 1
