"""Host quaternion helpers against scipy's Rotation (an independent implementation)."""

import numpy as np
import pytest

from warpdem.rotations import (
    matrix_to_quat,
    quat_multiply,
    quat_rotate,
    quat_rotate_inverse,
    quat_to_matrix,
    random_quaternions,
)

Rotation = pytest.importorskip("scipy.spatial.transform").Rotation


def test_matrix_rotate_and_product_match_scipy():
    rng = np.random.default_rng(0)
    q = random_quaternions(200, rng)
    p = random_quaternions(200, rng)
    v = rng.normal(size=(200, 3))
    np.testing.assert_allclose(quat_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(quat_rotate(q, v), Rotation.from_quat(q).apply(v), atol=1e-13)
    np.testing.assert_allclose(quat_rotate_inverse(q, quat_rotate(q, v)), v, atol=1e-13)
    product = Rotation.from_quat(q) * Rotation.from_quat(p)
    np.testing.assert_allclose(quat_to_matrix(quat_multiply(q, p)), product.as_matrix(), atol=1e-13)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 0.3, np.pi / 2, np.pi - 1e-9, np.pi])
def test_matrix_to_quat_round_trip_including_half_turns(angle):
    for axis in np.eye(3).tolist() + [[1.0, 2.0, -2.0]]:
        axis = np.asarray(axis) / np.linalg.norm(axis)
        m = Rotation.from_rotvec(axis * angle).as_matrix()
        np.testing.assert_allclose(quat_to_matrix(matrix_to_quat(m)), m, atol=1e-12)


def test_random_quaternions_are_uniform_rotations():
    rng = np.random.default_rng(1)
    q = random_quaternions(20000, rng)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    # For rotations uniform on SO(3) every entry of the rotation matrix has mean 0 and variance 1/3.
    m = quat_to_matrix(q)
    assert np.abs(m.mean(axis=0)).max() < 0.02
    np.testing.assert_allclose(m.var(axis=0), 1 / 3, atol=0.02)
