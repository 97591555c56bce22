"""Column names of the three input streams and their validation.

Every reader returns DataFrames with these columns (a ``t_s`` column, rows in time
order, a RangeIndex so that row numbers in error messages are the DataFrame's rows)
and calls the matching ``validate_*`` before returning. Validation errors are
:class:`InputError`, whose message names the file, the column and the row.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from .constants import STANDARD_GRAVITY_MPS2
from .timing import timed

T = "t_s"

# --- IMU: mean rates over (t[k-1], t[k]], body frame FRD -------------------------------
GYRO = ["gyro_x_radps", "gyro_y_radps", "gyro_z_radps"]
ACC = ["acc_x_mps2", "acc_y_mps2", "acc_z_mps2"]
MAG = ["mag_x_ut", "mag_y_ut", "mag_z_ut"]
IMU_REQUIRED = [T, *GYRO, *ACC]
IMU_OPTIONAL = [*MAG]

# --- GNSS fixes (antenna position) ----------------------------------------------------
LAT, LON, H = "lat_deg", "lon_deg", "h_m"
POS_SIGMA = ["sigma_north_m", "sigma_east_m", "sigma_up_m"]
VEL = ["vel_north_mps", "vel_east_mps", "vel_up_mps"]
VEL_SIGMA = ["sigma_vel_north_mps", "sigma_vel_east_mps", "sigma_vel_up_mps"]
SPEED, COURSE = "speed_mps", "course_deg"
HACC = "horiz_acc_m"
QUALITY, NSAT = "quality", "num_sats"
GNSS_REQUIRED = [T, LAT, LON, H, *POS_SIGMA]
GNSS_OPTIONAL = [*VEL, *VEL_SIGMA, SPEED, COURSE, HACC, QUALITY, NSAT]

# --- Truth / reference (IMU point unless the dataset says otherwise) -----------------
ATT = ["roll_deg", "pitch_deg", "heading_deg"]
TRUTH_REQUIRED = [T, LAT, LON, H]
TRUTH_OPTIONAL = [*VEL, *ATT]

# --- Solution: truth columns plus their standard deviations ---------------------------
ATT_SIGMA = ["sigma_roll_deg", "sigma_pitch_deg", "sigma_heading_deg"]
SOLUTION_COLUMNS = [T, LAT, LON, H, *VEL, *ATT, *POS_SIGMA, *VEL_SIGMA, *ATT_SIGMA]
#: optional solution column: False on rows known to be wrong (inside a divergence's invalid interval)
VALID = "valid"

#: a gap in the IMU time series longer than this multiple of the median Δt is reported
IMU_GAP_FACTOR = 1.5


class InputError(ValueError):
    """Bad input data: the message names the file, the column and the row (0-based data row)."""

    def __init__(self, message: str, source: str = "", column: str | None = None, row: int | None = None):
        where = []
        if source:
            where.append(f"file {source}")
        if column is not None:
            where.append(f"column '{column}'")
        if row is not None:
            where.append(f"row {row}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)
        self.source, self.column, self.row = source, column, row


class InputWarning(UserWarning):
    """A documented repair or a notable property of the input (gaps, dropped rows)."""


@dataclass(frozen=True)
class Gap:
    """A gap in a time series: ``row`` is the first row after the gap."""
    row: int
    t_start_s: float
    t_end_s: float

    @property
    def length_s(self) -> float:
        return self.t_end_s - self.t_start_s


def _check_columns(df: pd.DataFrame, required, optional, source: str, row_offset: int) -> None:
    missing = [c for c in required if c not in df.columns]
    if missing:
        raise InputError(f"missing column(s) {missing}; have {list(df.columns)}", source, missing[0])
    for col in [c for c in list(required) + list(optional) if c in df.columns]:
        s = df[col]
        if not pd.api.types.is_numeric_dtype(s) or pd.api.types.is_bool_dtype(s):
            num = pd.to_numeric(s, errors="coerce")
            bad = np.flatnonzero(num.isna().to_numpy() & s.notna().to_numpy())
            if bad.size:
                raise InputError(f"non-numeric value {s.iloc[bad[0]]!r}", source, col, int(bad[0]) + row_offset)
            df[col] = num
        vals = df[col].to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size and col in required:
            raise InputError(f"{'NaN' if np.isnan(vals[bad[0]]) else 'infinite'} value", source, col,
                             int(bad[0]) + row_offset)
        if bad.size and col in optional:
            inf = np.flatnonzero(np.isinf(vals))
            if inf.size:
                raise InputError("infinite value", source, col, int(inf[0]) + row_offset)


def _check_time(t: np.ndarray, source: str, row_offset: int) -> None:
    if t.size == 0:
        raise InputError("no data rows", source, T)
    d = np.diff(t)
    dup = np.flatnonzero(d == 0)
    if dup.size:
        raise InputError(f"duplicate time stamp {float(t[dup[0] + 1])!r}", source, T, int(dup[0]) + 1 + row_offset)
    back = np.flatnonzero(d < 0)
    if back.size:
        k = int(back[0]) + 1
        raise InputError(f"time goes backwards ({float(t[k - 1])!r} -> {float(t[k])!r})", source, T, k + row_offset)


def _check_positive(df: pd.DataFrame, cols, source: str, row_offset: int) -> None:
    for col in cols:
        if col not in df.columns:
            continue
        v = df[col].to_numpy(float)
        bad = np.flatnonzero(np.isfinite(v) & (v <= 0))
        if bad.size:
            raise InputError(f"standard deviation must be > 0, got {v[bad[0]]:g}", source, col,
                             int(bad[0]) + row_offset)


#: ``Dataset.meta`` key saying how the GNSS and IMU stamps relate: :data:`CLOCK_SHARED`, one clock by the data's
#: format or origin (an integrated GNSS/INS unit's log, fgnav's simulator); :data:`CLOCK_STATED`, an offset between
#: them stated by the data's documentation or the config (``time_offset_s`` of a stream) and applied by the reader.
#: Either way no time offset is searched (:mod:`fgnav.backends.time_offset`); absent: not known
GNSS_IMU_CLOCK_KEY = "gnss_imu_clock"
CLOCK_SHARED = "shared"
CLOCK_STATED = "stated"

#: a fix whose position sigma exceeds this carries no information for a ground or air track, and a sigma this large
#: overflows the estimators' information matrices (1e30 m: "not positive definite" / "Singular matrix") [m]
POS_SIGMA_UNUSABLE_M = 1.0e4
#: likewise for a velocity sigma [m/s]
VEL_SIGMA_UNUSABLE_MPS = 1.0e3


def _drop_unusable_fixes(df: pd.DataFrame, source: str, row_offset: int) -> pd.DataFrame:
    """Drop fixes whose sigma is beyond :data:`POS_SIGMA_UNUSABLE_M` / :data:`VEL_SIGMA_UNUSABLE_MPS` (a warning
    names the column and rows); an error if no fix is left."""
    bad = np.zeros(len(df), bool)
    hits: dict[str, float] = {}  # column -> its limit
    for cols, limit in ((POS_SIGMA + [HACC], POS_SIGMA_UNUSABLE_M), (VEL_SIGMA, VEL_SIGMA_UNUSABLE_MPS)):
        for col in (c for c in cols if c in df.columns):
            hit = df[col].to_numpy(float) > limit
            if hit.any():
                hits[col] = limit
            bad |= hit
    if not bad.any():
        return df
    rows = np.flatnonzero(bad) + row_offset
    listed = ", ".join(str(int(r)) for r in rows[:5]) + (" ..." if rows.size > 5 else "")
    col0, limit0 = next(iter(hits.items()))
    if bad.all():
        raise InputError(f"every fix has a standard deviation above {limit0:g} (unusable)", source, col0,
                         int(rows[0]))
    named = ", ".join(f"'{c}' > {v:g}" for c, v in hits.items())
    _warn(f"file {source}: {rows.size} fix(es) with a standard deviation beyond use ({named}) dropped: "
          f"rows {listed}")
    return df.loc[~bad].reset_index(drop=True)


def imu_gaps(imu: pd.DataFrame, factor: float = IMU_GAP_FACTOR) -> list[Gap]:
    """Gaps longer than ``factor`` × median Δt in an IMU stream."""
    t = imu[T].to_numpy(float)
    if t.size < 3:
        return []
    d = np.diff(t)
    med = float(np.median(d))
    idx = np.flatnonzero(d > factor * med)
    return [Gap(int(i) + 1, float(t[i]), float(t[i + 1])) for i in idx]


#: IMU gaps up to this long are bridged by holding the next row's mean rate over the gap (a few samples at
#: 100 Hz: the motion of a vehicle changes little in 0.1 s); longer gaps are reported by :func:`check_imu_for_run`
IMU_BRIDGE_MAX_S = 0.1


#: a sample lies on the chord of its neighbours (is linearly interpolated) when every channel's distance from the
#: chord is at most this fraction of max(1, |value|) (SI units: a text file's ~15 significant digits)
INTERPOLATED_REL_TOL = 1e-9
#: the interpolation test is made only on a stream whose median chord distance exceeds this on every channel
#: [SI units]: a noisy sensor; an error-free simulation is smooth and may be linear over long stretches
INTERPOLATED_NOISE_MIN = 1e-7


def interpolated_stretches(imu: pd.DataFrame, min_s: float = IMU_BRIDGE_MAX_S) -> list[Gap]:
    """Stretches longer than ``min_s`` [s] in which every gyro and accelerometer sample lies on the straight line
    between the two rows that bound it: a dropout filled by linear interpolation (the KITTI file of the gtsam wheel has 29
    over 0.1 s, up to 1.05 s, some in its sharpest turns). They carry no more information than a gap of their length
    between the bounding rows: :func:`bridge_lengths_s` makes them gaps for the covariance growth. Rows equal to
    their predecessor on every channel (a held or clipped value) are not counted as interpolated. ``Gap.row`` is
    the bounding row after the stretch, ``t_start_s`` / ``t_end_s`` the bounding rows' times. Empty on a stream
    without sensor noise (:data:`INTERPOLATED_NOISE_MIN`) or shorter than 3 rows.

    The chord distance of row i: |x_i − (x_{i−1} + (t_i − t_{i−1}) / (t_{i+1} − t_{i−1}) · (x_{i+1} − x_{i−1}))|.
    """
    t = imu[T].to_numpy(float)
    if t.size < 3:
        return []
    x = imu[GYRO + ACC].to_numpy(float)
    w = (t[1:-1] - t[:-2]) / (t[2:] - t[:-2])

    def dist(rows: np.ndarray) -> np.ndarray:
        """(len(rows), 6) chord distances of the middle samples ``rows`` (indices into 1 .. n − 2)."""
        a, b = x[rows - 1], x[rows + 1]
        return np.abs(x[rows] - (a + w[rows - 1, None] * (b - a)))

    # the noise level from every 16th row (a median needs no more); then one channel first, the rest where it fits
    if not np.all(np.median(dist(np.arange(1, t.size - 1, 16)), axis=0) > INTERPOLATED_NOISE_MIN):
        return []
    x0 = np.ascontiguousarray(x[:, 0])
    d0 = np.abs(x0[1:-1] - (x0[:-2] + w * (x0[2:] - x0[:-2])))
    cand = 1 + np.flatnonzero(d0 <= INTERPOLATED_REL_TOL * np.maximum(1.0, np.abs(x0[1:-1])))
    ok = np.all(dist(cand) <= INTERPOLATED_REL_TOL * np.maximum(1.0, np.abs(x[cand])), axis=1)
    # a held or clipped value (every channel equal to the previous row: saturation, a frozen sensor) is not a fill
    ok &= np.any(x[cand] != x[cand - 1], axis=1)
    on_chord = np.zeros(t.size - 2, bool)
    on_chord[cand[ok] - 1] = True
    edges = np.diff(np.r_[0, on_chord.astype(np.int8), 0])
    first, stop = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)   # runs on_chord[first:stop]
    # rows first + 1 .. stop are interpolated; rows ``first`` and ``stop + 1`` bound them
    return [Gap(int(b) + 1, float(t[a]), float(t[b + 1])) for a, b in zip(first, stop)
            if t[b + 1] - t[a] > min_s]


def bridge_lengths_s(imu: pd.DataFrame, max_bridge_s: float = IMU_BRIDGE_MAX_S,
                     filled: list[Gap] | None = None) -> np.ndarray:
    """(n,) [s] per IMU row: the length of the gap bridged up to it — the interval from the previous row, or, at
    the row that ends an interpolated stretch (:func:`interpolated_stretches`), the stretch's length — where it
    exceeds ``max_bridge_s``, else 0. The backends grow their covariance by it (:func:`fgnav.aiding.policy.
    bridge_growth`); only true gaps can be too long to bridge (``REINIT_GAP_S``). ``filled``: the stretches if the
    caller has them already."""
    t = imu[T].to_numpy(float)
    out = np.zeros(t.size)
    if t.size > 1:
        out[1:] = np.diff(t)
    for g in interpolated_stretches(imu, max_bridge_s) if filled is None else filled:
        out[g.row] = max(out[g.row], g.length_s)
    out[out <= max_bridge_s] = 0.0
    return out


def check_imu_for_run(imu: pd.DataFrame, source: str = "IMU", max_bridge_s: float = IMU_BRIDGE_MAX_S,
                      filled: list[Gap] | None = None) -> list[Gap]:
    """The checks a backend makes before integrating an IMU stream (whatever built the Dataset).

    Every gyro/accelerometer value must be finite (:class:`InputError` naming the column and the first bad row);
    gaps longer than ``max_bridge_s`` [s] are reported with one :class:`InputWarning` (count, longest, first) and
    returned — the backend bridges them with the next row's mean rate and should expect a degraded solution.
    """
    for col in GYRO + ACC:
        v = imu[col].to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise InputError(f"{'NaN' if np.isnan(v[bad[0]]) else 'infinite'} value ({bad.size} non-finite rows "
                             f"in this column)", source, col, int(bad[0]))
    t = imu[T].to_numpy(float)
    idx = np.flatnonzero(np.diff(t) > max_bridge_s)
    gaps = [Gap(int(i) + 1, float(t[i]), float(t[i + 1])) for i in idx]
    if gaps:
        longest = max(gaps, key=lambda g: g.length_s)
        warnings.warn(f"{source}: {len(gaps)} IMU gap(s) longer than {max_bridge_s:g} s, longest "
                      f"{longest.length_s:.3f} s at t = {longest.t_start_s:.3f} s (row {longest.row}), first at "
                      f"t = {gaps[0].t_start_s:.3f} s; bridged with the next sample's mean rate", InputWarning,
                      stacklevel=3)
    filled = interpolated_stretches(imu, max_bridge_s) if filled is None else filled
    if filled:
        longest = max(filled, key=lambda g: g.length_s)
        warnings.warn(f"{source}: {len(filled)} stretch(es) of linearly interpolated samples longer than "
                      f"{max_bridge_s:g} s (dropouts filled by the logger or converter), longest {longest.length_s:.3f} "
                      f"s at t = {longest.t_start_s:.3f} s (up to row {longest.row - 1}), first at t = "
                      f"{filled[0].t_start_s:.3f} s; treated as gaps of their length", InputWarning, stacklevel=3)
    return gaps


def imu_bridges_for_run(imu: pd.DataFrame, source: str = "IMU") -> np.ndarray:
    """What a backend does with its IMU before integrating it: :func:`check_imu_for_run` (errors, warnings) and
    the per-row :func:`bridge_lengths_s`, from one search for interpolated stretches."""
    filled = interpolated_stretches(imu)
    check_imu_for_run(imu, source, filled=filled)
    return bridge_lengths_s(imu, filled=filled)


@timed("validate")
def validate_imu(df: pd.DataFrame, source: str = "", row_offset: int = 0, report_gaps: bool = True,
                 check_units: bool = False) -> pd.DataFrame:
    """Validate an IMU DataFrame in place (numeric, finite, strictly increasing time); warn about gaps.

    ``row_offset`` maps DataFrame rows to file rows for messages (e.g. header lines).
    ``check_units``: the unit and plausibility checks of :func:`fgnav.io.checks.check_imu_units` (accelerometer in
    g is converted with a warning; deg/s, zeros, full-scale violations are errors) and a mixed-rate warning.
    Off by default because they assume physical data (gravity in the specific force); every file reader turns
    them on.
    Returns the frame with a fresh RangeIndex.
    """
    df = df.reset_index(drop=True)
    _check_columns(df, IMU_REQUIRED, IMU_OPTIONAL, source, row_offset)
    _check_time(df[T].to_numpy(float), source, row_offset)
    if check_units and len(df) < 2:  # a file, not a slice: one row has no interval to integrate over
        raise InputError(f"too few IMU rows ({len(df)}): need at least 2", source, T)
    if check_units:
        df = check_imu_units(df, source, row_offset)
        check_imu_rates(df, source)
    if report_gaps:
        gaps = imu_gaps(df)
        if gaps:
            longest = max(gaps, key=lambda g: g.length_s)
            warnings.warn(f"{source or 'IMU'}: {len(gaps)} gap(s) in the IMU time series, longest "
                          f"{longest.length_s:.3f} s at t = {longest.t_start_s:.3f} s (row {longest.row + row_offset})",
                          InputWarning, stacklevel=2)
    return df


@timed("validate")
def validate_gnss(df: pd.DataFrame, source: str = "", row_offset: int = 0, check_units: bool = True) -> pd.DataFrame:
    """Validate a GNSS-fix DataFrame (position, positive sigmas, optional velocity).

    ``check_units``: the plausibility checks of :func:`fgnav.io.checks.check_positions` (radians given as degrees,
    0-360 longitudes wrapped with a warning, implausible heights and speeds).
    """
    df = df.reset_index(drop=True)
    _check_columns(df, GNSS_REQUIRED, GNSS_OPTIONAL, source, row_offset)
    _check_time(df[T].to_numpy(float), source, row_offset)
    _check_positive(df, POS_SIGMA + VEL_SIGMA + [HACC], source, row_offset)
    df = _drop_unusable_fixes(df, source, row_offset)
    lat = df[LAT].to_numpy(float)
    bad = np.flatnonzero(np.abs(lat) > 90.0)
    if bad.size:
        raise InputError(f"latitude {lat[bad[0]]:g} deg outside [-90, 90] (radians given as degrees?)", source, LAT,
                         int(bad[0]) + row_offset)
    has_vel = [c for c in VEL if c in df.columns]
    if has_vel and len(has_vel) != 3:
        raise InputError(f"velocity needs all of {VEL}", source, has_vel[0])
    if check_units:
        df = check_positions(df, source, row_offset)
    return df


#: columns of ``Dataset.odometer``: time [s], signed forward speed of the odometer point [m/s]
ODOMETER_REQUIRED = ("t_s", "speed_mps")


def validate_odometer(df: pd.DataFrame, source: str = "odometer", row_offset: int = 0) -> pd.DataFrame:
    """Validate an odometer DataFrame (:data:`ODOMETER_REQUIRED`: numeric, finite, strictly increasing time);
    :class:`InputError` naming the column and row otherwise."""
    df = df.reset_index(drop=True)
    _check_columns(df, ODOMETER_REQUIRED, (), source, row_offset)
    _check_time(df[T].to_numpy(float), source, row_offset)
    return df


@timed("validate")
def validate_truth(df: pd.DataFrame, source: str = "", row_offset: int = 0, check_units: bool = True) -> pd.DataFrame:
    """Validate a truth/reference DataFrame (``check_units``: as :func:`validate_gnss`)."""
    df = df.reset_index(drop=True)
    _check_columns(df, TRUTH_REQUIRED, TRUTH_OPTIONAL, source, row_offset)
    _check_time(df[T].to_numpy(float), source, row_offset)
    if check_units:
        df = check_positions(df, source, row_offset)
    return df


# ---------------------------------------------------------------------------------------------------------------
# unit and plausibility checks of one stream (the rules: fgnav.io.checks's module docstring)

_DEG_PER_RAD = 180.0 / np.pi
#: statistics need this many rows (1 s at 100 Hz); shorter streams get only the full-scale checks
MIN_ROWS_STATS = 100
#: median specific-force magnitude of data in m/s² on the Earth's surface [m/s²]
ACC_MEDIAN_MIN_MPS2 = 5.0
ACC_MEDIAN_MAX_MPS2 = 12.5
#: median specific-force magnitude of data in g [g]
ACC_MEDIAN_G_MIN = 0.8
ACC_MEDIAN_G_MAX = 1.25
#: gravity dominates a specific force: the norm of its mean vector is this fraction of the median magnitude or more
#: (0.98-1.00 on the drives here, also over any 40 s); gravity-free (linear) accelerations, whose median can be
#: near 1 m/s², average out to a small mean vector and are never taken for g
ACC_GRAVITY_MEAN_FRACTION_MIN = 0.9
#: median and 99th-percentile angular-rate magnitude above which rad/s is implausible [rad/s]
GYRO_MEDIAN_MAX_RADPS = 1.0
GYRO_P99_MAX_RADPS = 8.0
#: beyond the full scale of navigation MEMS gyros (4000 deg/s, e.g. TDK ICM-45686) [rad/s]
GYRO_FULL_SCALE_MAX_RADPS = np.radians(4000.0)
#: beyond the full scale of navigation accelerometers (100 g; MEMS parts saturate at 16-32 g) [m/s²]
ACC_FULL_SCALE_MAX_MPS2 = 100.0 * STANDARD_GRAVITY_MPS2
#: plausible ellipsoidal heights of a ground or air track [m]
HEIGHT_MIN_M = -1000.0
HEIGHT_MAX_M = 100_000.0
#: largest plausible time stamp magnitude: 317 years of GPS seconds (larger: week and seconds of week swapped,
#: nanoseconds given as seconds) [s]
TIME_MAX_S = 1e10
#: fastest plausible vehicle [m/s]
SPEED_MAX_MPS = 1000.0


def _warn(message: str) -> None:
    warnings.warn(message, InputWarning, stacklevel=4)


def _where(source: str) -> str:
    return f"file {source}" if source else "input"


def _first_row(mask: np.ndarray, row_offset: int) -> int:
    return int(np.flatnonzero(mask)[0]) + row_offset


def check_time_range(df: pd.DataFrame, source: str = "", row_offset: int = 0) -> None:
    """Time stamps beyond ±:data:`TIME_MAX_S` are an error naming the first such row."""
    t = df[T].to_numpy(float)
    bad = np.abs(t) > TIME_MAX_S
    if bad.any():
        raise InputError(f"time stamp {t[bad][0]:.6g} s is beyond ±{TIME_MAX_S:.0e} s (317 years): GPS week and "
                         f"seconds of week swapped, or nanoseconds given as seconds?", source, T,
                         _first_row(bad, row_offset))


def check_imu_units(df: pd.DataFrame, source: str = "", row_offset: int = 0) -> pd.DataFrame:
    """Check an IMU frame (columns :data:`fgnav.schema.IMU_REQUIRED`, already numeric and finite) for SI units.

    Returns the frame, with the accelerometer columns converted g -> m/s² if they are in g (InputWarning).
    Raises :class:`InputError` for implausible magnitudes (see the module docstring).
    """
    check_time_range(df, source, row_offset)
    gyro = df[GYRO].to_numpy(float)
    acc = df[ACC].to_numpy(float)
    w = np.linalg.norm(gyro, axis=1)
    f = np.linalg.norm(acc, axis=1)
    over = w > GYRO_FULL_SCALE_MAX_RADPS
    if over.any():
        k = int(np.flatnonzero(over)[0])
        col = GYRO[int(np.argmax(np.abs(gyro[k])))]
        raise InputError(f"angular rate |ω| = {w[k]:.4g} rad/s exceeds any gyro's full scale "
                         f"({GYRO_FULL_SCALE_MAX_RADPS:.1f} rad/s = 4000 deg/s): deg/s given as rad/s, or a "
                         f"corrupt row?", source, col, k + row_offset)
    if len(df) >= MIN_ROWS_STATS:
        f_med = float(np.median(f))
        gravity_like = float(np.linalg.norm(acc.mean(axis=0))) >= ACC_GRAVITY_MEAN_FRACTION_MIN * f_med
        if ACC_MEDIAN_G_MIN <= f_med <= ACC_MEDIAN_G_MAX and gravity_like:
            df = df.copy()
            for c in ACC:
                df[c] = df[c].to_numpy(float) * STANDARD_GRAVITY_MPS2
            acc = acc * STANDARD_GRAVITY_MPS2
            f = f * STANDARD_GRAVITY_MPS2
            _warn(f"{_where(source)}: columns {ACC}: median specific-force magnitude {f_med:.3f} ≈ 1 means the "
                  f"accelerometer is in g, not m/s²; converted (× {STANDARD_GRAVITY_MPS2} m/s² per g)")
        elif not ACC_MEDIAN_MIN_MPS2 <= f_med <= ACC_MEDIAN_MAX_MPS2:
            col = ACC[int(np.argmax(np.median(np.abs(acc), axis=0)))]
            raise InputError(f"median specific-force magnitude {f_med:.4g} m/s² is implausible (≈ 9.8 m/s² at any "
                             f"speed on Earth; ≈ 1 would be g, ≈ 0 gravity removed, ≈ 980/1000 cm/s² or mg, "
                             f"≈ 32 ft/s², anything else a wrong column)", source, col)
        w_med, w_99 = float(np.median(w)), float(np.percentile(w, 99.0))
        if w_med > GYRO_MEDIAN_MAX_RADPS or w_99 > GYRO_P99_MAX_RADPS:
            col = GYRO[int(np.argmax(np.percentile(np.abs(gyro), 99.0, axis=0)))]
            raise InputError(f"angular rates implausible for rad/s: median |ω| {w_med:.3g}, 99th percentile "
                             f"{w_99:.3g} rad/s (a vehicle stays below {GYRO_MEDIAN_MAX_RADPS:g} and "
                             f"{GYRO_P99_MAX_RADPS:g}); deg/s given as rad/s (would be {w_99 / _DEG_PER_RAD:.3g} "
                             f"rad/s), or an accelerometer column?", source, col)
    over = f > ACC_FULL_SCALE_MAX_MPS2
    if over.any():
        k = int(np.flatnonzero(over)[0])
        col = ACC[int(np.argmax(np.abs(acc[k])))]
        raise InputError(f"specific force |f| = {f[k]:.4g} m/s² exceeds any accelerometer's full scale "
                         f"({ACC_FULL_SCALE_MAX_MPS2:.0f} m/s² = 100 g): wrong units or a corrupt row?",
                         source, col, k + row_offset)
    return df


def check_imu_rates(df: pd.DataFrame, source: str = "") -> None:
    """Warn about mixed sampling rates: many intervals far from the median Δt (gaps are reported separately)."""
    t = df[T].to_numpy(float)
    if t.size < MIN_ROWS_STATS:
        return
    d = np.diff(t)
    med = float(np.median(d))
    short = int(np.count_nonzero(d < 0.5 * med))
    long = int(np.count_nonzero(d > IMU_GAP_FACTOR * med))
    if short > 0.01 * d.size or long > 0.01 * d.size:
        _warn(f"{_where(source)}: column '{T}': mixed sampling rates: median Δt {med:.4g} s, {short} interval(s) "
              f"shorter than half of it and {long} longer than {IMU_GAP_FACTOR:g} × it "
              f"(Δt from {d.min():.4g} to {d.max():.4g} s); rows are used with their own Δt")


def check_positions(df: pd.DataFrame, source: str = "", row_offset: int = 0) -> pd.DataFrame:
    """Check lat/lon/h (and velocity, if present) of a GNSS or truth frame; returns it (longitudes wrapped to
    (-180, 180] deg when given as 0-360)."""
    check_time_range(df, source, row_offset)
    lat = df[LAT].to_numpy(float)
    lon = df[LON].to_numpy(float)
    h = df[H].to_numpy(float)
    bad = np.abs(lat) > 90.0
    if bad.any():
        raise InputError(f"latitude {float(lat[bad][0])!r} deg outside [-90, 90]", source, LAT,
                         _first_row(bad, row_offset))
    bad = np.abs(lon) > 360.0
    if bad.any():
        raise InputError(f"longitude {float(lon[bad][0])!r} deg outside [-360, 360]", source, LON,
                         _first_row(bad, row_offset))
    if lat.size and np.all(np.abs(lat) <= np.pi / 2) and np.all(np.abs(lon) <= np.pi):
        raise InputError("every position lies within ±π/2 deg latitude and ±π deg longitude of 0°N 0°E "
                         "(open ocean): latitude/longitude in radians given as degrees?", source, LAT)
    east = lon > 180.0
    if east.any():
        df = df.copy()
        df[LON] = np.where(east, lon - 360.0, lon)
        _warn(f"{_where(source)}: column '{LON}': {int(east.sum())} longitude(s) in (180, 360] deg "
              f"(0-360 convention, first at row {_first_row(east, row_offset)}); wrapped to (-180, 180]")
    bad = (h < HEIGHT_MIN_M) | (h > HEIGHT_MAX_M)
    if bad.any():
        raise InputError(f"height {float(h[bad][0])!r} m outside [{HEIGHT_MIN_M:g}, {HEIGHT_MAX_M:g}] (ECEF coordinates "
                         f"or a shifted column?)", source, H, _first_row(bad, row_offset))
    if all(c in df.columns for c in VEL):
        v = df[VEL].to_numpy(float)
        speed = np.linalg.norm(v, axis=1)
        bad = np.isfinite(speed) & (speed > SPEED_MAX_MPS)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            col = VEL[int(np.argmax(np.abs(v[k])))]
            raise InputError(f"speed {speed[k]:.4g} m/s above {SPEED_MAX_MPS:g} m/s (wrong units or column?)",
                             source, col, k + row_offset)
    return df
