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
        raise InputError(f"duplicate time stamp {t[dup[0] + 1]!r}", source, T, int(dup[0]) + 1 + row_offset)
    back = np.flatnonzero(d < 0)
    if back.size:
        k = int(back[0]) + 1
        raise InputError(f"time goes backwards ({t[k - 1]!r} -> {t[k]!r})", source, T, k + row_offset)


def _check_positive(df: pd.DataFrame, cols, source: str, row_offset: int) -> None:
    for col in cols:
        if col not in df.columns:
            continue
        v = df[col].to_numpy(float)
        bad = np.flatnonzero(np.isfinite(v) & (v <= 0))
        if bad.size:
            raise InputError(f"standard deviation must be > 0, got {v[bad[0]]!r}", source, col,
                             int(bad[0]) + row_offset)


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


def check_imu_for_run(imu: pd.DataFrame, source: str = "IMU", max_bridge_s: float = IMU_BRIDGE_MAX_S) -> list[Gap]:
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
    return gaps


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
    if check_units:
        from .io.checks import check_imu_rates, check_imu_units  # noqa: PLC0415 (io.checks imports this module)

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


def validate_gnss(df: pd.DataFrame, source: str = "", row_offset: int = 0, check_units: bool = True) -> pd.DataFrame:
    """Validate a GNSS-fix DataFrame (position, positive sigmas, optional velocity).

    ``check_units``: the plausibility checks of :func:`fgnav.io.checks.check_positions` (radians given as degrees,
    0-360 longitudes wrapped with a warning, implausible heights and speeds).
    """
    df = df.reset_index(drop=True)
    _check_columns(df, GNSS_REQUIRED, GNSS_OPTIONAL, source, row_offset)
    _check_time(df[T].to_numpy(float), source, row_offset)
    _check_positive(df, POS_SIGMA + VEL_SIGMA + [HACC], source, row_offset)
    lat = df[LAT].to_numpy(float)
    bad = np.flatnonzero(np.abs(lat) > 90.0)
    if bad.size:
        raise InputError(f"latitude {lat[bad[0]]!r} deg outside [-90, 90] (radians given as degrees?)", source, LAT,
                         int(bad[0]) + row_offset)
    has_vel = [c for c in VEL if c in df.columns]
    if has_vel and len(has_vel) != 3:
        raise InputError(f"velocity needs all of {VEL}", source, has_vel[0])
    if check_units:
        from .io.checks import check_positions  # noqa: PLC0415 (io.checks imports this module)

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


def validate_truth(df: pd.DataFrame, source: str = "", row_offset: int = 0, check_units: bool = True) -> pd.DataFrame:
    """Validate a truth/reference DataFrame (``check_units``: as :func:`validate_gnss`)."""
    df = df.reset_index(drop=True)
    _check_columns(df, TRUTH_REQUIRED, TRUTH_OPTIONAL, source, row_offset)
    _check_time(df[T].to_numpy(float), source, row_offset)
    if check_units:
        from .io.checks import check_positions  # noqa: PLC0415 (io.checks imports this module)

        df = check_positions(df, source, row_offset)
    return df
