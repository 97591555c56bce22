"""Geodesy and gravity: round trips, edge cases, and published normal-gravity values."""

import numpy as np
import pytest

from fgnav import frames
from fgnav.constants import DEG, OMEGA_IE_RADPS, WGS84_A_M, WGS84_B_M

ATOL_POS_M = 1e-6  # 1 micrometre
ATOL_ANGLE_RAD = 1e-6 / WGS84_A_M  # 1 micrometre on the Earth's surface
ATOL_GRAVITY_MPS2 = 1e-8  # against closed-form/published values given to 10 digits
ATOL_J2_VS_SOMIGLIANA_MPS2 = 1.5e-4  # J2 truncation of the gravitation model (15 mGal, measured max 12)
ATOL_DEFLECTION_MPS2 = 2e-4  # horizontal part of the J2 model vs the normal (about 4 arc-seconds)


def test_round_trip_lla_ecef_many_points():
    rng = np.random.default_rng(1)
    lat = rng.uniform(-np.pi / 2, np.pi / 2, 2000)
    lon = rng.uniform(-np.pi, np.pi, 2000)
    h = rng.uniform(-500.0, 20000.0, 2000)
    p = frames.lla_to_ecef(lat, lon, h)
    lat2, lon2, h2 = frames.ecef_to_lla(p)
    np.testing.assert_allclose(lat2, lat, atol=ATOL_ANGLE_RAD, rtol=0)
    np.testing.assert_allclose(h2, h, atol=ATOL_POS_M, rtol=0)
    np.testing.assert_allclose(frames.lla_to_ecef(lat2, lon2, h2), p, atol=ATOL_POS_M, rtol=0)


@pytest.mark.parametrize("lat_deg, lon_deg, h_m, expected", [
    (0.0, 0.0, 0.0, (WGS84_A_M, 0.0, 0.0)),
    (0.0, 90.0, 0.0, (0.0, WGS84_A_M, 0.0)),
    (0.0, 180.0, 10000.0, (-(WGS84_A_M + 10000.0), 0.0, 0.0)),
    (90.0, 0.0, 0.0, (0.0, 0.0, WGS84_B_M)),
    (-90.0, 0.0, 10000.0, (0.0, 0.0, -(WGS84_B_M + 10000.0))),
])
def test_lla_to_ecef_closed_form(lat_deg, lon_deg, h_m, expected):
    np.testing.assert_allclose(frames.lla_to_ecef(lat_deg * DEG, lon_deg * DEG, h_m), expected, atol=ATOL_POS_M)


@pytest.mark.parametrize("pos, lat_deg, h_m", [
    ((0.0, 0.0, WGS84_B_M), 90.0, 0.0),
    ((0.0, 0.0, -(WGS84_B_M + 10000.0)), -90.0, 10000.0),
    ((WGS84_A_M + 10000.0, 0.0, 0.0), 0.0, 10000.0),
])
def test_ecef_to_lla_poles_equator_altitude(pos, lat_deg, h_m):
    lat, _, h = frames.ecef_to_lla(np.array(pos))
    assert abs(lat - lat_deg * DEG) < ATOL_ANGLE_RAD
    assert abs(h - h_m) < ATOL_POS_M


def test_ned_enu_round_trip_and_axes():
    ref = (45.0 * DEG, 7.0 * DEG, 300.0)
    ned = np.array([[100.0, -50.0, 3.0], [0.0, 0.0, -1000.0]])
    e = frames.ned_to_ecef(ned, ref)
    np.testing.assert_allclose(frames.ecef_to_ned(e, ref), ned, atol=ATOL_POS_M)
    enu = frames.ecef_to_enu(e, ref)
    np.testing.assert_allclose(enu[:, [1, 0]], ned[:, [0, 1]], atol=ATOL_POS_M)
    np.testing.assert_allclose(enu[:, 2], -ned[:, 2], atol=ATOL_POS_M)
    # 'down' is along minus the ellipsoid normal: moving 1 km up changes only the height
    lat, lon, h = frames.ecef_to_lla(frames.ned_to_ecef(np.array([0.0, 0.0, -1000.0]), ref))
    assert abs(h - 1300.0) < ATOL_POS_M and abs(lat - ref[0]) < ATOL_ANGLE_RAD


def test_rotation_ned_ecef_orthonormal():
    R = frames.R_ecef_ned(0.3, -2.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-15)
    assert abs(np.linalg.det(R) - 1.0) < 1e-15


def test_radii_of_curvature_closed_form():
    m0, n0 = frames.radii_of_curvature(0.0)
    assert abs(n0 - WGS84_A_M) < ATOL_POS_M
    assert abs(m0 - WGS84_B_M**2 / WGS84_A_M) < ATOL_POS_M
    mp, np_ = frames.radii_of_curvature(np.pi / 2)
    assert abs(mp - np_) < ATOL_POS_M and abs(np_ - WGS84_A_M**2 / WGS84_B_M) < ATOL_POS_M


@pytest.mark.parametrize("lat_deg, expected", [
    (0.0, 9.7803253359),   # NIMA TR8350.2 Table 3.4: equatorial normal gravity
    (90.0, 9.8321849378),  # polar normal gravity
])
def test_normal_gravity_published(lat_deg, expected):
    assert abs(frames.normal_gravity(lat_deg * DEG, 0.0) - expected) < ATOL_GRAVITY_MPS2


def test_normal_gravity_height_10km():
    # free-air gradient is about -3.086e-6 s^-2: 10 km up loses about 0.0309 m/s^2
    dg = frames.normal_gravity(45.0 * DEG, 10000.0) - frames.normal_gravity(45.0 * DEG, 0.0)
    assert -0.0312 < dg < -0.0305


@pytest.mark.parametrize("lat_deg", [0.0, 30.0, 49.0, 89.9])
@pytest.mark.parametrize("h_m", [0.0, 10000.0])
def test_gravity_vector_matches_normal_gravity(lat_deg, h_m):
    """J2 gravitation + centrifugal (thesis eq. 2.28) points along the ellipsoid normal with Somigliana's magnitude."""
    p = frames.lla_to_ecef(lat_deg * DEG, 0.3, h_m)
    g_ned = frames.R_ned_ecef(lat_deg * DEG, 0.3) @ frames.gravity_ecef(p)
    assert abs(g_ned[2] - frames.normal_gravity(lat_deg * DEG, h_m)) < ATOL_J2_VS_SOMIGLIANA_MPS2
    assert np.hypot(g_ned[0], g_ned[1]) < ATOL_DEFLECTION_MPS2


def test_centrifugal_term():
    p = frames.lla_to_ecef(0.0, 0.0, 0.0)
    np.testing.assert_allclose(frames.centrifugal_ecef(p), [OMEGA_IE_RADPS**2 * WGS84_A_M, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(frames.centrifugal_ecef(frames.lla_to_ecef(np.pi / 2, 0.0, 0.0)), 0.0, atol=1e-15)


def test_gravity_gradient_against_finite_differences():
    p = frames.lla_to_ecef(0.8, 0.2, 100.0)
    G = frames.gravity_gradient_ecef(p)
    step_m = 1.0
    fd = np.column_stack([(frames.gravity_ecef(p + step_m * e) - frames.gravity_ecef(p - step_m * e)) / (2 * step_m)
                          for e in np.eye(3)])
    # J2 part of the gradient is neglected: agreement to 0.5 % of the largest element
    assert np.max(np.abs(G - fd)) < 5e-3 * np.max(np.abs(fd))
