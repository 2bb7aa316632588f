"""Rigid transforms and pose interpolation against hand-computed values and round trips."""

import numpy as np
import pytest

from nightbench.geometry import transforms as tf


def test_euler_matches_zyx_product():
    roll, pitch, yaw = 0.1, -0.2, 0.7
    Rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
    Ry = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    Rz = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
    np.testing.assert_allclose(tf.euler_to_matrix(roll, pitch, yaw), Rz @ Ry @ Rx, atol=1e-15)


def test_xyzrpy_round_trip_and_inverse():
    rng = np.random.default_rng(0)
    v = np.concatenate([rng.normal(size=(50, 3)) * 10, rng.uniform(-1.2, 1.2, size=(50, 3))], axis=1)
    T = tf.se3_from_xyzrpy(v)
    np.testing.assert_allclose(tf.xyzrpy_from_se3(T), v, atol=1e-12)
    np.testing.assert_allclose(T @ tf.inv_se3(T), np.broadcast_to(np.eye(4), T.shape), atol=1e-12)


def test_quaternion_round_trip():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(100, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    np.testing.assert_allclose(tf.matrix_to_quat(tf.quat_to_matrix(q)), q, atol=1e-12)
    # 90 degrees about z maps x to y
    R = tf.quat_to_matrix([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=1e-15)


def test_interpolate_poses_midpoint_and_range():
    t = np.array([0, 100, 200], dtype=np.int64)
    T = tf.se3_from_xyzrpy([[0, 0, 0, 0, 0, 0], [10, 0, 0, 0, 0, 0.4], [20, 2, 0, 0, 0, 0.8]])
    out = tf.interpolate_poses(np.array([50, 100, 150, 200]), t, T)
    np.testing.assert_allclose(out[0, :3, 3], [5, 0, 0])
    np.testing.assert_allclose(tf.matrix_to_euler(out[0, :3, :3]), [0, 0, 0.2], atol=1e-12)
    np.testing.assert_allclose(out[1], T[1], atol=1e-12)
    np.testing.assert_allclose(out[2, :3, 3], [15, 1, 0])
    np.testing.assert_allclose(out[3], T[2], atol=1e-12)
    with pytest.raises(ValueError, match="outside the pose log"):
        tf.interpolate_poses(np.array([50, 201]), t, T)
    with pytest.raises(ValueError, match="outside the pose log"):
        tf.interpolate_poses(np.array([-1]), t, T)
