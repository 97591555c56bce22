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
      (a constant gyro bias fitted with it) is 1 for rad/s, ≈ 57.3 for deg/s given as rad/s, negative for a sign
      (handedness) error. Outside
      [:data:`COURSE_RATIO_MIN`, :data:`COURSE_RATIO_MAX`] (widened by the course noise's standard error,
      :meth:`CourseCheck.accepted`) is an error; the check needs at least
      :data:`COURSE_MIN_TURN_RAD` of total turning. A course is used only where the fixes' own sigmas make it
      meaningful (speed ≥ :data:`COURSE_SPEED_K` σ_v, or chords of the positions ≥ :data:`COURSE_CHORD_K` × their
      noise), and the check only judges when its slope's error can separate a correct gyro from a wrong one
      (:meth:`CourseCheck.conclusive`): noisy fixes at walking speed are inconclusive, never an error.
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
#: a course is used only where its noise is ≤ 1/K rad (K = 5: 11 deg), so that noise alone never makes one (a
#: noise-only speed or chord reaches K sigmas with probability e^{-K²/2} ≈ 4e-6): with a velocity vector the speed
#: must be ≥ COURSE_SPEED_K × its sigma; without, a course is the direction of a chord of the positions
#: ≥ COURSE_CHORD_K × the chord's noise √(σ_i² + σ_j²) long (8 m phone fixes: ≥ 57 m, 40 s of walking)
COURSE_SPEED_K = 5.0
COURSE_CHORD_K = 5.0
#: fewest course changes the check judges from
COURSE_MIN_PAIRS = 10
#: longest chord [s]: beyond it a walk's stops and turns and the gyro bias blur the comparison
COURSE_CHORD_MAX_S = 60.0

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

    def conclusive(self) -> bool:
        """True when the data can tell a correct gyro from a wrong one: at least COURSE_MIN_PAIRS course changes,
        and either a significant mismatch — the slope ± COURSE_SE_K standard errors wholly outside
        [1 / MAX, 1 / MIN], or the ratio ± COURSE_SE_K of its standard error (delta method: se / slope²) wholly
        outside [MIN, MAX] (a gyro 57× too small leaves the slope vague but the ratio precise) — or a slope interval
        wholly inside [COURSE_SLOPE_FLOOR, COURSE_SLOPE_CEIL] (precise enough to exclude a sign or deg/s error).
        Otherwise the course is mostly the fixes' noise (walking with 8 m fixes, outlier chords): neither a pass
        nor a failure means anything."""
        widen = COURSE_SE_K * self.inverse_se
        slope = 1.0 / self.ratio if self.ratio != 0 else np.inf
        widen_ratio = widen * self.ratio**2
        outside = (slope + widen < 1.0 / COURSE_RATIO_MAX or slope - widen > 1.0 / COURSE_RATIO_MIN
                   or self.ratio + widen_ratio < COURSE_RATIO_MIN or self.ratio - widen_ratio > COURSE_RATIO_MAX)
        precise = slope - widen >= COURSE_SLOPE_FLOOR and slope + widen <= COURSE_SLOPE_CEIL
        return self.n_intervals >= COURSE_MIN_PAIRS and (outside or precise)

    def diagnosis(self) -> str:
        """What a rejected ratio points to: ``deg`` (the gyro in deg/s: ratio within a factor 2 of 57.3, or a slope
        nearer 1/57.3 than -1 and within its interval of it — noisy courses leave the slope of a 57× gyro near 0,
        of either sign), ``sign`` (a negative slope nearer -1), else ``other``."""
        widen = COURSE_SE_K * self.inverse_se
        slope = 1.0 / self.ratio if self.ratio != 0 else np.inf
        if 0.5 * _DEG_PER_RAD < self.ratio < 2.0 * _DEG_PER_RAD:
            return "deg"
        d_deg, d_sign = abs(slope - 1.0 / _DEG_PER_RAD), abs(slope + 1.0)
        if d_deg < d_sign and d_deg <= widen:
            return "deg"
        return "sign" if slope < 0 else "other"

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


def _velocity_courses(gnss: pd.DataFrame, t_i: np.ndarray):
    """Course samples from the velocity vector: ``(t_a, t_b, course, pair)`` with ``t_a = t_b`` the fix time and
    ``pair[k]`` True when samples k and k+1 are consecutive usable fixes. Usable: speed above
    :data:`COURSE_MIN_SPEED_MPS` and above :data:`COURSE_SPEED_K` × the velocity sigma (course noise σ_v / v)."""
    t = gnss[S.T].to_numpy(float)
    vn, ve = (gnss[c].to_numpy(float) for c in S.VEL[:2])
    speed = np.hypot(vn, ve)
    floor = np.full(t.size, COURSE_MIN_SPEED_MPS)
    if all(c in gnss.columns for c in S.VEL_SIGMA[:2]):
        sig = np.fmax(gnss[S.VEL_SIGMA[0]].to_numpy(float), gnss[S.VEL_SIGMA[1]].to_numpy(float))
        floor = np.fmax(floor, COURSE_SPEED_K * np.nan_to_num(sig, nan=0.0))
    ok = np.isfinite(speed) & (speed > floor) & (t > t_i[0]) & (t < t_i[-1])
    dtg = np.diff(t)
    med_g = float(np.median(dtg)) if dtg.size else 1.0
    pair = ok[1:] & ok[:-1] & (dtg > 0) & (dtg < COURSE_MAX_GAP_FACTOR * med_g)
    return t, t, np.arctan2(ve, vn), pair


def _chord_courses(gnss: pd.DataFrame, t_i: np.ndarray):
    """Course samples from differenced positions: a chain of chords (fix i to the first fix j whose distance is
    ≥ :data:`COURSE_CHORD_K` × the chord's noise √(σ_i² + σ_j²), σ the larger horizontal fix sigma, within
    :data:`COURSE_CHORD_MAX_S` and without a gap). Returns ``(t_a, t_b, course, pair)``; ``pair[k]`` is True
    when chord k+1 starts where chord k ends. Noisy fixes at walking speed give long chords or none, never a
    course that is only the fixes' noise."""
    t = gnss[S.T].to_numpy(float)
    # spherical approximation: enough for the course and for a threshold in sigmas (0.3 % scale)
    lat = np.radians(gnss[S.LAT].to_numpy(float))
    lon = np.unwrap(np.radians(gnss[S.LON].to_numpy(float)))
    north = (lat - lat[0]) * WGS84_A_M
    east = (lon - lon[0]) * WGS84_A_M * np.cos(lat)
    sig = np.fmax(gnss[S.POS_SIGMA[0]].to_numpy(float), gnss[S.POS_SIGMA[1]].to_numpy(float))
    dtg = np.diff(t)
    med_g = float(np.median(dtg)) if dtg.size else 1.0
    # index of the first fix after a gap (a chord may not span it)
    seg = np.concatenate([[0], np.cumsum(~((dtg > 0) & (dtg < COURSE_MAX_GAP_FACTOR * med_g)))])
    chords, i, n = [], 0, t.size
    while i < n - 1:
        hi = int(np.searchsorted(t, t[i] + COURSE_CHORD_MAX_S, side="right"))
        js = np.arange(i + 1, hi)
        js = js[seg[js] == seg[i]]
        d = np.hypot(north[js] - north[i], east[js] - east[i])
        reach = np.flatnonzero(d >= COURSE_CHORD_K * np.hypot(sig[i], sig[js]))
        if reach.size == 0:
            i += 1
            continue
        j = int(js[reach[0]])
        chords.append((i, j))
        i = j
    if not chords:
        return np.empty(0), np.empty(0), np.empty(0), np.zeros(0, bool)
    a, b = np.array(chords).T
    course = np.arctan2(east[b] - east[a], north[b] - north[a])
    inside = (t[a] > t_i[0]) & (t[b] < t_i[-1])
    pair = (b[:-1] == a[1:]) & inside[1:] & inside[:-1]
    return t[a], t[b], course, pair


def _mean_angle(t_i: np.ndarray, psi: np.ndarray, t_a: np.ndarray, t_b: np.ndarray) -> np.ndarray:
    """Mean of the gyro angle ``psi`` (at the IMU times ``t_i``) over each ``[t_a, t_b]`` (``t_a = t_b``: its
    value): the heading a chord's direction measures (the arc's mid-course at a constant speed)."""
    area = np.concatenate([[0.0], np.cumsum(0.5 * (psi[1:] + psi[:-1]) * np.diff(t_i))])
    span = t_b - t_a
    point = np.interp(t_a, t_i, psi)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (np.interp(t_b, t_i, area) - np.interp(t_a, t_i, area)) / span
    return np.where(span > 0, mean, point)


def gyro_course_ratio(imu: pd.DataFrame, gnss: pd.DataFrame) -> CourseCheck | None:
    """Compare the gyro's rotation about the local vertical with the GNSS course change between fixes.

    The down direction in the body frame is minus the specific force averaged over 1 s; the vertical rate
    ``ω · d_b`` (positive = clockwise seen from above, as the course) is integrated to an angle ψ. The course
    comes from the velocity vector (:func:`_velocity_courses`) or, without one, from chords of the positions long
    against the fixes' sigmas (:func:`_chord_courses`); each course sample is compared with ψ at the fix, or ψ's
    mean over the chord. The ratio is 1 / the slope of ``Δχ_gnss`` on ``Δψ_gyro`` (the gyro, much less noisy than
    the course, is the regressor; a bias term per unit time is fitted with it, :func:`_slope_fit`). Returns None
    with less than :data:`COURSE_MIN_TURN_RAD` of total turning.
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
    has_vel = (all(c in gnss.columns for c in S.VEL[:2])
               and np.isfinite(gnss[S.VEL[:2]].to_numpy(float)).mean() > 0.5)
    t_a, t_b, course, pair = (_velocity_courses if has_vel else _chord_courses)(gnss, t_i)
    if not pair.any():
        return None
    i0 = np.flatnonzero(pair)
    d_chi = np.angle(np.exp(1j * (course[i0 + 1] - course[i0])))
    psi_g = _mean_angle(t_i, psi, t_a, t_b)
    d_psi = psi_g[i0 + 1] - psi_g[i0]
    # time between the samples' centres: a constant gyro bias b adds b·Δt to each Δψ
    dt_c = 0.5 * (t_a[i0 + 1] + t_b[i0 + 1] - t_a[i0] - t_b[i0])
    total = float(np.sum(np.abs(d_chi)))
    if total < COURSE_MIN_TURN_RAD or i0.size < 3:
        return None
    return _slope_fit(d_psi, d_chi, dt_c, total)


def _slope_fit(d_psi: np.ndarray, d_chi: np.ndarray, dt_c: np.ndarray, total: float) -> CourseCheck | None:
    """Least squares ``Δχ = slope · Δψ + c · Δt`` (the ``c`` column absorbs the gyro's bias about the vertical:
    a consumer gyro's 1 deg/s turn-on offset would otherwise read as a scale error on a straight highway), and
    the slope's standard error from the residual scatter. None when the slope is 0 (no turning seen)."""
    A = np.column_stack([d_psi, dt_c])
    coef, *_ = np.linalg.lstsq(A, d_chi, rcond=None)
    slope = float(coef[0])
    if slope == 0.0 or not np.isfinite(slope):
        return None
    resid = d_chi - A @ coef
    dof = max(d_chi.size - 2, 1)
    try:
        var00 = float(np.linalg.inv(A.T @ A)[0, 0])
    except np.linalg.LinAlgError:
        return None
    slope_se = float(np.sqrt(np.sum(resid**2) / dof * var00)) if var00 > 0 else np.inf
    return CourseCheck(1.0 / slope, total, int(d_chi.size), slope_se)


def check_imu_gnss(imu: pd.DataFrame, gnss: pd.DataFrame, imu_source: str = "", gnss_source: str = "",
                   strict: bool = True) -> CourseCheck | None:
    """Cross-check the IMU and GNSS streams of one dataset (time overlap, gyro scale against the GNSS course).

    Returns the course check (None when the drive turns too little to judge; an inconclusive one,
    :meth:`CourseCheck.conclusive` False, neither raises nor warns). Raises :class:`InputError`.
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
    if res is not None and res.conclusive() and not res.accepted():
        kind = res.diagnosis()
        if kind == "sign":
            why = "opposite sign: a left-handed body frame or a sign error in the gyro or accelerometer axes?"
        elif kind == "deg":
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
