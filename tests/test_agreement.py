"""a3_jax/eval/agreement.py: cheaper A³ variants decided on the same observations and keys as the
reference, beside the reference with fresh noise."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax.eval.agreement import FRESH, agreement, along_expert, decisions, parse_variant
from a3_jax.eval.tasks import load_task
from toy_policies import TargetPolicy


def test_agreement_on_known_horizons():
    got = agreement(np.array([3, 5, 2, 10]), np.array([3, 4, 4, 10]))
    assert got == {"decisions": 4, "same": 0.5, "mean_reference": 5.0, "mean_variant": 5.25,
                   "mean_abs_diff": 0.75, "shorter": 0.25, "longer": 0.25}
    with pytest.raises(ValueError, match="horizon arrays"):
        agreement(np.array([1, 2]), np.array([1]))


def test_parse_variant_reads_spec_and_dtype():
    policy = load_task("reach").policy
    fast = parse_variant("a3:verify_steps=2", policy)
    assert fast.config.verify_steps == 2 and fast.policy.module.config.dtype == "float32"
    half = parse_variant("a3:num_samples=4@bfloat16", policy)
    assert half.config.num_samples == 4 and half.policy.module.config.dtype == "bfloat16"
    assert policy.module.config.dtype == "float32"  # the bundled policy is left as it was
    with pytest.raises(ValueError, match="dtype must be one of"):
        parse_variant("a3@int8", policy)
    with pytest.raises(ValueError, match="not an A³ strategy"):
        parse_variant("fixed:3", policy)
    with pytest.raises(ValueError, match="needs a FlaxPolicy"):
        parse_variant("a3@bfloat16", TargetPolicy(horizon=4, action_dim=2))


def test_fresh_noise_redraws_the_decision_and_bf16_computes_in_bf16():
    """The same observations and keys: the reference is reproducible, `fresh` draws other drafts,
    and the bf16 variant's drafts differ from float32's by bf16 rounding, not by a redraw."""
    setup = load_task("reach")
    obs = jax.vmap(setup.env.reset)(jax.random.split(jax.random.key(0), 2)).obs
    keys = jax.random.split(jax.random.key(1), 2)
    reference = decisions(setup, parse_variant("a3", setup.policy))
    first, again = reference(obs, keys), reference(obs, keys)
    fresh = decisions(setup, parse_variant("a3", setup.policy), fresh=True)(obs, keys)
    half = decisions(setup, parse_variant("a3@bfloat16", setup.policy))(obs, keys)
    np.testing.assert_array_equal(first.actions, again.actions)
    redraw = float(jnp.abs(fresh.actions - first.actions).max())
    rounding = float(jnp.abs(half.actions - first.actions).max())
    assert redraw > 1e-3 and 0 < rounding < redraw


@pytest.mark.slow  # three A³ variants compiled on a bundled policy: ~25 s
def test_along_expert_decides_the_same_states_with_each_variant():
    """On reach's bundled policy: 16-bit verification gives the reference's horizons, every row
    covers the same decisions, and the network work follows K·num_steps + 2H·verify_steps."""
    rows = along_expert("reach", [FRESH, "a3:verifier_bits=16", "a3:verify_steps=2"], episodes=2, steps=4,
                        every=2)
    assert [r["variant"] for r in rows] == [FRESH, "a3:verifier_bits=16", "a3:verify_steps=2"]
    assert all(r["decisions"] == 4 and r["nfe_reference"] == 8 * 10 + 20 * 5 for r in rows)
    assert [r["nfe"] for r in rows] == [180, 180, 8 * 10 + 20 * 2]
    assert rows[1]["same"] == 1.0 and rows[0]["mean_reference"] == rows[2]["mean_reference"]
