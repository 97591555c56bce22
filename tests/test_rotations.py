"""Rotations: exp/log, quaternions, Euler angles against scipy and closed forms."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fgnav import rotations as rot

ATOL = 1e-12


def test_euler_against_scipy_zyx():
    rng = np.random.default_rng(3)
    rpy = np.column_stack([rng.uniform(-3, 3, 50), rng.uniform(-1.5, 1.5, 50), rng.uniform(-3, 3, 50)])
    R = rot.euler_to_R(rpy[:, 0], rpy[:, 1], rpy[:, 2])
    R_ref = Rotation.from_euler("ZYX", rpy[:, ::-1]).as_matrix()
    np.testing.assert_allclose(R, R_ref, atol=ATOL)
    np.testing.assert_allclose(rot.R_to_euler(R), rpy, atol=1e-10)


def test_heading_is_clockwise_from_north():
    # heading 90 deg: body forward (x) points east (NED y)
    R = rot.euler_to_R(0.0, 0.0, np.pi / 2)
    np.testing.assert_allclose(R @ [1, 0, 0], [0, 1, 0], atol=ATOL)
    # pitch up: forward axis gets a negative down component
    R = rot.euler_to_R(0.0, 0.1, 0.0)
    assert (R @ [1, 0, 0])[2] < 0
    # roll right-wing-down: body y (right) gets a positive down component
    R = rot.euler_to_R(0.1, 0.0, 0.0)
    assert (R @ [0, 1, 0])[2] > 0


def test_exp_log_and_quaternion_consistency():
    rng = np.random.default_rng(4)
    phi = rng.normal(size=(100, 3))
    phi *= (rng.uniform(0, 3.0, 100) / np.linalg.norm(phi, axis=1))[:, None]
    R = rot.exp_so3(phi)
    np.testing.assert_allclose(R, Rotation.from_rotvec(phi).as_matrix(), atol=ATOL)
    np.testing.assert_allclose(rot.log_so3(R), phi, atol=1e-9)
    q = rot.quat_from_rotvec(phi)
    np.testing.assert_allclose(rot.quat_to_R(q), R, atol=ATOL)
    np.testing.assert_allclose(rot.quat_to_R(rot.R_to_quat(R)), R, atol=ATOL)


def test_small_angles_and_products():
    tiny = np.array([1e-10, -2e-10, 3e-10])
    np.testing.assert_allclose(rot.exp_so3(tiny), np.eye(3) + rot.skew(tiny), atol=1e-18)
    a, b = rot.quat_from_rotvec([0.1, 0.2, 0.3]), rot.quat_from_rotvec([-0.3, 0.1, 0.05])
    np.testing.assert_allclose(rot.quat_to_R(rot.quat_mul(a, b)), rot.quat_to_R(a) @ rot.quat_to_R(b), atol=ATOL)
    np.testing.assert_allclose(rot.quat_mul(a, rot.quat_conj(a)), [1, 0, 0, 0], atol=ATOL)
    v, w = np.array([1.0, 2.0, 3.0]), np.array([-0.5, 0.3, 2.0])
    np.testing.assert_allclose(rot.skew(v) @ w, np.cross(v, w), atol=ATOL)


@pytest.mark.parametrize("a, expected", [(190.0, -170.0), (-180.0, 180.0), (180.0, 180.0), (359.0, -1.0), (0.5, 0.5)])
def test_wrap_180(a, expected):
    assert rot.wrap_180(a) == pytest.approx(expected)
