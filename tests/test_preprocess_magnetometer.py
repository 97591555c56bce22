"""Magnetometer: hard/soft-iron recovery, tilt-compensated heading with declination, quality verdicts."""

import numpy as np
import pytest

from fgnav.preprocess import magnetometer as M
from fgnav.rotations import euler_to_R, wrap_pi

FIELD_UT = 56.0
INCLINATION_RAD = np.deg2rad(73.0)  # Calgary-like
B_NED_UT = FIELD_UT * np.array([np.cos(INCLINATION_RAD), 0.0, np.sin(INCLINATION_RAD)])
HARD_IRON_UT = np.array([12.0, -30.0, 8.0])
SOFT_IRON = np.array([[1.05, 0.03, -0.02], [0.03, 0.95, 0.04], [-0.02, 0.04, 1.02]])
NOISE_UT = 0.3


def _readings(rng, roll, pitch, heading, W=SOFT_IRON, V=HARD_IRON_UT, noise=NOISE_UT):
    R = euler_to_R(roll, pitch, heading)
    m_b = np.einsum("nji,j->ni", R, B_NED_UT)  # R_b_ned B_ned
    return m_b @ W.T + V + rng.normal(0.0, noise, m_b.shape)


def _random_attitudes(rng, n):
    return rng.uniform(-np.pi, np.pi, n), rng.uniform(-1.4, 1.4, n), rng.uniform(-np.pi, np.pi, n)


def test_ellipsoid_fit_recovers_hard_and_soft_iron():
    rng = np.random.default_rng(20)
    n = 500
    m = _readings(rng, *_random_attitudes(rng, n))
    cal = M.fit_calibration(m, field_ut=FIELD_UT)
    # LS over n well-spread readings: offset error ~ noise · sqrt(3 / n) ≈ 0.02 µT; 0.1 µT is > 4 sigma
    np.testing.assert_allclose(cal.offset_ut, HARD_IRON_UT, atol=0.1)
    np.testing.assert_allclose(cal.W_inv @ SOFT_IRON, np.eye(3), atol=5e-3)
    assert cal.residual_rel < 2 * NOISE_UT / FIELD_UT
    # without a given field, B is the ellipsoid's geometric-mean radius: det(W)^(1/3) B
    free = M.fit_calibration(m)
    assert free.field_ut == pytest.approx(np.linalg.det(SOFT_IRON) ** (1 / 3) * FIELD_UT, rel=2e-3)
    np.testing.assert_allclose(np.linalg.norm(cal.apply(m), axis=1), FIELD_UT, atol=5 * NOISE_UT)


def test_sphere_fit_hard_iron_only():
    rng = np.random.default_rng(21)
    m = _readings(rng, *_random_attitudes(rng, 300), W=np.eye(3))
    cal = M.fit_calibration(m, model="sphere")
    np.testing.assert_allclose(cal.offset_ut, HARD_IRON_UT, atol=0.1)
    assert cal.field_ut == pytest.approx(FIELD_UT, rel=2e-3)
    np.testing.assert_allclose(cal.W_inv, np.eye(3) * 1.0, atol=5e-3)
    with pytest.raises(ValueError, match="model must be"):
        M.fit_calibration(m, model="cube")
    with pytest.raises(ValueError, match="shape"):
        M.fit_calibration(m[:, :2])


def test_tilt_compensated_heading_with_declination():
    rng = np.random.default_rng(22)
    n = 400
    roll, pitch, heading = rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n), rng.uniform(-np.pi, np.pi, n)
    decl = np.deg2rad(14.5)
    m = _readings(rng, roll, pitch, heading - decl, W=np.eye(3), V=np.zeros(3), noise=0.0)
    psi = M.tilt_compensated_heading(m, roll, pitch, declination_rad=decl)
    np.testing.assert_allclose(wrap_pi(psi - heading), 0.0, atol=1e-9)
    # noisy: σ_ψ ≈ noise / horizontal field = 0.3 / 16.4 µT ≈ 1 deg; RMS within 2 deg
    mn = _readings(rng, roll, pitch, heading - decl, W=np.eye(3), V=np.zeros(3))
    err = wrap_pi(M.tilt_compensated_heading(mn, roll, pitch, decl) - heading)
    assert np.sqrt(np.mean(err**2)) < np.deg2rad(2.0)


def _drive(rng, n=1200, sensitivity=1.0, disturb=False):
    t = np.arange(n) * 0.5
    heading = np.deg2rad(200.0) + 1.5 * np.sin(2 * np.pi * t / 200.0)
    yaw_rate = np.gradient(heading, t)
    seen = heading[0] + sensitivity * (heading - heading[0])
    m = _readings(rng, np.zeros(n), np.zeros(n), seen, W=np.eye(3), V=np.zeros(3))
    if disturb:
        m[300:500] *= 1.3
    psi = M.tilt_compensated_heading(m, 0.0, 0.0)
    return t, heading, yaw_rate, m, psi


def test_quality_accepts_a_good_magnetometer():
    rng = np.random.default_rng(23)
    t, heading, yaw_rate, m, psi = _drive(rng)
    q = M.magnetometer_quality(m, psi, t_s=t, reference_heading_rad=heading, expected_field_ut=FIELD_UT)
    assert q.usable, q.reasons
    q2 = M.magnetometer_quality(m, psi, t_s=t, yaw_rate_radps=yaw_rate)
    assert q2.usable, q2.reasons
    assert q2.metrics["sensitivity"] == pytest.approx(1.0, abs=0.05)


def test_quality_rejects_the_moto_x_case():
    # thesis Fig. 6-9: the heading follows the turns with a fraction of their amplitude
    rng = np.random.default_rng(24)
    t, heading, yaw_rate, m, psi = _drive(rng, sensitivity=0.3)
    q = M.magnetometer_quality(m, psi, t_s=t, yaw_rate_radps=yaw_rate)
    assert not q.usable
    assert any("sensitivity" in r for r in q.reasons)
    q_ref = M.magnetometer_quality(m, psi, t_s=t, reference_heading_rad=heading)
    assert not q_ref.usable and any("reference" in r for r in q_ref.reasons)


def test_quality_rejects_disturbed_field():
    rng = np.random.default_rng(25)
    t, heading, _, m, psi = _drive(rng, disturb=True)
    q = M.magnetometer_quality(m, psi, expected_field_ut=FIELD_UT)
    assert not q.usable
    assert any("field magnitude" in r for r in q.reasons)
