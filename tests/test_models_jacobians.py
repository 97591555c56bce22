"""Every measurement model's Jacobians against central finite differences, in ECEF and in a local NED world."""

import numpy as np
import pytest

from fgnav.constants import DEG, OMEGA_IE_ECEF
from fgnav.frames import R_ecef_ned, lla_to_ecef
from fgnav.models.measurements import (Calib, GnssPosMeas, GnssVelMeas, HeadingMeas, HeightMeas, NavPoint, NhcMeas,
                                       OdometerMeas, StepSpeedMeas, ZaruMeas, ZuptMeas,
                                       att_jacobian_body)
from fgnav.models.world import ECEF, local_ned
from fgnav.rotations import euler_to_R, exp_so3

EPS = 1e-4  # central differences: truncation O(eps²), and no cancellation against ~6e6 m ECEF values
EPS_POS_M = 1e-3  # ECEF coordinates are ~6e6 m: a larger step avoids cancellation
RTOL_JAC = 1e-5
ATOL_JAC = 1e-6


def _state(world, rng):
    lat, lon, h = 0.6, 2.1, 220.0
    pos_w = world.pos_from_ecef(lla_to_ecef(lat, lon, h))
    R_w_ned = world.R_w_ned(lat, lon)
    nav = NavPoint(pos_w, R_w_ned @ np.array([12.0, -5.0, 0.4]),
                   R_w_ned @ euler_to_R(0.05, -0.03, 1.9), rng.normal(0, 0.2, 3))
    calib = Calib(np.array([-1.4, 0.1, -1.3]), euler_to_R(0.01, 0.011, -0.036), np.array([-1.9, 0.0, 0.3]))
    return nav, calib


def _perturbed(nav, calib, block, i, eps):
    d = np.zeros(3)
    d[i] = eps
    nav = NavPoint(nav.pos_w.copy(), nav.vel_w.copy(), nav.R_w_b.copy(), nav.omega_eb_b.copy())
    calib = Calib(calib.lever_arm_b_m.copy(), calib.R_v_b.copy(), calib.nhc_point_b_m.copy())
    if block == "pos":
        nav.pos_w = nav.pos_w + d
    elif block == "vel":
        nav.vel_w = nav.vel_w + d
    elif block == "att":
        nav.R_w_b = exp_so3(d) @ nav.R_w_b
    elif block == "bg":
        nav.omega_eb_b = nav.omega_eb_b - d      # ω_true = ω̂ − δb_g
    elif block == "lever":
        calib.lever_arm_b_m = calib.lever_arm_b_m + d
    elif block == "mount":
        calib.R_v_b = exp_so3(d) @ calib.R_v_b
    elif block == "nhc_point":
        calib.nhc_point_b_m = calib.nhc_point_b_m + d
    return nav, calib


def _measurements():
    lat, lon = 0.6, 2.1
    return [GnssPosMeas(1.0, lat + 1e-6, lon - 2e-6, 223.0, np.array([0.5, 0.6, 1.2])),
            GnssVelMeas(1.0, lat, lon, np.array([12.1, -4.9, 0.3]), np.array([0.05, 0.05, 0.1])),
            ZuptMeas(1.0, 0.01), NhcMeas(1.0, 0.1, 0.1), OdometerMeas(1.0, 12.5, 0.05), HeightMeas(1.0, 219.0, 0.3),
            HeadingMeas(1.0, 1.95, 0.01), StepSpeedMeas(1.0, 1.3, 0.15)]


@pytest.mark.parametrize("world_name", ["ecef", "ned0"])
@pytest.mark.parametrize("meas", _measurements(), ids=lambda m: m.kind)
def test_jacobians_match_finite_differences(world_name, meas):
    rng = np.random.default_rng(3)
    world = ECEF if world_name == "ecef" else local_ned(0.6, 2.1 + 1e-4, 200.0)
    nav, calib = _state(world, rng)
    lin = meas.linearize(nav, calib, world)
    blocks = ["pos", "vel", "att", "bg", "lever", "mount", "nhc_point"]
    for block in blocks:
        num = np.empty((lin.dim, 3))
        eps = EPS_POS_M if block == "pos" else EPS
        for i in range(3):
            rp = meas.linearize(*_perturbed(nav, calib, block, i, eps), world).residual
            rm = meas.linearize(*_perturbed(nav, calib, block, i, -eps), world).residual
            num[:, i] = -(rp - rm) / (2 * eps)    # residual = z − h
        ana = lin.jac.get(block, np.zeros((lin.dim, 3)))
        if meas.kind == "heading" and block == "pos":
            continue  # documented: dependence of the NED axes on position neglected
        scale = max(1.0, np.abs(num).max())
        np.testing.assert_allclose(ana, num, rtol=RTOL_JAC, atol=ATOL_JAC * scale, err_msg=f"{meas.kind}/{block}")


def test_covariances_are_symmetric_positive_definite():
    rng = np.random.default_rng(1)
    nav, calib = _state(ECEF, rng)
    for m in _measurements():
        cov = m.linearize(nav, calib, ECEF).cov
        np.testing.assert_allclose(cov, cov.T, atol=1e-15)
        assert np.all(np.linalg.eigvalsh(cov) > 0)


def test_gnss_position_residual_zero_at_truth():
    """The antenna fix computed from the IMU state and lever arm gives a zero residual (lever arm sign)."""
    lat, lon, h = 0.6, 2.1, 220.0
    R_n_b = euler_to_R(0.0, 0.0, 90 * DEG)
    lever = np.array([-1.5, 0.0, -1.0])        # 1.5 m behind, 1 m above the IMU
    p_imu = lla_to_ecef(lat, lon, h)
    R_e_b = R_ecef_ned(lat, lon) @ R_n_b
    from fgnav.frames import ecef_to_lla
    la, lo, ha = ecef_to_lla(p_imu + R_e_b @ lever)
    assert ha == pytest.approx(h + 1.0, abs=1e-6)
    m = GnssPosMeas(0.0, float(la), float(lo), float(ha), np.ones(3))
    r = m.linearize(NavPoint(p_imu, np.zeros(3), R_e_b), Calib(lever), ECEF).residual
    np.testing.assert_allclose(r, 0.0, atol=1e-6)


def test_body_attitude_jacobian_conversion():
    rng = np.random.default_rng(2)
    nav, calib = _state(ECEF, rng)
    lin = GnssPosMeas(1.0, 0.6, 2.1, 223.0, np.ones(3)).linearize(nav, calib, ECEF)
    Jb = att_jacobian_body(lin.jac["att"], nav.R_w_b)
    d = np.array([1e-4, -2e-4, 5e-5])
    m = GnssPosMeas(1.0, 0.6, 2.1, 223.0, np.ones(3))
    rp = m.linearize(NavPoint(nav.pos_w, nav.vel_w, nav.R_w_b @ exp_so3(d), nav.omega_eb_b), calib, ECEF).residual
    rm = m.linearize(NavPoint(nav.pos_w, nav.vel_w, nav.R_w_b @ exp_so3(-d), nav.omega_eb_b), calib, ECEF).residual
    np.testing.assert_allclose(-(rp - rm) / 2, Jb @ d, atol=1e-8)


@pytest.mark.parametrize("world_name", ["ecef", "ned0"])
def test_zaru_jacobians_and_residual(world_name):
    """ZARU: residual zero when the corrected gyro rate is the Earth rate in body; ∂h/∂δθ and ∂h/∂δb_g by central
    differences (a bias error δb_g lowers the true rate: the measurement is rebuilt from ω̄ − δb_g)."""
    rng = np.random.default_rng(5)
    world = ECEF if world_name == "ecef" else local_ned(0.6, 2.1 + 1e-4, 200.0)
    nav, calib = _state(world, rng)
    omega_ie_b = nav.R_w_b.T @ world.R_w_ecef @ OMEGA_IE_ECEF
    np.testing.assert_allclose(ZaruMeas(1.0, omega_ie_b, 1e-4).linearize(nav, calib, world).residual, 0.0,
                               atol=1e-15)
    w = omega_ie_b + rng.normal(0.0, 1e-3, 3)
    lin = ZaruMeas(1.0, w, 1e-4).linearize(nav, calib, world)
    np.testing.assert_allclose(lin.cov, np.eye(3) * 1e-8)
    for block in ("att", "bg"):
        num = np.empty((3, 3))
        for i in range(3):
            d = np.zeros(3)
            d[i] = EPS
            if block == "att":
                rp = ZaruMeas(1.0, w, 1e-4).linearize(*_perturbed(nav, calib, "att", i, EPS), world).residual
                rm = ZaruMeas(1.0, w, 1e-4).linearize(*_perturbed(nav, calib, "att", i, -EPS), world).residual
            else:
                rp = ZaruMeas(1.0, w - d, 1e-4).linearize(nav, calib, world).residual
                rm = ZaruMeas(1.0, w + d, 1e-4).linearize(nav, calib, world).residual
            num[:, i] = -(rp - rm) / (2 * EPS)
        np.testing.assert_allclose(lin.jac[block], num, rtol=RTOL_JAC, atol=1e-12, err_msg=block)
