"""Readers and writers for the KF-GINS / awesome-gins text formats (i2Nav-WHU KF-GINS, OB-GINS datasets).

All files are whitespace separated, no header. Layouts (KF-GINS ``src/fileio/*fileloader.h``):

IMU (``*.txt``, >= 7 columns)
    ``sow  dθx dθy dθz [rad]  dvx dvy dvz [m/s]`` — GPS seconds of week, increments over (t[k-1], t[k]] (stamped at
    the END of the interval), body frame forward-right-down. Extra columns (an odometer) are ignored. The file has
    no week: the reader takes it as an argument. Mean rates = increment / each row's own Δt (``t[k] - t[k-1]``, as
    KF-GINS integrates them: a 9 ms record among 6 ms ones holds 9 ms of motion); the first row, which has no
    previous stamp, uses the nominal interval (``1 / rate_hz``, default the median Δt). Gaps are reported.
GNSS (7 or 13 columns)
    7: ``sow  lat lon [deg]  h [m]  σN σE σD [m]``;
    13: ``sow  lat lon h  vN vE vD [m/s]  σN σE σD [m]  σvN σvE σvD [m/s]`` (KF-GINS reads σ from columns 7-9
    when there are 13). σD is the vertical sigma (``sigma_up_m``); vD -> ``vel_up_mps = -vD``.
Truth ``.nav`` (11 columns; 8 without attitude, 5 without velocity are read too)
    ``week  sow  lat lon [deg]  h [m]  vN vE vD [m/s]  roll pitch yaw [deg]`` — yaw is the heading (wrapped to
    [0, 360) on reading, written in (-180, 180]).

Time in fgnav is GPS seconds since 1980-01-06 (``t_s = week · 604800 + sow``). The IMU and GNSS writers use
``%.17g``, so that a write -> read round trip reproduces every value to the last bit; the ``.nav`` writer (truths,
the solution's track) fixed decimals as KF-GINS (:data:`NAV_DECIMALS`: 9, latitude and longitude 12), which keep
the time stamps to the last bit.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..constants import SECONDS_PER_WEEK
from ..rotations import wrap_180
from ..util import atomic_open
from .common import _cut_last_line, gps_seconds, gps_week_sow, numeric, read_csv_checked
from .textout import write_fixed_table

_FMT = "%.17g"


def _read_table(path: str | Path, widths: tuple[int, ...] | None = None, min_width: int | None = None):
    source = str(path)
    raw = _read_numbers(path)
    if raw is None:
        # not a plain table of numbers (or a cut last line): the text path finds what is wrong and names its
        # column and row (numeric()), or drops the cut line with a warning
        raw = read_csv_checked(path, sep=r"\s+", header=None, dtype=str)
    n = raw.shape[1]
    if widths is not None and n not in widths:
        raise S.InputError(f"expected {' or '.join(map(str, widths))} columns, found {n}", source, None, 0)
    if min_width is not None and n < min_width:
        raise S.InputError(f"expected at least {min_width} columns, found {n}", source, None, 0)
    raw.columns = [f"col{j}" for j in range(n)]
    return raw, source


def _read_numbers(path: str | Path) -> pd.DataFrame | None:
    """The fast path of :func:`_read_table`: numpy's C reader straight to one float64 block (a fifth of the
    memory of pandas' parser, values correctly rounded); None when the file is anything but a complete
    whitespace-separated table of numbers (the text path then reads it, with the same messages as always)."""
    path = Path(path)
    if path.suffix == ".zip" or not path.is_file():
        return None
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # numpy warns on an empty file
            x = np.loadtxt(path, ndmin=2, comments=None, dtype=float)
    except Exception:  # noqa: BLE001 (any failure: the text path reports it properly)
        return None
    if x.shape[0] == 0 or _cut_last_line(path, whitespace=True) is not None:
        return None
    return pd.DataFrame(x, copy=False)


def _own_dt(sow_s: np.ndarray, rate_hz: float | None) -> np.ndarray:
    """(n,) interval of each increment [s]: ``t[k] - t[k-1]``; the first row's is ``1 / rate_hz`` (default the
    median interval)."""
    d = np.diff(sow_s)
    nominal = (1.0 / rate_hz) if rate_hz else (float(np.median(d)) if d.size else 1.0)
    return np.r_[nominal, np.where(d > 0, d, nominal)]


def read_kfgins_imu(path: str | Path, week: int, rate_hz: float | None = None) -> pd.DataFrame:
    """KF-GINS IMU increments -> validated IMU DataFrame (mean rates, body FRD, GPS seconds).

    Parameters
    ----------
    path : IMU text file
    week : GPS week of the seconds of week in the file
    rate_hz : nominal IMU rate, used for the first row only (default: 1 / median Δt)
    """
    raw, source = _read_table(path, min_width=7)
    x = numeric(raw, [f"col{j}" for j in range(7)], source)
    if x.shape[0] < 2 and not rate_hz:
        raise S.InputError(f"{x.shape[0]} data row(s): increments need two rows (or rate_hz) to give the interval",
                           source, "col0")
    del raw
    # one (7, n) block, a row per column (the frame's own layout: no consolidation copy); Δt from the seconds of
    # week: GPS seconds (~1.4e9) as float64 resolve only ~0.24 µs
    cols = np.empty((7, x.shape[0]))
    cols[0] = gps_seconds(week, x[:, 0])
    dt = _own_dt(x[:, 0], rate_hz)
    for j in range(6):
        cols[1 + j] = x[:, 1 + j] / dt
    del x
    df = pd.DataFrame(cols.T, columns=[S.T, *S.GYRO, *S.ACC], copy=False)
    return S.validate_imu(df, source=source, check_units=True)


def write_kfgins_imu(path: str | Path, imu: pd.DataFrame, rate_hz: float | None = None) -> int:
    """Write an IMU DataFrame (mean rates) as KF-GINS increments; returns the GPS week of the first sample.

    Increments = rate × Δt with each row's own Δt, as :func:`read_kfgins_imu` reads them. Seconds of week are relative to the
    week of the first sample (they may exceed 604800 if the data cross a week boundary, as KF-GINS expects).
    """
    t = imu[S.T].to_numpy(float)
    week = int(gps_week_sow(t[0])[0])
    sow = t - week * SECONDS_PER_WEEK
    rates = imu[S.GYRO + S.ACC].to_numpy(float)
    with atomic_open(path, "w") as f:
        np.savetxt(f, np.column_stack([sow, rates * _own_dt(sow, rate_hz)[:, None]]), fmt=_FMT)
    return week


def read_kfgins_gnss(path: str | Path, week: int) -> pd.DataFrame:
    """KF-GINS GNSS file (7 or 13 columns) -> validated GNSS DataFrame."""
    raw, source = _read_table(path, widths=(7, 13))
    n = raw.shape[1]
    x = numeric(raw, list(raw.columns), source)
    df = pd.DataFrame({S.T: gps_seconds(week, x[:, 0]), S.LAT: x[:, 1], S.LON: x[:, 2], S.H: x[:, 3]})
    if n == 7:
        df["sigma_north_m"], df["sigma_east_m"], df["sigma_up_m"] = x[:, 4], x[:, 5], x[:, 6]
    else:
        df["sigma_north_m"], df["sigma_east_m"], df["sigma_up_m"] = x[:, 7], x[:, 8], x[:, 9]
        df["vel_north_mps"], df["vel_east_mps"], df["vel_up_mps"] = x[:, 4], x[:, 5], -x[:, 6]
        df["sigma_vel_north_mps"], df["sigma_vel_east_mps"], df["sigma_vel_up_mps"] = x[:, 10], x[:, 11], x[:, 12]
    return S.validate_gnss(df, source=source)


def write_kfgins_gnss(path: str | Path, gnss: pd.DataFrame, velocity: bool | None = None) -> int:
    """Write GNSS fixes in the 7-column layout, or the 13-column one when ``velocity`` (default: if the frame
    has velocity and velocity sigmas). Returns the GPS week the seconds of week refer to."""
    t = gnss[S.T].to_numpy(float)
    week = int(gps_week_sow(t[0])[0])
    sow = t - week * SECONDS_PER_WEEK
    has_vel = all(c in gnss for c in S.VEL + S.VEL_SIGMA)
    if velocity is None:
        velocity = has_vel
    if velocity and not has_vel:
        raise ValueError(f"13-column GNSS output needs the columns {S.VEL + S.VEL_SIGMA}")
    pos = gnss[[S.LAT, S.LON, S.H]].to_numpy(float)
    sig = gnss[S.POS_SIGMA].to_numpy(float)
    if velocity:
        v = gnss[S.VEL].to_numpy(float) * np.array([1.0, 1.0, -1.0])
        cols = [sow, pos, v, sig, gnss[S.VEL_SIGMA].to_numpy(float)]
    else:
        cols = [sow, pos, sig]
    with atomic_open(path, "w") as f:
        np.savetxt(f, np.column_stack(cols), fmt=_FMT)
    return week


def read_kfgins_nav(path: str | Path) -> pd.DataFrame:
    """KF-GINS truth ``.nav`` -> validated truth DataFrame. 11 columns (the KF-GINS layout), or a truth that lacks
    the attitude (8 columns: ``week sow lat lon h vN vE vD``) or the velocity too (5 columns): what is absent is
    not scored."""
    raw, source = _read_table(path, widths=(11, 8, 5))
    x = numeric(raw, list(raw.columns), source)
    df = pd.DataFrame({S.T: gps_seconds(x[:, 0], x[:, 1]), S.LAT: x[:, 2], S.LON: x[:, 3], S.H: x[:, 4]})
    if x.shape[1] >= 8:
        df["vel_north_mps"], df["vel_east_mps"], df["vel_up_mps"] = x[:, 5], x[:, 6], -x[:, 7]
    if x.shape[1] == 11:
        df["roll_deg"], df["pitch_deg"], df["heading_deg"] = x[:, 8], x[:, 9], np.mod(x[:, 10], 360.0)
    return S.validate_truth(df, source=source)


#: decimals of the ``.nav`` columns ``week sow lat lon h vN vE vD roll pitch yaw``: KF-GINS writes ``%-15.9lf``
#: (9 decimals) throughout; here the seconds of week, height, velocity and attitude keep those 9 (sow to 1 ns: the
#: GPS seconds ``week · 604800 + sow`` of any time after 1980-04-13 read back bit for bit, their double being
#: coarser than 1 ns), latitude and longitude 12 (1e-12 deg ≈ 0.1 µm, where 9 would be ≈ 0.1 mm)
NAV_DECIMALS = (0, 9, 12, 12, 9, 9, 9, 9, 9, 9, 9)


def write_kfgins_nav(path, truth) -> None:
    """Write a truth/solution (a DataFrame, or arrays by column name; needs velocity and attitude) as a KF-GINS
    ``.nav`` file: to ``path`` (atomically) or into an open text file. Fixed decimals per column
    (:data:`NAV_DECIMALS`, :func:`fgnav.io.textout.write_fixed_table`), each value to within half a unit of its
    last decimal."""
    missing = [c for c in S.VEL + S.ATT if c not in truth]
    if missing:
        raise ValueError(f".nav output needs the columns {missing}")
    week, sow = gps_week_sow(np.asarray(truth[S.T], float))
    vn, ve, vu = (np.asarray(truth[c], float) for c in S.VEL)
    roll, pitch, heading = (np.asarray(truth[c], float) for c in S.ATT)
    columns = [week, sow, *(np.asarray(truth[c], float) for c in (S.LAT, S.LON, S.H)), vn, ve, -vu, roll, pitch,
               wrap_180(heading)]
    if isinstance(path, (str, Path)):
        with atomic_open(path, "w") as f:
            write_fixed_table(f, columns, NAV_DECIMALS, " ")
    else:
        write_fixed_table(path, columns, NAV_DECIMALS, " ")
