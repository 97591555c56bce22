"""Unit and plausibility checks of the input streams: data in the wrong units or the wrong columns must never pass
as valid numbers.

The schema validators (:func:`fgnav.schema.validate_imu`, ``validate_gnss``, ``validate_truth``) call the
single-stream checks (defined in :mod:`fgnav.schema`, re-exported here) after their own checks (columns, numbers,
time order); :func:`check_imu_gnss` cross-checks the two streams of one dataset. Each check either passes, repairs with an
:class:`~fgnav.schema.InputWarning` (only where the repair is exact and the evidence unambiguous), or raises an
:class:`~fgnav.schema.InputError` naming the file, the column and, where one row is at fault, the row.

IMU (mean rates, body frame; needs :data:`MIN_ROWS_STATS` rows for the statistics)
    * Specific force: on or near the Earth's surface a vehicle's specific force magnitude has a median within a
      few per cent of g (accelerations are brief and small against 9.8 m/s²; the drives here give 9.83-9.98).
      Median ``|f|`` in [:data:`ACC_MEDIAN_G_MIN`, :data:`ACC_MEDIAN_G_MAX`] (≈ 1) with gravity's signature (the
      mean vector's norm at least :data:`ACC_GRAVITY_MEAN_FRACTION_MIN` × the median) means the file holds g: REPAIRED
      by × 9.80665 m/s²/g (the definition of the unit) with a warning. Median outside
      [:data:`ACC_MEDIAN_MIN_MPS2`, :data:`ACC_MEDIAN_MAX_MPS2`] otherwise is an error (zeros: gravity removed or no
      sensor; ≈ 980/1000: cm/s² or mg; ≈ 32: ft/s²; any other: a wrong column).
    * Angular rate: a ground vehicle's 99th percentile ``|ω|`` is below 1 rad/s (0.33-0.65 rad/s on the drives
      here); the same data in deg/s read as rad/s give 19-38. 99th percentile above :data:`GYRO_P99_MAX_RADPS` or
      median above :data:`GYRO_MEDIAN_MAX_RADPS` is an error (deg/s given as rad/s, or an accelerometer column):
      not repaired, because the same signature also fits swapped columns.
    * Full scale: any row with ``|ω|`` > :data:`GYRO_FULL_SCALE_MAX_RADPS` or ``|f|`` >
      :data:`ACC_FULL_SCALE_MAX_MPS2` exceeds every navigation sensor's range: an error naming that row.
Every stream
    * Time stamps beyond ±:data:`TIME_MAX_S` (week and seconds of week swapped, nanoseconds): an error.
GNSS fixes and truth
    * Every position inside ±π/2 deg latitude and ±π deg longitude of 0°N 0°E (open ocean in the Gulf of Guinea):
      radians given as degrees, an error.
    * Longitude in (180, 360] deg (east-positive 0-360 convention): REPAIRED to (-180, 180] with a warning;
      beyond ±360 an error naming the row.
    * Height outside [:data:`HEIGHT_MIN_M`, :data:`HEIGHT_MAX_M`] (ECEF coordinates or a shifted column): an error
      naming the row. Speed above :data:`SPEED_MAX_MPS`: an error naming the row.
IMU against GNSS (:func:`check_imu_gnss`)
    * The GNSS fixes must overlap the IMU time span (else: different clocks), an error.
    * The gyro's rotation about the local vertical (gravity direction from the mean specific force), integrated
      between GNSS epochs, against the change of the GNSS course over ground while moving: the least-squares ratio
      is 1 for rad/s, ≈ 57.3 for deg/s given as rad/s, negative for a sign (handedness) error. Outside
      [:data:`COURSE_RATIO_MIN`, :data:`COURSE_RATIO_MAX`] (widened by the course noise's standard error,
      :meth:`CourseCheck.accepted`) is an error; the check needs at least
      :data:`COURSE_MIN_TURN_RAD` of total turning.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .. import schema as S
from ..constants import WGS84_A_M
from ..schema import InputError, InputWarning
from ..schema import (  # the single-stream checks live beside the validators that run them (no import cycle)
    MIN_ROWS_STATS, ACC_MEDIAN_MIN_MPS2, ACC_MEDIAN_MAX_MPS2, ACC_MEDIAN_G_MIN,
    ACC_MEDIAN_G_MAX, ACC_GRAVITY_MEAN_FRACTION_MIN, GYRO_MEDIAN_MAX_RADPS, GYRO_P99_MAX_RADPS,
    GYRO_FULL_SCALE_MAX_RADPS, ACC_FULL_SCALE_MAX_MPS2, HEIGHT_MIN_M, HEIGHT_MAX_M,
    TIME_MAX_S, SPEED_MAX_MPS, check_time_range, check_imu_units,
    check_imu_rates, check_positions,
)

#: course check: GNSS speed above which the course is used [m/s], total turning needed [rad], accepted ratio
COURSE_MIN_SPEED_MPS = 5.0
COURSE_MIN_TURN_RAD = np.pi
COURSE_RATIO_MIN = 0.8
COURSE_RATIO_MAX = 1.25
#: the accepted slope (course change per gyro rotation) range is widened by this many standard errors of the
#: slope, never beyond [COURSE_SLOPE_FLOOR, COURSE_SLOPE_CEIL]: a slope of 1/57 (gyro in deg/s read as rad/s)
#: or 57 (rad/s read as deg/s) or below 0 (sign error) is always caught
COURSE_SE_K = 3.0
COURSE_SLOPE_FLOOR = 0.1
COURSE_SLOPE_CEIL = 10.0
#: GNSS intervals longer than this multiple of the median are skipped by the course check
COURSE_MAX_GAP_FACTOR = 2.5
#: a course differenced from positions is used only where the displacement exceeds this many sigmas of its noise
COURSE_MIN_DISP_SIGMAS = 3.0
#: a check whose slope (course change per gyro rotation, 1 when right) lies within this many standard errors of 0
#: is inconclusive (None): not even its sign is known (a walker's few jumped fixes: slope −33 ± 88)
COURSE_SIGN_SIGMAS = 3.0
#: fewer GNSS intervals than this above the speed floor: inconclusive (a walker whose only "fast" intervals are a
#: multi-epoch jump of its fixes: 4 intervals, 495° of course change, a slope of −123 that looked significant)
COURSE_MIN_INTERVALS = 20

_DEG_PER_RAD = 180.0 / np.pi


@dataclass(frozen=True)
class CourseCheck:
    """Result of the gyro-vs-GNSS-course comparison.

    ratio : least-squares ratio (gyro rotation about the vertical) / (GNSS course change); 1 for rad/s
    total_turn_rad : total absolute course change used [rad]
    n_intervals : GNSS intervals used
    inverse_se : standard error of 1 / ratio (the slope of the course change on the gyro rotation) from the
        residual scatter of the course changes (noisy fixes: a course differenced from positions)
    """
    ratio: float
    total_turn_rad: float
    n_intervals: int
    inverse_se: float = 0.0

    def accepted(self) -> bool:
        """Ratio inside [COURSE_RATIO_MIN, COURSE_RATIO_MAX], widened for the course noise: the slope 1 / ratio
        may lie up to COURSE_SE_K standard errors outside [1 / MAX, 1 / MIN], but never beyond
        [COURSE_SLOPE_FLOOR, COURSE_SLOPE_CEIL], so a negative slope (sign error), 1/57 (deg/s read as rad/s) and
        57 (rad/s read as deg/s) stay outside."""
        widen = COURSE_SE_K * self.inverse_se
        slope = 1.0 / self.ratio if self.ratio != 0 else np.inf
        lo = max(1.0 / COURSE_RATIO_MAX - widen, COURSE_SLOPE_FLOOR)
        hi = min(1.0 / COURSE_RATIO_MIN + widen, COURSE_SLOPE_CEIL)
        return lo <= slope <= hi


def _moving_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving mean over ``n`` rows of an (m, k) array (shorter windows at the ends)."""
    if n <= 1:
        return x
    c = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    m = x.shape[0]
    lo = np.clip(np.arange(m) - n // 2, 0, m)
    hi = np.clip(np.arange(m) + n - n // 2, 0, m)
    return (c[hi] - c[lo]) / (hi - lo)[:, None]


def _gnss_course(gnss: pd.DataFrame) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """GNSS times [s], horizontal speed [m/s], course over ground [rad] (from velocity, else positions) and
    whether each course is defined: from positions, the displacement between the two fixes must exceed
    :data:`COURSE_MIN_DISP_SIGMAS` × its own noise √(σ_a² + σ_b²) (σ: the fixes' reported horizontal sigma per
    axis, when given); the course of a walker's 8-m phone fixes is noise."""
    t = gnss[S.T].to_numpy(float)
    if all(c in gnss.columns for c in S.VEL[:2]) and np.isfinite(gnss[S.VEL[:2]].to_numpy(float)).mean() > 0.5:
        vn = gnss[S.VEL[0]].to_numpy(float)
        ve = gnss[S.VEL[1]].to_numpy(float)
        return t, np.hypot(vn, ve), np.arctan2(ve, vn), np.ones(t.size, bool)
    # spherical approximation: enough for the course (direction), not for distances
    lat = np.radians(gnss[S.LAT].to_numpy(float))
    lon = np.radians(gnss[S.LON].to_numpy(float))
    dt = np.diff(t)
    dn = np.diff(lat) * WGS84_A_M
    de = np.diff(np.unwrap(lon)) * WGS84_A_M * np.cos(0.5 * (lat[1:] + lat[:-1]))
    defined = np.ones(dt.size, bool)
    if all(c in gnss.columns for c in S.POS_SIGMA[:2]):
        var_h = np.mean(gnss[S.POS_SIGMA[:2]].to_numpy(float) ** 2, axis=1)
        noise = np.sqrt(var_h[1:] + var_h[:-1])
        defined = ~(np.hypot(dn, de) <= COURSE_MIN_DISP_SIGMAS * noise)     # NaN sigmas: defined
    return 0.5 * (t[1:] + t[:-1]), np.hypot(dn, de) / dt, np.arctan2(de, dn), defined


def gyro_course_ratio(imu: pd.DataFrame, gnss: pd.DataFrame) -> CourseCheck | None:
    """Compare the gyro's rotation about the local vertical with the GNSS course change between fixes.

    The down direction in the body frame is minus the specific force averaged over 1 s; the vertical rate
    ``ω · d_b`` (positive = clockwise seen from above, as the course) is integrated between consecutive GNSS epochs
    where the speed exceeds :data:`COURSE_MIN_SPEED_MPS`. The ratio is ``Σ Δψ_gyro² / Σ Δψ_gyro Δχ_gnss`` (the
    gyro, much less noisy than the course, is the regressor). Returns None with less than
    :data:`COURSE_MIN_TURN_RAD` of total turning, fewer than :data:`COURSE_MIN_INTERVALS` intervals, or a slope
    within :data:`COURSE_SIGN_SIGMAS` standard errors of 0.
    """
    t_i = imu[S.T].to_numpy(float)
    if t_i.size < MIN_ROWS_STATS or len(gnss) < 3:
        return None
    dt_i = np.diff(t_i)
    med = float(np.median(dt_i))
    acc = imu[S.ACC].to_numpy(float)
    f_mean = _moving_mean(acc, max(1, int(round(1.0 / med))))
    norm = np.linalg.norm(f_mean, axis=1)
    d_b = -f_mean / np.where(norm > 0, norm, 1.0)[:, None]
    rate_v = np.sum(imu[S.GYRO].to_numpy(float) * d_b, axis=1)
    # row k is the mean rate over (t[k-1], t[k]]: the angle at t[k] is the sum of rate[j] Δt[j] for j <= k
    dt_row = np.concatenate([[med], np.where(dt_i > S.IMU_GAP_FACTOR * med, med, dt_i)])
    psi = np.cumsum(rate_v * dt_row)
    t_g, speed, course, defined = _gnss_course(gnss)
    ok = np.isfinite(speed) & (speed > COURSE_MIN_SPEED_MPS) & defined & (t_g > t_i[0]) & (t_g < t_i[-1])
    if np.count_nonzero(ok) < 3:
        return None
    dtg = np.diff(t_g)
    med_g = float(np.median(dtg))
    pair = ok[1:] & ok[:-1] & (dtg > 0) & (dtg < COURSE_MAX_GAP_FACTOR * med_g)
    if not pair.any():
        return None
    i0 = np.flatnonzero(pair)
    if i0.size < COURSE_MIN_INTERVALS:
        return None
    d_chi = np.angle(np.exp(1j * (course[i0 + 1] - course[i0])))
    psi_g = np.interp(t_g, t_i, psi)
    d_psi = psi_g[i0 + 1] - psi_g[i0]
    total = float(np.sum(np.abs(d_chi)))
    den = float(np.sum(d_psi * d_chi))
    if total < COURSE_MIN_TURN_RAD or den == 0.0:
        return None
    ss_psi = float(np.sum(d_psi**2))
    slope = den / ss_psi  # least-squares d_chi = slope · d_psi + e
    resid = d_chi - slope * d_psi
    dof = max(i0.size - 1, 1)
    slope_se = float(np.sqrt(np.sum(resid**2) / dof / ss_psi)) if ss_psi > 0 else np.inf
    if abs(slope) < COURSE_SIGN_SIGMAS * slope_se:
        return None         # the course changes scatter too much to tell even the sign (a few jumped fixes)
    return CourseCheck(ss_psi / den, total, int(i0.size), slope_se)


def check_imu_gnss(imu: pd.DataFrame, gnss: pd.DataFrame, imu_source: str = "", gnss_source: str = "",
                   strict: bool = True) -> CourseCheck | None:
    """Cross-check the IMU and GNSS streams of one dataset (time overlap, gyro scale against the GNSS course).

    Returns the course check (None when the drive turns too little to judge). Raises :class:`InputError`.
    With ``strict=False`` only the unmistakable cases (opposite sign, a ratio of about 57: deg/s) raise; any
    other mismatch — e.g. a phone gyro whose turn-on bias of several deg/s dominates the integral — is an
    :class:`InputWarning`.
    """
    t_i = imu[S.T].to_numpy(float)
    t_g = gnss[S.T].to_numpy(float)
    if t_i.size and t_g.size:
        inside = np.count_nonzero((t_g >= t_i[0]) & (t_g <= t_i[-1]))
        if inside == 0:
            raise InputError(f"no GNSS time stamp ({t_g[0]:.3f} .. {t_g[-1]:.3f} s) falls inside the IMU's "
                             f"({t_i[0]:.3f} .. {t_i[-1]:.3f} s{', ' + imu_source if imu_source else ''}): the two "
                             f"files use different clocks (GPS seconds vs seconds of week or device time?)",
                             gnss_source, S.T)
    res = gyro_course_ratio(imu, gnss)
    if res is not None and not res.accepted():
        if res.ratio < 0:
            why = "opposite sign: a left-handed body frame or a sign error in the gyro or accelerometer axes?"
        elif 0.5 * _DEG_PER_RAD < res.ratio < 2.0 * _DEG_PER_RAD:
            why = f"≈ {_DEG_PER_RAD:.1f}: the gyro is in deg/s, not rad/s"
        else:
            why = "wrong units or a wrong column?"
            if not strict:
                warnings.warn(f"{imu_source}: gyro rotation about the vertical is {res.ratio:.3g} × the GNSS course "
                              f"change over {np.degrees(res.total_turn_rad):.0f} deg of turning (a large gyro bias or "
                              f"scale factor, or {why})", InputWarning, stacklevel=2)
                return res
        raise InputError(f"gyro rotation about the vertical is {res.ratio:.3g} × the GNSS course change over "
                         f"{np.degrees(res.total_turn_rad):.0f} deg of turning ({why}); GNSS file "
                         f"{gnss_source or '?'}", imu_source, S.GYRO[2])
    return res
