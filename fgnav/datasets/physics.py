"""Per-axis physics of the gyro against the GNSS track: catches an accelerometer column in a gyro's place.

Two swapped columns of different sensors pass every single-stream unit check on some mountings (a level IMU:
both x columns are near zero at rest, the specific force still has gravity's magnitude, the z gyro still turns
with the course). In motion the swap is plain: the gyro column then follows the vehicle's acceleration. Over the
GNSS intervals with speed, each gyro axis's interval mean ``g_k`` [rad/s] is fitted two ways (least squares):

- acceleration: ``g_k ≈ c0 + c1 a_long + c2 a_lat`` with ``a_long = dv/dt`` and ``a_lat = v dχ/dt`` from the GNSS
  velocity (the specific force a horizontal accelerometer axis measures, gravity in the constant);
- rotation: ``g_k ≈ c0 + c3 dχ/dt`` (what a gyro axis measures, the mounting in ``c3``, |c3| ≤ about 1).

A column explained by acceleration (R² ≥ :data:`ACC_FIT_R2_MIN`, far better than by rotation) with a gain
``hypot(c1, c2)`` near 1 (m/s² read as rad/s) holds an accelerometer axis: an error naming the column. A real yaw
gyro fits the acceleration model only with gain ≈ 1/v ≈ 0.1 and fits rotation better; a lateral accelerometer
axis (v dχ/dt) also fits rotation, but with |c3| ≈ v, far above any gyro's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import schema as S
from ..types import Dataset

#: GNSS intervals used: speed above this (course defined) [m/s]
MIN_SPEED_MPS = 3.0
#: at least this many moving intervals with at least this spread of longitudinal acceleration [m/s²]
MIN_INTERVALS = 30
MIN_ACC_STD_MPS2 = 0.2
#: the acceleration model explains the column this well, and better than rotation by this margin
ACC_FIT_R2_MIN = 0.7
ACC_FIT_R2_MARGIN = 0.2
#: gain (m/s² per "rad/s") of an accelerometer axis seen through a gyro column
ACC_GAIN_RANGE = (0.5, 1.5)
#: no gyro axis turns faster than this times the course rate (a mounting or scale error stays near or below 1)
ROT_GAIN_MAX = 2.5


def _r2_fit(y: np.ndarray, X: np.ndarray) -> tuple[float, np.ndarray]:
    A = np.column_stack([np.ones(y.size), X])
    c, *_ = np.linalg.lstsq(A, y, rcond=None)
    ss = float(np.sum((y - y.mean()) ** 2))
    return (1.0 - float(np.sum((y - A @ c) ** 2)) / ss if ss > 0 else 0.0), c


def _interval_means(t_s: np.ndarray, x: np.ndarray, edges_s: np.ndarray) -> np.ndarray:
    """Mean of ``x`` over the rows in each (edges[i-1], edges[i]] (NaN where none)."""
    c = np.concatenate([[0.0], np.cumsum(x)])
    k = np.searchsorted(t_s, edges_s, side="right")
    n = np.diff(k)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, np.diff(c[k]) / np.maximum(n, 1), np.nan)


@dataclass(frozen=True)
class AxisFit:
    """The two fits of one gyro column (module docstring): R² and gain of each."""

    column: str
    r2_acc: float
    gain_acc: float   # hypot(c1, c2) [(m/s²) per (rad/s)]
    r2_rot: float
    gain_rot: float   # c3 [(rad/s) per (rad/s)]

    def holds_acceleration(self) -> bool:
        """An accelerometer axis: acceleration explains it with gain ≈ 1, and rotation explains it worse or only
        with a gain no gyro has (|c3| > :data:`ROT_GAIN_MAX`, i.e. the speed times the course rate)."""
        return (self.r2_acc >= ACC_FIT_R2_MIN and ACC_GAIN_RANGE[0] <= self.gain_acc <= ACC_GAIN_RANGE[1]
                and (self.r2_acc >= self.r2_rot + ACC_FIT_R2_MARGIN or abs(self.gain_rot) > ROT_GAIN_MAX))


def gyro_axis_fits(data: Dataset) -> list[AxisFit]:
    """The fits per gyro axis (empty without GNSS velocity or enough motion)."""
    g = data.gnss
    if not all(c in g.columns for c in S.VEL[:2]) or len(g) < MIN_INTERVALS + 1 or len(data.imu) < 2:
        return []
    t = g[S.T].to_numpy(float)
    vn, ve = g[S.VEL[0]].to_numpy(float), g[S.VEL[1]].to_numpy(float)
    v = np.hypot(vn, ve)
    chi = np.unwrap(np.arctan2(ve, vn))
    dt = np.diff(t)
    ok = (v[1:] > MIN_SPEED_MPS) & (v[:-1] > MIN_SPEED_MPS) & (dt > 0) & (dt < 5.0)
    if ok.sum() < MIN_INTERVALS:
        return []
    a_long = np.diff(v)[ok] / dt[ok]
    chi_dot = np.diff(chi)[ok] / dt[ok]
    a_lat = 0.5 * (v[1:] + v[:-1])[ok] * chi_dot
    if np.std(a_long) < MIN_ACC_STD_MPS2:
        return []
    t_i = data.imu[S.T].to_numpy(float)
    out = []
    for col in S.GYRO:
        gk = _interval_means(t_i, data.imu[col].to_numpy(float), t)[ok]
        use = np.isfinite(gk) & np.isfinite(a_long) & np.isfinite(a_lat)
        if use.sum() < MIN_INTERVALS:
            continue
        r2_acc, c = _r2_fit(gk[use], np.column_stack([a_long[use], a_lat[use]]))
        r2_rot, c_rot = _r2_fit(gk[use], chi_dot[use, None])
        out.append(AxisFit(col, r2_acc, float(np.hypot(c[1], c[2])), r2_rot, float(c_rot[1])))
    return out


def check_gyro_axes(data: Dataset, source: str = "") -> None:
    """:class:`fgnav.schema.InputError` if a gyro column follows the GNSS acceleration (module docstring)."""
    for f in gyro_axis_fits(data):
        if f.holds_acceleration():
            raise S.InputError(f"the gyro axis follows the GNSS-derived acceleration (R² {f.r2_acc:.2f}, gain "
                               f"{f.gain_acc:.2f} (m/s²)/(rad/s); as a rotation rate R² {f.r2_rot:.2f}, gain "
                               f"{f.gain_rot:.2f}): an accelerometer column in the gyro's place (columns swapped?)",
                               source or f"{data.name} IMU", f.column)
