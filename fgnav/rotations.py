"""Rotations: skew matrices, SO(3) exp/log, quaternions (scalar first), Euler angles.

Quaternions are ``[w, x, y, z]`` with ``w >= 0`` not enforced. ``quat_to_R(q)`` gives the
rotation matrix ``R_a_b`` when ``q`` is ``q_a_b``. Euler angles are the z-y-x sequence of
``R_ned_b`` (see :mod:`fgnav` conventions): roll φ, pitch θ, heading ψ in radians.
Vectorised forms take (n, 3) / (n, 4) arrays by row.
"""

from __future__ import annotations

import numpy as np


def skew(v):
    """Skew-symmetric matrix [v×], shape (..., 3, 3), so that skew(a) @ b = a × b."""
    v = np.asarray(v, float)
    s = np.zeros(v.shape[:-1] + (3, 3))
    s[..., 0, 1] = -v[..., 2]
    s[..., 0, 2] = v[..., 1]
    s[..., 1, 0] = v[..., 2]
    s[..., 1, 2] = -v[..., 0]
    s[..., 2, 0] = -v[..., 1]
    s[..., 2, 1] = v[..., 0]
    return s


def cross3(a, b) -> np.ndarray:
    """a × b of two (3,) vectors: the products and differences of ``np.cross``, in its order, without its
    per-call overhead (~25 µs)."""
    a0, a1, a2 = np.asarray(a, float).tolist()
    b0, b1, b2 = np.asarray(b, float).tolist()
    return np.array([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0])


def exp_so3(phi):
    """Rotation matrix of the rotation vector ``phi`` [rad] (Rodrigues), shape (..., 3, 3)."""
    phi = np.asarray(phi, float)
    if phi.shape == (3,):
        return _exp_so3_one(phi)
    th2 = np.sum(phi * phi, axis=-1)[..., None, None]
    th = np.sqrt(th2)
    small = th2 < 1e-12
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = skew(phi)
    return np.eye(3) + a * k + b * (k @ k)


def _exp_so3_one(phi: np.ndarray) -> np.ndarray:
    """:func:`exp_so3` of one rotation vector (3,) -> (3, 3): the same operations on scalars (no masks)."""
    th2 = np.sum(phi * phi)
    if th2 < 1e-12:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = np.sqrt(th2)
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / (th * th)
    k = skew(phi)
    return np.eye(3) + a * k + b * (k @ k)


def log_so3(R):
    """Rotation vector [rad] of a rotation matrix, shape (..., 3); valid for angles < π."""
    R = np.asarray(R, float)
    tr = np.trace(R, axis1=-2, axis2=-1)
    c = np.clip((tr - 1.0) / 2.0, -1.0, 1.0)
    th = np.arccos(c)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    s = np.sin(th)
    small = np.abs(s) < 1e-9
    fac = np.where(small, 0.5 + th**2 / 12.0, th / (2.0 * np.where(small, 1.0, s)))
    return fac[..., None] * w


def quat_mul(p, q):
    """Hamilton product p ⊗ q of scalar-first quaternions, shape (..., 4)."""
    p = np.asarray(p, float)
    q = np.asarray(q, float)
    if p.shape == q.shape == (4,):     # one product: the same operations on Python floats
        return np.array(_hamilton(*p.tolist(), *q.tolist()))
    return np.stack(_hamilton(p[..., 0], p[..., 1], p[..., 2], p[..., 3], q[..., 0], q[..., 1], q[..., 2], q[..., 3]),
                    axis=-1)


def _hamilton(pw, px, py, pz, qw, qx, qy, qz) -> list:
    """The four components (w, x, y, z) of p ⊗ q from the components of p and q (scalars or arrays)."""
    return [
        pw * qw - px * qx - py * qy - pz * qz,
        pw * qx + px * qw + py * qz - pz * qy,
        pw * qy - px * qz + py * qw + pz * qx,
        pw * qz + px * qy - py * qx + pz * qw,
    ]


def quat_conj(q):
    """Conjugate (inverse for unit quaternions), shape (..., 4)."""
    q = np.asarray(q, float)
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def quat_from_rotvec(phi):
    """Unit quaternion of the rotation vector ``phi`` [rad], exact sin/cos form (thesis mechanization step 3)."""
    phi = np.asarray(phi, float)
    if phi.shape == (3,):            # one rotation vector: the same operations on scalars (no masks)
        th = np.linalg.norm(phi, axis=-1)
        half = 0.5 * th
        k = 0.5 - th * th / 48.0 if th < 1e-8 else np.sin(half) / th
        return np.concatenate([[np.cos(half)], k * phi])
    th = np.linalg.norm(phi, axis=-1)[..., None]
    half = 0.5 * th
    small = th < 1e-8
    k = np.where(small, 0.5 - th**2 / 48.0, np.sin(half) / np.where(small, 1.0, th))
    return np.concatenate([np.cos(half), k * phi], axis=-1)


def quat_to_R(q):
    """Rotation matrix of a unit quaternion ``q_a_b`` -> ``R_a_b``, shape (..., 3, 3)."""
    q = np.asarray(q, float)
    if q.shape == (4,):              # one quaternion: the same operations on Python floats
        w, x, y, z = q.tolist()
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def R_to_quat(R):
    """Unit quaternion (scalar first, w >= 0) of a rotation matrix, shape (..., 4) (Shepperd's method)."""
    R = np.asarray(R, float)
    flat = R.reshape(-1, 3, 3)
    out = np.empty((flat.shape[0], 4))
    tr = np.trace(flat, axis1=1, axis2=2)
    diag = np.stack([flat[:, 0, 0], flat[:, 1, 1], flat[:, 2, 2]], axis=1)
    choice = np.argmax(np.concatenate([tr[:, None], diag], axis=1), axis=1)
    m = flat
    d21, d02, d10 = m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1]
    s01, s02, s12 = m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1]
    # the four branches of Shepperd's method, each on the rows whose largest of (tr, R00, R11, R22) picks it
    for c, arg in enumerate((1.0 + tr, 1.0 + diag[:, 0] - diag[:, 1] - diag[:, 2],
                             1.0 - diag[:, 0] + diag[:, 1] - diag[:, 2], 1.0 - diag[:, 0] - diag[:, 1] + diag[:, 2])):
        k = choice == c
        if not k.any():
            continue
        s = 2.0 * np.sqrt(np.maximum(arg[k], 1e-300))
        big = 0.25 * s
        rows = {0: (big, d21[k] / s, d02[k] / s, d10[k] / s),
                1: (d21[k] / s, big, s01[k] / s, s02[k] / s),
                2: (d02[k] / s, s01[k] / s, big, s12[k] / s),
                3: (d10[k] / s, s02[k] / s, s12[k] / s, big)}[c]
        out[k] = np.stack(rows, axis=1)
    out *= np.where(out[:, :1] < 0, -1.0, 1.0)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    return out.reshape(R.shape[:-2] + (4,))


def euler_to_R(roll_rad, pitch_rad, heading_rad):
    """``R_ned_b`` from z-y-x Euler angles [rad] (Groves eq. 2.22), shape (..., 3, 3)."""
    r = np.asarray(roll_rad, float)
    p = np.asarray(pitch_rad, float)
    y = np.asarray(heading_rad, float)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty(r.shape + (3, 3))
    R[..., 0, 0] = cp * cy
    R[..., 0, 1] = -cr * sy + sr * sp * cy
    R[..., 0, 2] = sr * sy + cr * sp * cy
    R[..., 1, 0] = cp * sy
    R[..., 1, 1] = cr * cy + sr * sp * sy
    R[..., 1, 2] = -sr * cy + cr * sp * sy
    R[..., 2, 0] = -sp
    R[..., 2, 1] = sr * cp
    R[..., 2, 2] = cr * cp
    return R


def R_to_euler(R_ned_b):
    """(roll, pitch, heading) [rad] from ``R_ned_b``, shape (..., 3); heading in (-π, π]."""
    R = np.asarray(R_ned_b, float)
    roll = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    pitch = -np.arcsin(np.clip(R[..., 2, 0], -1.0, 1.0))
    heading = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    return np.stack([roll, pitch, heading], axis=-1)


def wrap_pi(angle_rad):
    """Wrap angles to (-π, π]."""
    a = np.asarray(angle_rad, float)
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def wrap_180(angle_deg):
    """Wrap angles to (-180, 180] deg."""
    a = np.asarray(angle_deg, float)
    return 180.0 - np.mod(180.0 - a, 360.0)
