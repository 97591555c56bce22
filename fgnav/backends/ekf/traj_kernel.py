"""The numba kernel of the EKF's output conversion (:func:`fgnav.backends.ekf.output.traj_into`): ECEF states and
covariance blocks to solution columns, one row at a time (no (n, 3, 3) temporaries).

Per row: ECEF position → geodetic latitude, longitude, height (:func:`fgnav.frames.ecef_to_lla`: Bowring start and
three fixed-point iterations); the NED velocity (up positive); roll, pitch, heading of R_ned_b = R_ned_ecef R_e_b
(:func:`fgnav.rotations.R_to_euler`); the position / velocity sigmas = √diag(R_n_e P R_e_n); the attitude sigmas =
√diag(J P Jᵀ) with J = M(φ, θ) R_b_n R_n_e the Euler-angle Jacobian for a left NED attitude perturbation, M's rows
(1, sφ tθ, cφ tθ), (0, cφ, −sφ), (0, sφ/cθ, cφ/cθ). The same formulas as the numpy functions named, in the same
order of operations (the results differ from theirs by rounding: the trigonometric functions' last bits, the
products without BLAS).

Cache rule: numba's on-disk cache (``cache=True``) of :func:`convert_rows` is keyed on THIS file only; the one
compiled function of another module it calls, :func:`fgnav.ins.mechanization.quat_to_R_nb` (the quaternion's
rotation matrix, shared with the propagation kernel), falls under the rule of :mod:`fgnav.backends.ekf.kernel`:
a change to it must come with a change to this file (or a cleared ``__pycache__``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ...constants import DEG, WGS84_A_M, WGS84_E2, WGS84_F
from ...ins.mechanization import quat_to_R_nb
from ...util import numba_cached

#: rows of :func:`convert_rows`' output, in the order of :data:`fgnav.backends.ekf.output._TRAJ_COLUMNS`:
#: t, lat, lon, h, vel n/e/up, roll, pitch, heading, sigma pos n/e/d, sigma vel n/e/d, sigma roll/pitch/heading
N_OUT = 19


@njit(cache=True, inline="always")
def _lla(x, y, z):
    """(lat [rad], lon [rad], h [m]) of the ECEF point (x, y, z) [m] (:func:`fgnav.frames.ecef_to_lla`)."""
    lon = math.atan2(y, x)
    rho = math.hypot(x, y)
    b = WGS84_A_M * (1.0 - WGS84_F)
    ep2 = WGS84_E2 / (1.0 - WGS84_E2)
    beta = math.atan2(z * WGS84_A_M, rho * b)
    lat = math.atan2(z + ep2 * b * math.sin(beta) ** 3, rho - WGS84_E2 * WGS84_A_M * math.cos(beta) ** 3)
    for _ in range(3):
        beta = math.atan2((1.0 - WGS84_F) * math.sin(lat), math.cos(lat))
        lat = math.atan2(z + ep2 * b * math.sin(beta) ** 3, rho - WGS84_E2 * WGS84_A_M * math.cos(beta) ** 3)
    s2 = math.sin(lat) ** 2
    n_m = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s2)
    h = rho * math.cos(lat) + z * math.sin(lat) - WGS84_A_M**2 / n_m
    return lat, lon, h


@njit(cache=True, inline="always")
def _sandwich_diag(A, P, d):
    """d (3,) ← diag(A P Aᵀ) for A, P (3, 3), as (A P) Aᵀ."""
    for i in range(3):
        s = 0.0
        for k in range(3):
            ap = A[i, 0] * P[0, k] + A[i, 1] * P[1, k] + A[i, 2] * P[2, k]
            s += ap * A[i, k]
        d[i] = s


@njit(cache=True)
def convert_rows(t, r, v, q, Pb, idx, out):
    """Solution columns of the rows ``idx`` (m,) int of the state arrays: t (N,) [s], r (N, 3) ECEF [m],
    v (N, 3) ECEF [m/s], q (N, 4) q_e_b, Pb (N, 3, 3, 3) pos/vel/att covariance blocks (ECEF, [m²], [(m/s)²],
    [rad²]; float32 or float64), into ``out`` (N_OUT, m): rows as :data:`N_OUT` (angles and their sigmas [deg],
    heading in [0, 360))."""
    Rne = np.empty((3, 3))     # R_n_e
    Reb = np.empty((3, 3))
    Rnb = np.empty((3, 3))
    J = np.empty((3, 3))
    M = np.zeros((3, 3))
    P = np.empty((3, 3))
    d = np.empty(3)
    M[0, 0] = 1.0
    for o in range(idx.size):
        j = idx[o]
        lat, lon, h = _lla(r[j, 0], r[j, 1], r[j, 2])
        sl, cl, so, co = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        Rne[0, 0], Rne[0, 1], Rne[0, 2] = -sl * co, -sl * so, cl
        Rne[1, 0], Rne[1, 1], Rne[1, 2] = -so, co, 0.0
        Rne[2, 0], Rne[2, 1], Rne[2, 2] = -cl * co, -cl * so, -sl
        out[0, o], out[1, o], out[2, o], out[3, o] = t[j], lat / DEG, lon / DEG, h
        for i in range(3):
            vn = Rne[i, 0] * v[j, 0] + Rne[i, 1] * v[j, 1] + Rne[i, 2] * v[j, 2]
            out[4 + i, o] = -vn if i == 2 else vn
        quat_to_R_nb(q[j], Reb)
        for i in range(3):
            for k in range(3):
                Rnb[i, k] = Rne[i, 0] * Reb[0, k] + Rne[i, 1] * Reb[1, k] + Rne[i, 2] * Reb[2, k]
        roll = math.atan2(Rnb[2, 1], Rnb[2, 2])
        pitch = -math.asin(min(max(Rnb[2, 0], -1.0), 1.0))
        heading = math.atan2(Rnb[1, 0], Rnb[0, 0])
        out[7, o], out[8, o], out[9, o] = roll / DEG, pitch / DEG, np.mod(heading / DEG, 360.0)
        for b in range(2):
            for i in range(3):
                for k in range(3):
                    P[i, k] = Pb[j, b, i, k]
            _sandwich_diag(Rne, P, d)
            for i in range(3):
                out[10 + 3 * b + i, o] = math.sqrt(max(d[i], 0.0))
        # J = M(φ, θ) R_b_n R_n_e (output._euler_jacobian), M's first row (1, sφ tθ, cφ tθ)
        sr, cr, tp, cp = math.sin(roll), math.cos(roll), math.tan(pitch), math.cos(pitch)
        M[0, 1], M[0, 2] = sr * tp, cr * tp
        M[1, 1], M[1, 2] = cr, -sr
        M[2, 1], M[2, 2] = sr / cp, cr / cp
        for i in range(3):          # J ← M R_b_n (R_b_n = R_n_bᵀ)
            for k in range(3):
                J[i, k] = M[i, 0] * Rnb[k, 0] + M[i, 1] * Rnb[k, 1] + M[i, 2] * Rnb[k, 2]
        for i in range(3):          # J ← J R_n_e (row by row, through P as scratch)
            for k in range(3):
                P[i, k] = J[i, 0] * Rne[0, k] + J[i, 1] * Rne[1, k] + J[i, 2] * Rne[2, k]
        for i in range(3):
            for k in range(3):
                J[i, k] = P[i, k]
                P[i, k] = Pb[j, 2, i, k]
        _sandwich_diag(J, P, d)
        for i in range(3):
            out[16 + i, o] = math.sqrt(max(d[i], 0.0)) / DEG


def convert_cached() -> bool:
    """True when :func:`convert_rows` needs no compiling (as :func:`fgnav.backends.ekf.kernel.kernel_cached`)."""
    return numba_cached(convert_rows)


__all__ = ["N_OUT", "convert_rows", "convert_cached"]
