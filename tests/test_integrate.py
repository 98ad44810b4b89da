"""integrate.py: induced states against a NumPy transcription of the kinematic integrator."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax import integrate


def np_exp(w):
    """Rotation vector -> matrix by the matrix exponential series (independent of Rodrigues)."""
    k = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    out, term = np.eye(3), np.eye(3)
    for n in range(1, 30):
        term = term @ k / n
        out = out + term
    return out


def np_induced(actions, gripper_dims, rotation, absolute):
    cont = actions[..., : actions.shape[-1] - gripper_dims]
    if absolute:
        return cont
    k, h, _ = cont.shape
    if rotation == "none":
        out = np.zeros_like(cont)
        for j in range(h):
            out[:, j] = cont[:, : j + 1].sum(1)
        return out
    out = np.zeros((k, h, 6))
    for i in range(k):
        pos, r = np.zeros(3), np.eye(3)
        for j in range(h):
            pos = pos + cont[i, j, :3]
            r = np_exp(cont[i, j, 3:]) @ r
            angle = np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))
            axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
            out[i, j] = np.concatenate([pos, axis * angle / (2 * np.sin(angle))])
    return out


@pytest.mark.parametrize("k,h,a,g", [(1, 1, 2, 1), (4, 10, 4, 1), (8, 5, 7, 1), (3, 6, 3, 0)])
@pytest.mark.parametrize("absolute", [False, True])
def test_sum_and_absolute_modes_match_numpy(k, h, a, g, absolute):
    actions = np.asarray(jax.random.normal(jax.random.key(h * a), (k, h, a)))
    fn = jax.jit(lambda x: integrate.induced_states(x, gripper_dims=g, absolute=absolute))
    got = fn(actions)
    assert got.shape == (k, h, a - g)
    np.testing.assert_allclose(got, np_induced(actions, g, "none", absolute), rtol=1e-5, atol=1e-5)


def test_so3_composition_matches_numpy():
    actions = 0.3 * np.asarray(jax.random.normal(jax.random.key(0), (5, 8, 7)))
    got = integrate.induced_states(actions, gripper_dims=1, rotation="so3")
    np.testing.assert_allclose(got, np_induced(actions, 1, "so3", False), rtol=1e-4, atol=1e-5)


def test_so3_of_rotations_about_one_axis_is_their_sum():
    w = np.zeros((2, 6, 7), np.float32)
    w[..., 5] = 0.1  # yaw steps
    got = integrate.induced_states(w, rotation="so3")
    np.testing.assert_allclose(got[..., 5], np.cumsum(w[..., 5], 1), atol=1e-6)


def test_so3_exp_log_round_trip_and_small_angles():
    w = 0.5 * jax.random.normal(jax.random.key(1), (100, 3))
    np.testing.assert_allclose(integrate.so3_log(integrate.so3_exp(w)), w, atol=1e-5)
    tiny = jnp.array([[1e-9, 0.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(integrate.so3_log(integrate.so3_exp(tiny)), tiny, atol=1e-8)


def test_bad_input_is_rejected():
    with pytest.raises(TypeError, match="floating"):
        integrate.induced_states(jnp.zeros((2, 3, 4), jnp.int32))
    with pytest.raises(ValueError, match=r"\(K, H, A\)"):
        integrate.induced_states(jnp.zeros((3, 4)))
    with pytest.raises(ValueError, match="gripper_dims"):
        integrate.induced_states(jnp.zeros((2, 3, 4)), gripper_dims=4)
    with pytest.raises(ValueError, match="rotation"):
        integrate.induced_states(jnp.zeros((2, 3, 4)), rotation="euler")
    with pytest.raises(ValueError, match="6 continuous"):
        integrate.induced_states(jnp.zeros((2, 3, 5)), rotation="so3")
