"""WGS84 geodesy and Earth gravity.

All functions accept scalars or arrays; vector inputs are shape (3,) or (n, 3)
by row. Latitudes and longitudes are in radians unless the name says ``_deg``.
"""

from __future__ import annotations

import numpy as np

from .constants import (
    GAMMA_EQUATOR_MPS2,
    OMEGA_IE_ECEF,
    SOMIGLIANA_K,
    WGS84_A_M,
    WGS84_E2,
    WGS84_F,
    WGS84_GM_M3PS2,
    WGS84_J2,
    WGS84_M,
)


def radii_of_curvature(lat_rad):
    """Meridian radius M and prime-vertical radius N [m] at geodetic latitude (Groves eq. 2.105-2.106)."""
    s2 = np.sin(lat_rad) ** 2
    w = 1.0 - WGS84_E2 * s2
    n_m = WGS84_A_M / np.sqrt(w)
    m_m = WGS84_A_M * (1.0 - WGS84_E2) / w**1.5
    return m_m, n_m


def lla_to_ecef(lat_rad, lon_rad, h_m):
    """Geodetic latitude, longitude [rad], ellipsoidal height [m] -> ECEF position [m], shape (..., 3)."""
    lat = np.asarray(lat_rad, float)
    lon = np.asarray(lon_rad, float)
    h = np.asarray(h_m, float)
    if lat.ndim == lon.ndim == h.ndim == 0:
        return _lla_to_ecef_one(float(lat), float(lon), float(h))
    _, n_m = radii_of_curvature(lat)
    cl = np.cos(lat)
    x = (n_m + h) * cl * np.cos(lon)
    y = (n_m + h) * cl * np.sin(lon)
    z = (n_m * (1.0 - WGS84_E2) + h) * np.sin(lat)
    return np.stack([x, y, z], axis=-1)


def _lla_to_ecef_one(lat: float, lon: float, h: float) -> np.ndarray:
    """:func:`lla_to_ecef` of one point -> (3,): the same operations on scalars (no (1,)-array temporaries)."""
    sl = np.sin(lat)
    n_m = WGS84_A_M / np.sqrt(1.0 - WGS84_E2 * (sl * sl))
    cl = np.cos(lat)
    return np.array([(n_m + h) * cl * np.cos(lon), (n_m + h) * cl * np.sin(lon), (n_m * (1.0 - WGS84_E2) + h) * sl])


def ecef_to_lla(pos_ecef):
    """ECEF position [m], shape (..., 3) -> (lat_rad, lon_rad, h_m).

    Closed-form start (Bowring) refined by Newton-like fixed-point iterations; accurate
    to well below 1 µm for heights from -10 km to 1000 km, poles and equator included.
    """
    p = np.asarray(pos_ecef, float)
    x, y, z = p[..., 0], p[..., 1], p[..., 2]
    lon = np.arctan2(y, x)
    rho = np.hypot(x, y)
    b = WGS84_A_M * (1.0 - WGS84_F)
    ep2 = WGS84_E2 / (1.0 - WGS84_E2)
    # Bowring's initial parametric latitude
    beta = np.arctan2(z * WGS84_A_M, rho * b)
    lat = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, rho - WGS84_E2 * WGS84_A_M * np.cos(beta) ** 3)
    for _ in range(3):
        beta = np.arctan2((1.0 - WGS84_F) * np.sin(lat), np.cos(lat))
        lat = np.arctan2(z + ep2 * b * np.sin(beta) ** 3, rho - WGS84_E2 * WGS84_A_M * np.cos(beta) ** 3)
    _, n_m = radii_of_curvature(lat)
    cl, sl = np.cos(lat), np.sin(lat)
    # height formula valid at all latitudes (no division by cos(lat))
    h = rho * cl + z * sl - WGS84_A_M**2 / n_m
    return lat, lon, h


def R_ecef_ned(lat_rad, lon_rad):
    """Rotation taking NED coordinates to ECEF, shape (..., 3, 3) (Groves eq. 2.150)."""
    lat = np.asarray(lat_rad, float)
    lon = np.asarray(lon_rad, float)
    sl, cl = np.sin(lat), np.cos(lat)
    so, co = np.sin(lon), np.cos(lon)
    if lat.ndim == lon.ndim == 0:   # one point: the same products, without the 0-d assignments
        return np.array([[-sl * co, -so, -cl * co], [-sl * so, co, -cl * so], [cl, 0.0, -sl]])
    r = np.empty(lat.shape + (3, 3))
    r[..., 0, 0] = -sl * co
    r[..., 0, 1] = -so
    r[..., 0, 2] = -cl * co
    r[..., 1, 0] = -sl * so
    r[..., 1, 1] = co
    r[..., 1, 2] = -cl * so
    r[..., 2, 0] = cl
    r[..., 2, 1] = 0.0
    r[..., 2, 2] = -sl
    return r


def R_ned_ecef(lat_rad, lon_rad):
    """Rotation taking ECEF coordinates to NED, shape (..., 3, 3)."""
    return np.swapaxes(R_ecef_ned(lat_rad, lon_rad), -1, -2)


#: Fixed permutation NED <-> ENU (its own inverse)
R_ENU_NED = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def ecef_to_ned(pos_ecef, ref_lla):
    """ECEF positions (n, 3) -> NED coordinates [m] about the reference (lat_rad, lon_rad, h_m)."""
    ref = lla_to_ecef(*ref_lla)
    d = np.asarray(pos_ecef, float) - ref
    return d @ R_ecef_ned(ref_lla[0], ref_lla[1])


def ned_to_ecef(pos_ned, ref_lla):
    """NED coordinates [m] about the reference (lat_rad, lon_rad, h_m) -> ECEF (n, 3)."""
    ref = lla_to_ecef(*ref_lla)
    return ref + np.asarray(pos_ned, float) @ R_ned_ecef(ref_lla[0], ref_lla[1])


def ecef_to_enu(pos_ecef, ref_lla):
    """ECEF positions (n, 3) -> ENU coordinates [m] about the reference."""
    return ecef_to_ned(pos_ecef, ref_lla) @ R_ENU_NED.T


def enu_to_ecef(pos_enu, ref_lla):
    """ENU coordinates [m] about the reference -> ECEF (n, 3)."""
    return ned_to_ecef(np.asarray(pos_enu, float) @ R_ENU_NED.T, ref_lla)


def lla_to_ned(lat_rad, lon_rad, h_m, ref_lla):
    """Geodetic positions -> NED [m] about the reference, shape (n, 3)."""
    return ecef_to_ned(lla_to_ecef(lat_rad, lon_rad, h_m), ref_lla)


def normal_gravity(lat_rad, h_m):
    """Magnitude of WGS84 normal gravity [m/s^2] at geodetic latitude and ellipsoidal height.

    Somigliana's closed formula on the ellipsoid (NIMA TR8350.2 eq. 4-1) with the
    second-order height correction (TR8350.2 eq. 4-3). Includes the centrifugal part.
    """
    s2 = np.sin(lat_rad) ** 2
    g0 = GAMMA_EQUATOR_MPS2 * (1.0 + SOMIGLIANA_K * s2) / np.sqrt(1.0 - WGS84_E2 * s2)
    h = np.asarray(h_m, float)
    return g0 * (1.0 - 2.0 / WGS84_A_M * (1.0 + WGS84_F + WGS84_M - 2.0 * WGS84_F * s2) * h
                 + 3.0 / WGS84_A_M**2 * h**2)


def gravitation_ecef(pos_ecef):
    """Gravitational acceleration (mass attraction only) in ECEF [m/s^2], J2 model (Groves eq. 2.142)."""
    r = np.asarray(pos_ecef, float)
    rn2 = np.sum(r * r, axis=-1, keepdims=True)
    rn = np.sqrt(rn2)
    z2 = (r[..., 2:3] ** 2) / rn2
    k = 1.5 * WGS84_J2 * WGS84_A_M**2 / rn2
    fac = np.concatenate([1.0 + k * (1.0 - 5.0 * z2), 1.0 + k * (1.0 - 5.0 * z2), 1.0 + k * (3.0 - 5.0 * z2)], axis=-1)
    return -WGS84_GM_M3PS2 / (rn2 * rn) * r * fac


def centrifugal_ecef(pos_ecef):
    """Centrifugal acceleration -ω_ie × (ω_ie × r) in ECEF [m/s^2] (thesis eq. 2.28, right-hand side)."""
    r = np.asarray(pos_ecef, float)
    w2 = OMEGA_IE_ECEF[2] ** 2
    out = np.zeros_like(r)
    out[..., 0] = w2 * r[..., 0]
    out[..., 1] = w2 * r[..., 1]
    return out


def gravity_ecef(pos_ecef):
    """Gravity (gravitation + centrifugal) in ECEF [m/s^2], thesis eq. 2.28; shape like ``pos_ecef``."""
    return gravitation_ecef(pos_ecef) + centrifugal_ecef(pos_ecef)


def gravity_gradient_ecef(pos_ecef):
    """Jacobian ∂g^e/∂r^e [1/s^2], shape (3, 3): central gravity gradient plus the centrifugal part.

    Uses the spherical approximation of the gravitation gradient (Groves eq. 14.18 in ECEF form);
    the J2 part of the gradient is below 0.2 % and is neglected, as in the thesis's N matrix.
    """
    r = np.asarray(pos_ecef, float)
    rn = np.linalg.norm(r)
    u = r / rn
    grad = -WGS84_GM_M3PS2 / rn**3 * (np.eye(3) - 3.0 * np.outer(u, u))
    w2 = OMEGA_IE_ECEF[2] ** 2
    return grad + np.diag([w2, w2, 0.0])
