"""`a3_jax.models.fused`: the blocks as Pallas kernels (run here by Pallas's interpreter) compute the
reference blocks' function, only where a batch of chunks shares one context, and A³ decides the same."""

import dataclasses

import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import A3Config, commit, models
from a3_jax.models import fused

A, OBS = 3, 5


def _setup(horizon=10, dtype="float32", **extra):
    """A tiny reference policy with every weight perturbed (adaLN-Zero gates start at zero, which
    would hide the blocks), its fused twin, params and one observation."""
    config = models.preset("tiny", horizon=horizon, action_dim=A, obs_dim=OBS, num_tasks=2, dtype=dtype,
                           **extra)
    fresh = models.init_params(config, jax.random.key(0))
    leaves, tree = jax.tree.flatten(fresh.variables["params"])
    keys = jax.random.split(jax.random.key(1), len(leaves))
    noisy = [w + 0.3 * jax.random.normal(k, w.shape) for w, k in zip(leaves, keys)]
    params = models.with_weights(fresh, jax.tree.unflatten(tree, noisy))
    policy = models.make_policy(config)
    obs = models.make_obs(np.linspace(-1.0, 1.0, OBS).astype(np.float32), 1)
    return policy, models.with_compute(policy, fused_blocks=True), params, obs


def _batched_velocity(policy, params, obs, x, t=0.37):
    ctx = policy.encode(params, obs)
    return jax.jit(jax.vmap(lambda chunk: policy.velocity(params, ctx, chunk, jnp.float32(t))))(x)


def _pallas_calls(fn, *args) -> int:
    """pallas_call equations in the jaxpr of `fn(*args)`, sub-jaxprs included."""
    def count(jaxpr):
        total = 0
        for eqn in jaxpr.eqns:
            total += eqn.primitive.name == "pallas_call"
            for sub in jax.extend.core.jaxprs_in_params(eqn.params):
                total += count(sub)
        return total
    return count(jax.make_jaxpr(fn)(*args).jaxpr)


@pytest.mark.parametrize("horizon, batch", [(10, 1), (5, 3), (16, 12)])
def test_fused_blocks_compute_the_reference_velocity(horizon, batch):
    """float32: the kernels' velocity equals the Flax blocks' to float32 rounding, for chunk lengths
    that are and are not powers of two (padded to 16 tokens) and any batch size."""
    policy, fast, params, obs = _setup(horizon)
    x = jax.random.normal(jax.random.key(2), (batch, horizon, A))
    expected = _batched_velocity(policy, params, obs, x)
    got = _batched_velocity(fast, params, obs, x)
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, expected, rtol=2e-5, atol=2e-5)
    assert float(jnp.max(jnp.abs(expected))) > 0.5  # the blocks are doing something


@pytest.mark.parametrize("unroll, split", [(False, False), (True, True), (False, True)])
def test_every_kernel_structure_computes_the_same_velocity(monkeypatch, unroll, split):
    """The structures `benchmarks/fused_blocks.py time` sweeps on a GPU (chunk loops as loops or
    straight-line code, normalisation inside the products or in a kernel of its own: seven kernels
    a block) compute the reference's velocity too."""
    monkeypatch.setattr(fused, "UNROLL", unroll)
    monkeypatch.setattr(fused, "SPLIT_NORM", split)
    policy, fast, params, obs = _setup(10)
    x = jax.random.normal(jax.random.key(8), (3, 10, A))
    ctx = fast.encode(params, obs)
    shared = lambda chunks: jax.vmap(lambda c: fast.velocity(params, ctx, c, 0.5))(chunks)  # noqa: E731
    assert _pallas_calls(shared, x) == (7 if split else 5) * fast.module.config.depth
    np.testing.assert_allclose(_batched_velocity(fast, params, obs, x), _batched_velocity(policy, params, obs, x),
                               rtol=2e-5, atol=2e-5)


def test_bfloat16_fused_blocks_err_no_more_than_the_reference_does():
    """bfloat16: against the float32 velocity, the kernels' error is within the reference's own
    bfloat16 error (they keep their sums in float32, where the reference rounds some)."""
    policy32, _, params, obs = _setup()
    policy, fast, _, _ = _setup(dtype="bfloat16")
    x = jax.random.normal(jax.random.key(3), (8, 10, A))
    exact = _batched_velocity(policy32, params, obs, x)
    reference_error = float(jnp.max(jnp.abs(_batched_velocity(policy, params, obs, x) - exact)))
    fused_error = float(jnp.max(jnp.abs(_batched_velocity(fast, params, obs, x) - exact)))
    assert 0 < fused_error <= 1.5 * reference_error, (fused_error, reference_error)


def test_the_kernels_run_only_for_chunks_sharing_a_context():
    """Vmapped over chunks on one context: 5 kernels a block. Unbatched, or vmapped over observations
    too (an evaluation's environments), the reference runs, giving the same velocities."""
    policy, fast, params, obs = _setup()
    depth = fast.module.config.depth
    x = jax.random.normal(jax.random.key(4), (4, 10, A))
    ctx = fast.encode(params, obs)
    shared = lambda chunks: jax.vmap(lambda c: fast.velocity(params, ctx, c, 0.5))(chunks)  # noqa: E731
    assert _pallas_calls(shared, x) == 5 * depth
    assert _pallas_calls(lambda c: fast.velocity(params, ctx, c, 0.5), x[0]) == 0
    np.testing.assert_array_equal(fast.velocity(params, ctx, x[0], 0.5),
                                  policy.velocity(params, ctx, x[0], 0.5))

    states = jax.random.normal(jax.random.key(5), (2, OBS))

    def per_environment(p, state):
        context = p.encode(params, models.make_obs(state, 0))
        return jax.vmap(lambda c: p.velocity(params, context, c, 0.5))(x)

    many = jax.vmap(lambda s: per_environment(fast, s))
    assert _pallas_calls(many, states) == 0
    np.testing.assert_allclose(jax.jit(many)(states), jax.vmap(lambda s: per_environment(policy, s))(states),
                               rtol=1e-5, atol=1e-5)


def test_a3_decides_the_same_with_fused_blocks():
    """`commit` through the kernels: the same horizons and actions (float32) on several keys; the
    quantised verifier (simulated integers) takes the reference blocks and still decides."""
    policy, fast, params, obs = _setup()
    config = A3Config(num_samples=4, num_steps=4, verify_steps=3, delta_scale=4.0)  # horizons 1 … 4 here
    horizons = set()
    for seed in range(3):
        key = jax.random.key(seed)
        expected = commit(params, obs, key, policy=policy, config=config)
        got = commit(params, obs, key, policy=fast, config=config)
        assert int(got.horizon) == int(expected.horizon)
        horizons.add(int(got.horizon))
        np.testing.assert_allclose(got.actions, expected.actions, rtol=1e-4, atol=1e-4)
    assert len(horizons) > 1
    quantised = dataclasses.replace(config, verifier_bits=8)
    np.testing.assert_array_equal(commit(params, obs, key, policy=fast, config=quantised).horizon,
                                  commit(params, obs, key, policy=policy, config=quantised).horizon)


def test_fused_blocks_is_a_compile_option():
    """Off by default and absent from the JSON there; a bool; `with_compute` sets it; the
    attention maps (which the kernels do not produce) stay the reference's."""
    policy, fast, params, obs = _setup()
    assert not policy.module.config.fused_blocks and "fused_blocks" not in policy.module.config.to_dict()
    config = fast.module.config
    assert config.fused_blocks and models.ModelConfig.from_dict(config.to_dict()) == config
    with pytest.raises(ValueError, match="fused_blocks must be true or false"):
        dataclasses.replace(config, fused_blocks="yes").validate()
    ctx = policy.encode(params, obs)
    x = jax.random.normal(jax.random.key(6), (10, A))
    np.testing.assert_array_equal(fast.attention(params, ctx, x, 0.3), policy.attention(params, ctx, x, 0.3))


def test_tiles_divide_the_batch_and_fill_the_card():
    """Row tiles divide the padded rows (batch × 16·2^k), column tiles the width, and small batches
    get narrower column tiles so that the grid has at least `MIN_PROGRAMS` programs where it can."""
    for rows in (16, 48, 128, 320, 6400):
        for cols in (768, 2304, 3072, 64):
            block_rows, block_cols = fused._tiles(rows, cols)
            assert rows % block_rows == 0 and cols % block_cols == 0 and block_cols >= min(32, cols)
            if block_cols > 32:
                assert (rows // block_rows) * (cols // block_cols) >= fused.MIN_PROGRAMS
    assert fused._chunk(768) == 128 and fused._chunk(3072) == 128 and fused._chunk(32) == 32


def test_the_benchmark_settings_set_the_kernel_constants(monkeypatch):
    """`benchmarks/fused_blocks.py time --settings` names the module's constants by short keys."""
    import benchmark_scripts
    script = benchmark_scripts.load("fused_blocks")
    for constant in script.KNOBS.values():
        monkeypatch.setattr(fused, constant, getattr(fused, constant))
    script.apply_setting("unroll=0:split=1:rows=16")
    assert (fused.UNROLL, fused.SPLIT_NORM, fused.MAX_BLOCK_ROWS) == (False, True, 16)
    assert isinstance(fused.UNROLL, bool)
    with pytest.raises(ValueError, match="KEY one of unroll"):
        script.apply_setting("tiles=3")
