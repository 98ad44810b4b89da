"""The reference action expert: protocol, shapes, conditioning, attention, encode-once, bundles."""

import dataclasses
import json
import pathlib
import shutil

import chex
import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import flow, models
from a3_jax.models.serialization import CheckpointError, write_json
from a3_jax.policy import FlowPolicy, Normalization

H, A, OBS, TASKS = 4, 3, 3, 2
CONFIG = models.preset("tiny", horizon=H, action_dim=A, obs_dim=OBS, num_tasks=TASKS)


@pytest.fixture(scope="module")
def policy():
    return models.make_policy(CONFIG)


@pytest.fixture(scope="module")
def params():
    """Initial weights with every leaf perturbed, so that no zero-initialised gate hides a path."""
    fresh = models.init_params(CONFIG, jax.random.key(0))
    leaves, tree = jax.tree.flatten(fresh.variables["params"])
    sizes = [x.size for x in leaves]
    noise = np.split(np.asarray(jax.random.normal(jax.random.key(1), (sum(sizes),))),
                     np.cumsum(sizes)[:-1])
    noisy = [x + 0.3 * n.reshape(x.shape) for x, n in zip(leaves, noise)]
    return models.with_weights(fresh, jax.tree.unflatten(tree, noisy))


def obs(state=(0.1, -0.2, 0.3), task=0):
    return models.make_obs(np.asarray(state, np.float32), task)


def x_t(seed=0):
    return jax.random.normal(jax.random.key(seed), (H, A))


def test_presets_validate_roundtrip_and_hash():
    for name in models.PRESETS:
        config = models.preset(name, action_dim=4, obs_dim=20, num_tasks=3).validate()
        assert models.ModelConfig.from_dict(config.to_dict()) == config
        assert hash(config) == hash(dataclasses.replace(config))
    assert models.preset("small").width >= 128 and models.preset("large").width >= 512


@pytest.mark.parametrize("change, match", [
    (dict(width=30, heads=4), "divisible"), (dict(dtype="float64"), "dtype"),
    (dict(depth=0), "depth"), (dict(action_dim=0), "action_dim"),
    (dict(attention="flash"), "attention must be one of"), (dict(attention="cudnn"), "16-bit dtype")])
def test_config_errors(change, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(CONFIG, **change).validate()


def test_from_dict_rejects_unknown_fields():
    with pytest.raises(ValueError, match="unknown"):
        models.ModelConfig.from_dict({**CONFIG.to_dict(), "colour": "red"})


def test_policy_is_a_hashable_flow_policy(policy):
    assert isinstance(policy, FlowPolicy)
    assert (policy.horizon, policy.action_dim) == (H, A)
    assert hash(policy) == hash(models.make_policy(CONFIG)) and policy == models.make_policy(CONFIG)
    assert hasattr(policy, "attention") and hasattr(policy, "normalization")


def test_params_structure():
    fresh = models.init_params(CONFIG, jax.random.key(0), Normalization(jnp.ones(A), 2 * jnp.ones(A)),
                               np.ones((TASKS, OBS)), 3 * np.ones((TASKS, OBS)))
    assert set(fresh.variables) == {"params", "obs_stats"}
    chex.assert_shape([fresh.variables["obs_stats"]["mean"], fresh.variables["obs_stats"]["std"]],
                      (TASKS, OBS))
    np.testing.assert_array_equal(fresh.normalization.std, 2 * np.ones(A))
    np.testing.assert_array_equal(fresh.variables["obs_stats"]["std"], 3 * np.ones((TASKS, OBS)))


def test_shapes_and_dtypes(policy, params):
    ctx = policy.encode(params, obs())
    shape = (CONFIG.depth, CONFIG.prefix_length, CONFIG.heads, CONFIG.head_dim)
    chex.assert_shape([ctx.keys, ctx.values], shape)
    v = policy.velocity(params, ctx, x_t(), jnp.float32(0.4))
    chex.assert_shape(v, (H, A))
    assert v.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(v)))


def test_attention_rows_are_distributions(policy, params):
    ctx = policy.encode(params, obs())
    weights = policy.attention(params, ctx, x_t(), jnp.float32(0.7))
    chex.assert_shape(weights, (CONFIG.heads, H, H))
    assert bool(jnp.all(weights >= 0))
    np.testing.assert_allclose(weights.sum(-1), 1.0, atol=1e-5)
    assert float(jnp.std(weights)) > 1e-4  # not uniform: the map carries information


def test_velocity_depends_on_every_input(policy, params):
    def v(o=None, x=None, t=0.5):
        return policy.velocity(params, policy.encode(params, o or obs()),
                               x_t() if x is None else x, jnp.float32(t))
    base = v()
    moved_first = x_t().at[0].add(1.0)
    assert float(jnp.abs(v(x=moved_first)[-1] - base[-1]).max()) > 1e-4  # positions attend
    assert float(jnp.abs(v(o=obs(state=(1.0, 1.0, 1.0))) - base).max()) > 1e-4
    assert float(jnp.abs(v(o=obs(task=1)) - base).max()) > 1e-4
    assert float(jnp.abs(v(t=0.9) - base).max()) > 1e-4


def test_obs_normalised_inside_with_per_task_stats(policy, params):
    mean = np.asarray([[0.5, -1.0, 2.0], [0.0, 3.0, 1.0]], np.float32)
    std = np.asarray([[2.0, 0.5, 1.0], [1.0, 4.0, 0.25]], np.float32)
    raw = np.asarray([1.0, 0.0, -1.0], np.float32)
    stats = models.with_obs_stats(params, mean, std)
    plain = models.with_obs_stats(params, np.zeros((TASKS, OBS)), np.ones((TASKS, OBS)))
    for task in range(TASKS):
        a = policy.encode(stats, obs(raw, task))
        b = policy.encode(plain, obs((raw - mean[task]) / std[task], task))
        np.testing.assert_allclose(a.keys, b.keys, rtol=1e-5, atol=1e-6)


def test_short_obs_is_zero_padded_only_by_a_model_that_declares_it(policy, params):
    """A state of the wrong length is a caller's mistake unless the model pads (`pad_obs`)."""
    with pytest.raises(ValueError, match=f"has 2 entries; this policy reads exactly {OBS} .*pad_obs is false"):
        policy.encode(params, obs((0.1, -0.2), 1))
    padding = models.make_policy(dataclasses.replace(CONFIG, pad_obs=True))
    short = padding.encode(params, obs((0.1, -0.2), 1))
    padded = padding.encode(params, obs((0.1, -0.2, 0.0), 1))
    np.testing.assert_array_equal(short.keys, padded.keys)
    with pytest.raises(ValueError, match=f"has {OBS + 1} entries; this policy reads at most {OBS}"):
        padding.encode(params, obs((0.0,) * (OBS + 1)))


def test_pad_obs_is_written_only_when_true_and_read_back():
    """Configs that do not pad compare equal to those written before `pad_obs` existed."""
    assert "pad_obs" not in CONFIG.to_dict()
    assert models.ModelConfig.from_dict(CONFIG.to_dict()) == CONFIG
    padding = dataclasses.replace(CONFIG, pad_obs=True)
    assert padding.to_dict()["pad_obs"] is True
    assert models.ModelConfig.from_dict(padding.to_dict()) == padding
    with pytest.raises(ValueError, match="pad_obs must be true or false"):
        dataclasses.replace(CONFIG, pad_obs="yes").validate()


def test_unrolled_depth_is_the_same_function_of_the_same_weights(policy, params):
    """`unroll_depth` changes the compiled program, not the model: same parameter tree, velocities
    equal to float32 rounding, and the field is stored only when true."""
    unrolled_config = dataclasses.replace(CONFIG, unroll_depth=True)
    unrolled = models.make_policy(unrolled_config)
    fresh = models.init_params(unrolled_config, jax.random.key(0))
    assert jax.tree.structure(fresh.variables) == jax.tree.structure(params.variables)
    x = jax.random.normal(jax.random.key(2), (H, A))
    for task in range(TASKS):
        expected = policy.velocity(params, policy.encode(params, obs(task=task)), x, 0.4)
        got = unrolled.velocity(params, unrolled.encode(params, obs(task=task)), x, 0.4)
        np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)
    assert "unroll_depth" not in CONFIG.to_dict()
    assert models.ModelConfig.from_dict(unrolled_config.to_dict()) == unrolled_config
    with pytest.raises(ValueError, match="unroll_depth must be true or false"):
        dataclasses.replace(CONFIG, unroll_depth=1).validate()


@pytest.mark.parametrize("extra", [{}, {"horizons": (2, 4)}])
def test_jax_nn_attention_is_the_same_attention(params, extra):
    """`attention="xla"` (jax.nn.dot_product_attention, the call cuDNN's kernel shares) computes the
    einsum reference's velocity, Mixture-of-Horizons masks included, and the same attention maps;
    the option is a compile choice: the same weights, stored in the JSON only when not the default."""
    config = dataclasses.replace(CONFIG, **extra)
    reference = models.make_policy(config)
    weights = models.init_params(config, jax.random.key(0))
    weights = models.with_weights(weights, jax.tree.map(lambda w: w + 0.2, weights.variables["params"]))
    fused = models.with_compute(reference, attention="xla")
    assert fused.module.config.attention == "xla" and "attention" not in config.to_dict()
    assert models.ModelConfig.from_dict(fused.module.config.to_dict()) == fused.module.config
    x = x_t(7)
    ctx = reference.encode(weights, obs(task=1))
    np.testing.assert_allclose(fused.velocity(weights, ctx, x, 0.7), reference.velocity(weights, ctx, x, 0.7),
                               rtol=1e-5, atol=1e-5)
    np.testing.assert_array_equal(fused.attention(weights, ctx, x, 0.7), reference.attention(weights, ctx, x, 0.7))
    if config.horizons:
        for got, expected in zip(fused.horizon_velocities(weights, ctx, x, 0.7),
                                 reference.horizon_velocities(weights, ctx, x, 0.7)):
            np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-5)


def test_with_compute_changes_the_computation_not_the_policy(policy, params):
    """`with_compute` keeps the weights and everything a decision reads beside them: straight-line
    blocks give the same velocities, bfloat16 close ones; None keeps a setting; other policies and
    unknown dtypes are refused by name."""
    straight = models.with_compute(policy, unroll_depth=True)
    half = models.with_compute(straight, dtype="bfloat16")
    assert straight.module.config.unroll_depth and half.module.config.unroll_depth
    assert half.module.config.dtype == "bfloat16" and straight.module.config.dtype == CONFIG.dtype
    assert (half.default_horizon, half.mode_scale) == (policy.default_horizon, policy.mode_scale)
    x = x_t(3)
    expected = policy.velocity(params, policy.encode(params, obs()), x, 0.6)
    np.testing.assert_allclose(straight.velocity(params, straight.encode(params, obs()), x, 0.6), expected,
                               rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(half.velocity(params, half.encode(params, obs()), x, 0.6), expected, rtol=0.1, atol=0.1)
    with pytest.raises(ValueError, match="dtype"):
        models.with_compute(policy, dtype="float8")
    with pytest.raises(ValueError, match="reference action expert"):
        models.with_compute(object(), unroll_depth=True)


def _weight_converts(jaxpr, shapes) -> int:
    """float32 → bfloat16 converts of arrays shaped like a weight in `shapes`, sub-jaxprs included."""
    count = 0
    for eqn in jaxpr.eqns:
        if eqn.primitive.name == "convert_element_type":
            (operand,) = eqn.invars
            aval = operand.aval
            count += (aval.dtype == jnp.float32 and eqn.params["new_dtype"] == jnp.bfloat16
                      and tuple(aval.shape) in shapes)
        for sub in jax.extend.core.jaxprs_in_params(eqn.params):
            count += _weight_converts(sub, shapes)
    return count


@pytest.mark.parametrize("extra", [{}, {"horizons": (2, 4)}, {"action_bins": 8}])
def test_compute_params_gives_the_same_outputs_without_converting_weights(params, extra):
    """`compute_params` stores the weights a bfloat16 model casts before use in bfloat16: encode,
    velocity and every capability give the same bits (with the quantised verifier too), and the
    velocity converts no weight any more; a float32 policy's params come back as they were."""
    config = dataclasses.replace(CONFIG, dtype="bfloat16", **extra)
    half = models.make_policy(config)
    full = models.with_weights(models.init_params(config, jax.random.key(3)),
                               jax.tree.map(lambda x: x + 0.1, models.init_params(config, jax.random.key(4)).variables["params"]))
    cast = models.compute_params(half, full)
    dtypes = {jax.tree_util.keystr(path): leaf.dtype
              for path, leaf in jax.tree_util.tree_leaves_with_path(cast.variables["params"])}
    assert dtypes["['blocks']['qkv']['kernel']"] == jnp.bfloat16
    assert dtypes["['blocks']['modulation']"] == dtypes["['action_out']['kernel']"] == jnp.float32
    x = x_t(5)
    for p in (half, half.quantized(4)) if not extra else (half,):  # the quantised verifier once
        ctx_full, ctx_cast = p.encode(full, obs(task=1)), p.encode(cast, obs(task=1))
        chex.assert_trees_all_equal(ctx_cast, ctx_full)
        np.testing.assert_array_equal(p.velocity(cast, ctx_cast, x, 0.3), p.velocity(full, ctx_full, x, 0.3))
        np.testing.assert_array_equal(p.attention(cast, ctx_cast, x, 0.3), p.attention(full, ctx_full, x, 0.3))
    if config.horizons:
        chex.assert_trees_all_equal(half.horizon_velocities(cast, ctx_cast, x, 0.3),
                                    half.horizon_velocities(full, ctx_full, x, 0.3))
    if config.action_bins:
        np.testing.assert_array_equal(half.discrete_actions(cast, obs()), half.discrete_actions(full, obs()))
    blocks = full.variables["params"]["blocks"]
    shapes = {blocks[name]["kernel"].shape[1:] for name in ("qkv", "out", "mlp_in", "mlp_out")}

    def converts(p):
        ctx = half.encode(p, obs())
        return _weight_converts(jax.make_jaxpr(lambda w: half.velocity(w, ctx, x, 0.3))(p).jaxpr, shapes)

    assert converts(full) >= 4 and converts(cast) == 0
    assert models.compute_params(models.make_policy(CONFIG), params).variables["params"] is params.variables["params"]
    with pytest.raises(ValueError, match="reference action expert"):
        models.compute_params(object(), params)


def test_evaluation_reads_a_bfloat16_policy_with_bfloat16_weights(tmp_path):
    """`a3 eval`'s loader hands the harness `compute_params`' weights: a bfloat16 policy's linear
    layers arrive in bfloat16, a float32 (bundled) policy's params as `models.load` gives them."""
    from a3_jax.eval.tasks import load_task

    config = models.preset("tiny", dtype="bfloat16", horizon=10, action_dim=4, obs_dim=10, num_tasks=1)
    models.save_policy(tmp_path / "half", config, models.init_params(config, jax.random.key(0)), tasks=["reach"])
    weights = load_task("reach", policy=str(tmp_path / "half")).params.variables["params"]
    assert weights["blocks"]["mlp_in"]["kernel"].dtype == jnp.bfloat16
    assert weights["time_modulation"]["kernel"].dtype == jnp.float32
    chex.assert_trees_all_equal(load_task("reach").params, models.load("reach")[1])


def test_bundled_multi_task_policy_declares_padding():
    """`multi` reads pick_place's 24 and peg_insert's 26 entries as its 30; a task policy pads nothing."""
    assert models.load("multi")[0].module.config.pad_obs
    assert not models.load("push")[0].module.config.pad_obs


def test_obs_errors(policy, params):
    with pytest.raises(ValueError, match=f"has {OBS + 1} entries; this policy reads exactly {OBS}"):
        policy.encode(params, obs((0.0,) * (OBS + 1)))
    with pytest.raises(ValueError, match="needs 'task'"):
        policy.encode(params, {"state": jnp.zeros(OBS)})
    with pytest.raises(ValueError, match="vmap"):
        policy.encode(params, models.make_obs(jnp.zeros((2, OBS)), 0))
    with pytest.raises(ValueError, match="x_t"):
        policy.velocity(params, policy.encode(params, obs()), jnp.zeros((H + 1, A)), 0.5)


def test_encode_runs_once_per_decision(policy, params):
    """One decision = one encode and many velocity calls (K chunks × N steps) in one jit."""
    traced = {"encode": 0, "velocity": 0}
    ran = {"encode": 0}

    def count_run():
        ran["encode"] += 1

    def encode(params, o):
        traced["encode"] += 1
        jax.debug.callback(count_run)
        return policy.encode(params, o)

    def velocity(params, ctx, x, t):
        traced["velocity"] += 1
        return policy.velocity(params, ctx, x, t)

    @jax.jit
    def decide(params, o, key):
        ctx = encode(params, o)
        noise = jax.random.normal(key, (8, H, A))
        return jax.vmap(lambda n: flow.sample(lambda x, t: velocity(params, ctx, x, t), n, 5))(noise)

    for i in range(3):
        chunks = decide(params, obs(task=i % 2), jax.random.key(i))
        jax.block_until_ready(chunks)
    assert chunks.shape == (8, H, A)
    assert traced["encode"] == 1 and ran["encode"] == 3
    assert traced["velocity"] >= 1


class TestVariants(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_velocity_same_with_and_without_jit(self):
        policy = models.make_policy(CONFIG)
        params = models.init_params(CONFIG, jax.random.key(3))
        fn = self.variant(lambda p, o, x, t: policy.velocity(p, policy.encode(p, o), x, t))
        reference = policy.velocity(params, policy.encode(params, obs()), x_t(), jnp.float32(0.3))
        np.testing.assert_allclose(fn(params, obs(), x_t(), jnp.float32(0.3)), reference,
                                   rtol=1e-5, atol=1e-6)


def test_time_embedding():
    emb = models.time_embedding(jnp.float32(0.0), 8)
    np.testing.assert_allclose(emb, [0, 0, 0, 0, 1, 1, 1, 1], atol=1e-7)
    assert models.time_embedding(jnp.float32(0.5), 16).shape == (16,)


def test_bfloat16_compute_gives_float32_velocity(policy, params):
    """bf16 changes only the computation: same float32 weights, close float32 output."""
    low = models.make_policy(dataclasses.replace(CONFIG, dtype="bfloat16"))
    v = low.velocity(params, low.encode(params, obs()), x_t(), jnp.float32(0.5))
    reference = policy.velocity(params, policy.encode(params, obs()), x_t(), jnp.float32(0.5))
    assert v.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(v)))
    scale = float(jnp.abs(reference).max())
    np.testing.assert_allclose(v, reference, atol=0.1 * scale)


def test_save_and_load_policy_bit_identical(tmp_path, policy, params):
    saved = models.save_policy(tmp_path / "p", CONFIG, params, tasks=["a", "b"])
    directory = shutil.move(saved, tmp_path / "moved")  # nothing in it may depend on its path
    loaded_policy, loaded = models.load_policy(directory)
    assert loaded_policy == policy
    assert jax.tree.structure(loaded) == jax.tree.structure(params)
    for a, b in zip(jax.tree.leaves(loaded), jax.tree.leaves(params)):
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert models.info(str(directory))["tasks"] == ["a", "b"]
    assert str(tmp_path) not in "".join(  # orbax's commit_success.txt is a log line, never read
        p.read_text(errors="ignore") for p in pathlib.Path(directory).rglob("*")
        if p.is_file() and p.name != "commit_success.txt")
    with pytest.raises(FileExistsError):
        models.save_policy(directory, CONFIG, params)


def test_load_policy_errors(tmp_path, params):
    directory = models.save_policy(tmp_path / "p", CONFIG, params)
    with pytest.raises(CheckpointError, match="no policy named"):
        models.load("no-such-policy")
    with pytest.raises(CheckpointError, match="not found"):
        models.load_policy(tmp_path / "empty")
    broken = tmp_path / "broken"
    shutil.copytree(directory, broken)
    data_files = sorted(p for p in (broken / "arrays").rglob("*") if p.is_file() and p.parent.name == "d")
    biggest = max(data_files, key=lambda p: p.stat().st_size)
    raw = bytearray(biggest.read_bytes())
    raw[len(raw) // 2: len(raw) // 2 + 16] = bytes(16)  # zero 16 bytes in the middle
    biggest.write_bytes(bytes(raw))
    with pytest.raises(CheckpointError):
        models.load_policy(broken)
    (broken / "policy.json").write_text('{"format": "a3_jax.policy/1", "mod')
    with pytest.raises(CheckpointError, match="not valid JSON"):
        models.load_policy(broken)
    other = tmp_path / "other"
    shutil.copytree(directory, other)
    meta = (other / "policy.json").read_text().replace('"width": 32', '"width": 64')
    (other / "policy.json").write_text(meta)
    with pytest.raises(CheckpointError, match="checksum mismatch"):  # policy.json edited by hand
        models.load_policy(other)
    write_json(other / "policy.json", json.loads(meta))  # a consistent policy.json, foreign arrays
    with pytest.raises(CheckpointError, match="cannot read the arrays"):
        models.load_policy(other)


PAPER_DEFAULT_HORIZON = {"metaworld_mt10": 3, "metaworld_mt10_weak": 3, "metaworld_mt10_moh": 3,
                         "metaworld_mt10_adahorizon": 3}
"""Bundled policies whose default execution horizon is the paper's for their benchmark, not H/2."""


@pytest.mark.parametrize("name", models.available())
def test_bundled_policies_load_and_run(name):
    policy, params = models.load(name)
    meta = models.info(name)
    assert meta["tasks"] and "training" in meta
    state = np.zeros((policy.module.config.obs_dim,), np.float32)
    v = policy.velocity(params, policy.encode(params, models.make_obs(state, 0)),
                        jnp.zeros((policy.horizon, policy.action_dim)), jnp.float32(0.5))
    assert bool(jnp.all(jnp.isfinite(v)))
    # Every bundled policy declares its calibrated mode scale and its default horizon: H/2, or the
    # paper's for its benchmark (MetaWorld: 3 of H = 5).
    assert policy.mode_scale > 0
    assert policy.default_horizon == PAPER_DEFAULT_HORIZON.get(name, policy.horizon // 2)
    size = sum(p.stat().st_size for p in pathlib.Path(models.bundle.bundled_root(), name).rglob("*")
               if p.is_file())
    assert size < 8 * 2**20


def test_declared_metadata_reaches_the_policy_and_is_validated(tmp_path, params):
    directory = models.save_policy(tmp_path / "p", CONFIG, params, mode_scale=0.5)
    models.bundle.declare(str(directory), default_horizon=2)
    policy, _ = models.load_policy(directory)
    assert (policy.mode_scale, policy.default_horizon) == (0.5, 2)
    assert models.info(str(directory))["checksums"]  # the arrays' record is untouched
    for bad in ({"default_horizon": CONFIG.horizon + 1}, {"mode_scale": 0.0}):
        with pytest.raises(ValueError, match="must be"):
            models.bundle.declare(str(directory), **bad)
    assert models.load_policy(directory)[0].default_horizon == 2  # nothing written on a refusal
    meta = (directory / "policy.json").read_text().replace('"mode_scale": 0.5', '"mode_scale": -1')
    write_json(directory / "policy.json", json.loads(meta))  # sealed: the value itself is refused
    with pytest.raises(CheckpointError, match="mode_scale"):
        models.load_policy(directory)


def test_load_by_name_from_the_bundle_root(tmp_path, monkeypatch, params):
    monkeypatch.setattr(models.bundle, "bundled_root", lambda: tmp_path)
    models.save_policy(tmp_path / "push", CONFIG, params, tasks=["push"])
    assert models.available() == ["push"]
    policy, loaded = models.load("push")
    assert policy == models.make_policy(CONFIG)
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(loaded), jax.tree.leaves(params)))
