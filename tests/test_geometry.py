"""Tests of a3_jax.envs.geometry against NumPy transcriptions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from a3_jax.envs import geometry


def test_yaw_quaternion_round_trip_and_rotation_columns():
    yaws = np.linspace(-3.1, 3.1, 13)
    quats = geometry.yaw_quat(jnp.asarray(yaws))
    np.testing.assert_allclose(geometry.quat_yaw(quats), yaws, atol=1e-5)
    for yaw, quat in zip(yaws, quats):
        rot6 = np.asarray(geometry.quat_rot6(quat))
        np.testing.assert_allclose(rot6, [np.cos(yaw), np.sin(yaw), 0, -np.sin(yaw), np.cos(yaw), 0], atol=1e-6)
        assert float(geometry.quat_up_z(quat)) == pytest.approx(1.0)
    tipped = jnp.array([np.cos(0.5), np.sin(0.5), 0.0, 0.0])  # 1 rad about x
    assert float(geometry.quat_up_z(tipped)) == pytest.approx(np.cos(1.0), abs=1e-6)


def test_wrap_quarter():
    angles = np.linspace(-7, 7, 101)
    wrapped = np.asarray(geometry.wrap_quarter(jnp.asarray(angles)))
    assert np.all(wrapped >= -np.pi / 4 - 1e-6) and np.all(wrapped < np.pi / 4 + 1e-6)
    np.testing.assert_allclose(np.cos(4 * wrapped), np.cos(4 * angles), atol=1e-5)


def test_sample_separated_keeps_away_from_anchors():
    anchors = jnp.array([[0.0, 0.0], [0.1, 0.1]])
    keys = jax.random.split(jax.random.PRNGKey(0), 200)
    points = jax.vmap(lambda k: geometry.sample_separated(k, (-0.15, -0.15), (0.15, 0.15), anchors, jnp.array([0.1, 0.05])))(keys)
    points = np.asarray(points)
    assert np.all(np.abs(points) <= 0.15)
    assert np.all(np.linalg.norm(points - np.array([0.0, 0.0]), axis=1) >= 0.1)
    assert np.all(np.linalg.norm(points - np.array([0.1, 0.1]), axis=1) >= 0.05)
    assert len(np.unique(points.round(6), axis=0)) == 200
    # impossible constraint: the candidate with the largest clearance
    far = geometry.sample_separated(jax.random.PRNGKey(1), (-0.1, -0.1), (0.1, 0.1), jnp.zeros((1, 2)), 1.0)
    assert np.linalg.norm(np.asarray(far)) > 0.1
