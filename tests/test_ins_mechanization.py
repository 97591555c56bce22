"""Strapdown mechanization against closed-form motions on the rotating WGS84 Earth."""

import numpy as np
import pytest

from fgnav.constants import DEG, OMEGA_IE_RADPS
from fgnav.frames import R_ecef_ned, gravitation_ecef, gravity_ecef, lla_to_ecef, radii_of_curvature
from fgnav.ins.mechanization import mechanize, outputs
from fgnav.rotations import R_to_quat, euler_to_R, log_so3, quat_to_R

ATOL_POS_M = 0.005       # 5 mm after 300 s of free inertial navigation
ATOL_VEL_MPS = 1e-4
ATOL_ATT_RAD = 1e-8
DT_S = 0.005             # 200 Hz
DURATION_S = 300.0


def _parallel_motion(lat_rad, h_m, v_east_mps, R_n_b, t_s):
    """Closed form: constant east speed along a parallel at constant height, constant attitude in NED.

    The NED frame rotates about the Earth axis at λ̇ + Ω relative to inertial space, so body rate and specific
    force are constant in the body frame: ω_ib^b = R_b_e (0, 0, λ̇ + Ω), f^b = R_b_e (−W² ρ − G(r)).
    Returns (pos_ecef (n, 3), vel_ecef (n, 3), R_e_b (n, 3, 3), omega_ib_b (3,), f_ib_b (3,)).
    """
    _, n_m = radii_of_curvature(lat_rad)
    lon_rate = v_east_mps / ((n_m + h_m) * np.cos(lat_rad))
    lon = 0.3 + lon_rate * t_s
    pos = lla_to_ecef(np.full_like(t_s, lat_rad), lon, np.full_like(t_s, h_m))
    R_e_n = R_ecef_ned(np.full_like(t_s, lat_rad), lon)
    vel = R_e_n[:, :, 1] * v_east_mps
    R_e_b = R_e_n @ R_n_b
    w_total = lon_rate + OMEGA_IE_RADPS
    omega_b = R_e_b[0].T @ np.array([0.0, 0.0, w_total])
    a_i = -w_total**2 * np.array([pos[0, 0], pos[0, 1], 0.0])
    f_b = R_e_b[0].T @ (a_i - gravitation_ecef(pos[0]))
    return pos, vel, R_e_b, omega_b, f_b


@pytest.mark.parametrize("v_east", [0.0, 25.0])
@pytest.mark.parametrize("coning", [True, False])
def test_closed_form_parallel_motion(v_east, coning):
    lat = 47.0 * DEG
    R_n_b = euler_to_R(2.0 * DEG, -3.0 * DEG, 90.0 * DEG)
    n = int(DURATION_S / DT_S)
    t = np.arange(n + 1) * DT_S
    pos, vel, R_e_b, w_b, f_b = _parallel_motion(lat, 350.0, v_east, R_n_b, t)
    r, v, q = mechanize(pos[0], vel[0], R_to_quat(R_e_b[0]), np.full(n, DT_S), np.tile(w_b, (n, 1)),
                        np.tile(f_b, (n, 1)), coning=coning)
    assert np.linalg.norm(r[-1] - pos[-1]) < ATOL_POS_M
    assert np.linalg.norm(v[-1] - vel[-1]) < ATOL_VEL_MPS
    assert np.linalg.norm(log_so3(quat_to_R(q[-1]).T @ R_e_b[-1])) < ATOL_ATT_RAD


def test_stationary_specific_force_is_minus_gravity():
    """At rest the specific force is −γ^e (gravity incl. centrifugal): one step keeps v = 0 to 1e-9 m/s."""
    pos = lla_to_ecef(30 * DEG, 10 * DEG, 0.0)
    R_e_b = R_ecef_ned(30 * DEG, 10 * DEG) @ euler_to_R(0.0, 0.0, 0.0)
    f_b = -R_e_b.T @ gravity_ecef(pos)
    w_b = R_e_b.T @ np.array([0, 0, OMEGA_IE_RADPS])
    r, v, q = mechanize(pos, np.zeros(3), R_to_quat(R_e_b), np.full(200, DT_S), np.tile(w_b, (200, 1)),
                        np.tile(f_b, (200, 1)))
    assert np.max(np.abs(v)) < 1e-9


def test_bias_and_scale_correction_step1():
    """Step 1: a biased and scaled gyro/accel gives the same result as the ideal one once corrected."""
    lat = 10 * DEG
    R_n_b = euler_to_R(0.0, 0.0, 30 * DEG)
    n = 2000
    t = np.arange(n + 1) * DT_S
    pos, vel, R_e_b, w_b, f_b = _parallel_motion(lat, 0.0, 15.0, R_n_b, t)
    bg, ba = np.array([1e-4, -2e-4, 3e-4]), np.array([0.02, -0.01, 0.03])
    sg, sa = np.array([1e-3, -2e-3, 5e-4]), np.array([-1e-3, 2e-3, 1e-3])
    w_raw = w_b * (1 + sg) + bg
    f_raw = f_b * (1 + sa) + ba
    r, v, q = mechanize(pos[0], vel[0], R_to_quat(R_e_b[0]), np.full(n, DT_S), np.tile(w_raw, (n, 1)),
                        np.tile(f_raw, (n, 1)), bg, ba, sg, sa)
    assert np.linalg.norm(r[-1] - pos[-1]) < ATOL_POS_M


def test_outputs_round_trip():
    lat, lon, h = 0.7, -1.2, 123.0
    R_n_b = euler_to_R(0.1, -0.2, 2.5)
    pos = lla_to_ecef(lat, lon, h)
    R_e_b = R_ecef_ned(lat, lon) @ R_n_b
    v_ned = np.array([1.0, -2.0, 0.5])
    la, lo, hh, vn, Rn, eul = outputs(pos, R_ecef_ned(lat, lon) @ v_ned, R_to_quat(R_e_b))
    np.testing.assert_allclose([la[0], lo[0], hh[0]], [lat, lon, h], atol=1e-9)
    np.testing.assert_allclose(vn[0], v_ned, atol=1e-12)
    np.testing.assert_allclose(eul[0], [0.1, -0.2, 2.5], atol=1e-12)
