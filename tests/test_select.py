"""select.py: the committed horizon is the clamped longest verified prefix."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import select


def np_horizon(v_inv, v_seq, lo, hi):
    run = 0
    for a, b in zip(v_inv, v_seq):
        if not (a and b):
            break
        run += 1
    return min(max(max(1, run), lo), hi)


@pytest.mark.parametrize("h", [1, 2, 4])
def test_every_pattern_matches_numpy(h):
    fn = jax.jit(select.committed_horizon, static_argnums=(2, 3))
    for bits in itertools.product([False, True], repeat=2 * h):
        v_inv, v_seq = np.array(bits[:h]), np.array(bits[h:])
        for lo in range(1, h + 1):
            for hi in range(lo, h + 1):
                assert int(fn(jnp.array(v_inv), jnp.array(v_seq), lo, hi)) == np_horizon(v_inv, v_seq, lo, hi)


def test_prefix_closed_and_at_least_one():
    v = jnp.array([True, True, False, True, True, True])
    assert int(select.committed_horizon(v, jnp.ones(6, bool), 1, 6)) == 2
    assert int(select.committed_horizon(jnp.zeros(6, bool), jnp.ones(6, bool), 1, 6)) == 1
    assert int(select.committed_horizon(jnp.ones(6, bool), jnp.ones(6, bool), 1, 6)) == 6
    assert int(select.committed_horizon(jnp.ones(6, bool), jnp.ones(6, bool), 1, 4)) == 4
    assert int(select.committed_horizon(jnp.zeros(6, bool), jnp.ones(6, bool), 3, 4)) == 3


def test_bad_input_is_rejected():
    v = jnp.ones(4, bool)
    with pytest.raises(TypeError, match="bool"):
        select.committed_horizon(v.astype(jnp.float32), v, 1, 4)
    with pytest.raises(ValueError, match="min_horizon"):
        select.committed_horizon(v, v, 3, 2)
    with pytest.raises(ValueError, match="H"):
        select.committed_horizon(v, v, 1, 5)
    with pytest.raises(ValueError, match=r"\(H,\)"):
        select.committed_horizon(v, jnp.ones(3, bool), 1, 3)
