"""Reader for the Honeywell HGuide n380 car drives shipped in the PyPI package ``onavdata`` 0.2.5.

Format and source
    ``site-packages/onavdata/data/HGuide n380/<drive>/n380-*.csv.zip``: zipped CSVs logged by the n380 (one
    row per 100 Hz navigation cycle, 1 Hz for ``n380-gnss-pvt``), read in place (never copied). Column names
    can carry leading tabs/spaces (stripped). ``n380-meta.toml`` beside the drives gives ``Rsensor2body`` (IMU
    frame -> n380 case frame) and the ``InsMode == 4`` filter onavdata applies.
Time
    ``SystemTov`` is the n380's system clock [s since power-on]; rows with ``SystemTov == -1`` are invalid and
    dropped. The GNSS file holds (``SystemTov``, ``GpsWeek``, ``GpsTov``) triples; a straight line
    ``t_gps = a·SystemTov + b`` fitted to them (residual ≈ 20 µs RMS, clock drift ≈ -18 ppm) maps every stream to
    GPS seconds since 1980-01-06. ``b`` (the GPS time of system time 0) is returned as ``t_display0_s``.
IMU
    ``n380-imu-nav``: ``DeltaTheta[0..2]`` [rad], ``DeltaVelocity[0..2]`` [m/s] per cycle, stamped at the end of the
    cycle. Mean rate = increment / Δt of the GPS-time stamps; the first row and the row after a lost record
    (Δt ≈ 2 cycles: the increment still spans one cycle, checked on both drives) use the median Δt. Rotated with
    the meta's ``Rsensor2body`` (``x_b = R @ x_sensor``) into the case frame, which is forward-right-down (at
    rest the body z axis reads ≈ -g). All rows from power-on are kept (the standstill before ``InsMode`` 4 is
    needed for alignment).
GNSS
    ``n380-gnss-pvt``: ``GnssLatitude/Longitude`` [rad], ellipsoidal height [m], ``GnssStdvLat/Lon/Alt`` [m] (north,
    east, vertical sigmas), NED velocity and its sigmas [m/s]. Extra columns ``gps_mode``, ``ins_mode``.
Truth
    The n380's own causal INS/GNSS solution (``n380-position``, ``-velocity``, ``-attitude``; lat/lon [rad], NED
    velocity, Euler roll/pitch/heading [rad] of the case frame), only where ``InsMode == 4``; its sigmas are
    kept as extra columns (``sigma_north_m`` ... ``sigma_heading_deg``). It refers to the IMU (case) point.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from .common import gps_seconds, numeric, rates_from_increments, read_csv_checked, validate_mapped, warn

#: drive short names -> folder names in onavdata 0.2.5
DRIVES = {
    "hill": "2021-04-27C-car-hill-drive",
    "stoplight": "2021-03-29-automotive-stoplight-to-stoplight",
}
#: the INS mode of a navigating n380 (the only rows onavdata keeps)
INS_MODE_NAVIGATING = 4
INVALID_SYSTEM_TIME = -1.0


def onavdata_dir() -> Path:
    """Folder ``onavdata/data/HGuide n380`` of the installed onavdata package."""
    import onavdata  # noqa: PLC0415 (optional dependency, imported only when the reader is used)

    return Path(onavdata.__file__).resolve().parent / "data" / "HGuide n380"


def drive_dir(drive: str = "hill", root: str | Path | None = None) -> Path:
    """Folder of an HGuide drive: ``drive`` is a short name (``hill``, ``stoplight``) or a folder name."""
    base = Path(root) if root is not None else onavdata_dir()
    name = DRIVES.get(drive, drive)
    path = base / name
    if not path.is_dir():
        raise ValueError(f"config key 'dataset.options.drive': unknown HGuide drive {drive!r}; "
                         f"choose one of {sorted(DRIVES)} (looked for {path})")
    return path


def _file(folder: Path, stem: str) -> Path:
    for cand in (folder / f"{stem}.csv.zip", folder / f"{stem}.csv"):
        if cand.is_file():
            return cand
    raise FileNotFoundError(f"{folder / stem}.csv(.zip) not found")


def read_meta(folder: Path) -> dict:
    """``n380-meta.toml`` (in the drive folder or its parent) as a dict."""
    for cand in (folder / "n380-meta.toml", folder.parent / "n380-meta.toml"):
        if cand.is_file():
            with open(cand, "rb") as fh:
                try:
                    meta = tomllib.load(fh)
                except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
                    raise S.InputError(f"not valid TOML: {err}", str(cand)) from None
            meta["_path"] = str(cand)
            return meta
    raise FileNotFoundError(f"n380-meta.toml not found beside {folder}")


def R_body_sensor(meta: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(R_b_sensor_gyro, R_b_sensor_acc)`` (3, 3) from the meta's ``[Rsensor2body]`` (``x_b = R @ x_sensor``)."""
    out = []
    for key in ("AngleRate", "Accel"):
        try:
            R = np.array(meta["Rsensor2body"][key], float)
        except (KeyError, TypeError, ValueError) as err:
            raise S.InputError(f"[Rsensor2body] {key}: missing or not a 3x3 matrix of numbers ({err!r})",
                               meta.get("_path", "n380-meta.toml"), f"Rsensor2body.{key}") from None
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise S.InputError(f"[Rsensor2body] {key}: needs a 3x3 matrix, got shape {R.shape}",
                               meta.get("_path", "n380-meta.toml"), f"Rsensor2body.{key}")
        out.append(R)
    return out[0], out[1]


@dataclass(frozen=True)
class ClockFit:
    """Straight-line map system time -> GPS time, ``t_gps = scale · t_sys + offset_s``."""
    scale: float
    offset_s: float
    residual_rms_s: float
    residual_max_s: float
    n_pairs: int

    def __call__(self, t_sys_s):
        return self.scale * np.asarray(t_sys_s, float) + self.offset_s


def fit_system_to_gps(t_sys_s: np.ndarray, t_gps_s: np.ndarray) -> ClockFit:
    """Least-squares line through (system time, GPS time) pairs [s]."""
    x = np.asarray(t_sys_s, float)
    y = np.asarray(t_gps_s, float)
    if x.size < 2:
        raise ValueError("need at least two (system time, GPS time) pairs to fit the clock")
    y0 = y[0]
    scale, off = np.polyfit(x, y - y0, 1)
    res = (y - y0) - (scale * x + off)
    return ClockFit(float(scale), float(off + y0), float(np.sqrt(np.mean(res**2))), float(np.max(np.abs(res))),
                    int(x.size))


@dataclass
class HGuideDrive:
    """The three streams of one drive plus the clock map and facts."""
    imu: pd.DataFrame
    gnss: pd.DataFrame
    truth: pd.DataFrame
    clock: ClockFit
    t_display0_s: float
    R_b_sensor: np.ndarray
    info: dict = field(default_factory=dict)


def _read(folder: Path, stem: str) -> tuple[pd.DataFrame, str]:
    path = _file(folder, stem)
    return read_csv_checked(path, skipinitialspace=True), str(path)


def read_gnss_pvt(folder: Path, clock: ClockFit | None = None) -> tuple[pd.DataFrame, ClockFit]:
    """GNSS fixes from ``n380-gnss-pvt``; fits the system->GPS clock map unless one is given."""
    raw, src = _read(folder, "n380-gnss-pvt")
    cols = ["SystemTov", "GpsWeek", "GpsTov", "GnssLatitude", "GnssLongitude", "GnssAltitudeAboveEllipsoid",
            "GnssStdvLat", "GnssStdvLon", "GnssStdvAlt", "GnssVelocityN", "GnssVelocityE", "GnssVelocityD",
            "GnssStdvN", "GnssStdvE", "GnssStdvD"]
    file_rows = np.arange(len(raw)) + 1
    keep = raw["SystemTov"].to_numpy() != INVALID_SYSTEM_TIME if "SystemTov" in raw else np.ones(len(raw), bool)
    x = numeric(raw.loc[keep], cols, src, file_rows=file_rows[keep])
    rows = file_rows[keep]
    t_sys = x[:, 0]
    t_gps_file = gps_seconds(x[:, 1], x[:, 2])
    if clock is None:
        if t_sys.size < 2:
            raise S.InputError(f"{t_sys.size} valid row(s): the clock fit needs two (SystemTov, GpsWeek, GpsTov) "
                               f"rows", src, "SystemTov")
        clock = fit_system_to_gps(t_sys, t_gps_file)
    df = pd.DataFrame({
        S.T: clock(t_sys),
        S.LAT: np.degrees(x[:, 3]), S.LON: np.degrees(x[:, 4]), S.H: x[:, 5],
        "sigma_north_m": x[:, 6], "sigma_east_m": x[:, 7], "sigma_up_m": x[:, 8],
        "vel_north_mps": x[:, 9], "vel_east_mps": x[:, 10], "vel_up_mps": -x[:, 11],
        "sigma_vel_north_mps": x[:, 12], "sigma_vel_east_mps": x[:, 13], "sigma_vel_up_mps": x[:, 14],
    })
    for raw_col, col in (("InsGnssBIT.GpsMode", "gps_mode"), ("InsGnssBIT.InsMode", "ins_mode")):
        if raw_col in raw:
            df[col] = numeric(raw.loc[keep], [raw_col], src, file_rows=rows)[:, 0].astype(int)
    df["t_gps_file_s"] = t_gps_file
    return validate_mapped(S.validate_gnss, df, src, rows), clock


def read_imu(folder: Path, clock: ClockFit, meta: dict) -> pd.DataFrame:
    """IMU mean rates (body = n380 case frame, FRD) from ``n380-imu-nav``, every valid row from power-on."""
    raw, src = _read(folder, "n380-imu-nav")
    inc_cols = [f"DeltaTheta[{i}]" for i in range(3)] + [f"DeltaVelocity[{i}]" for i in range(3)]
    file_rows = np.arange(len(raw)) + 1
    keep = raw["SystemTov"].to_numpy() != INVALID_SYSTEM_TIME if "SystemTov" in raw else np.ones(len(raw), bool)
    x = numeric(raw.loc[keep], ["SystemTov", *inc_cols], src, file_rows=file_rows[keep])
    rows = file_rows[keep]
    if x.shape[0] < 2:
        raise S.InputError(f"{x.shape[0]} valid data row(s): increments need two rows to give the interval", src,
                           "SystemTov")
    t = clock(x[:, 0])
    # Δt on the GPS clock from system-time differences (GPS seconds ~1.3e9 as float64 resolve only ~0.24 µs)
    rates, _ = rates_from_increments(clock.scale * (x[:, 0] - x[0, 0]), x[:, 1:])
    R_g, R_a = R_body_sensor(meta)
    gyro_b = rates[:, :3] @ R_g.T   # x_b = R_b_sensor @ x_sensor, row-wise
    acc_b = rates[:, 3:] @ R_a.T
    df = pd.DataFrame({S.T: t})
    for j, c in enumerate(S.GYRO):
        df[c] = gyro_b[:, j]
    for j, c in enumerate(S.ACC):
        df[c] = acc_b[:, j]
    if "InsGnssBIT.InsMode" in raw:
        df["ins_mode"] = numeric(raw.loc[keep], ["InsGnssBIT.InsMode"], src, file_rows=rows)[:, 0].astype(int)
    return validate_mapped(partial(S.validate_imu, check_units=True), df, src, rows)


def read_truth(folder: Path, clock: ClockFit) -> pd.DataFrame:
    """The n380's INS solution where ``InsMode == 4`` (position, NED velocity, attitude and their sigmas)."""
    parts = []
    for stem, cols in (("n380-position", ["SystemTov", "Latitude", "Longitude", "AltitudeAboveEllipsoid",
                                          "StdvNED[0]", "StdvNED[1]", "StdvNED[2]"]),
                       ("n380-velocity", ["SystemTov", "VelocityNED[0]", "VelocityNED[1]", "VelocityNED[2]",
                                          "VelocityStdvNED[0]", "VelocityStdvNED[1]", "VelocityStdvNED[2]"]),
                       ("n380-attitude", ["SystemTov", "EulerAttitude[0]", "EulerAttitude[1]", "EulerAttitude[2]",
                                          "EulerAttitudeStdv[0]", "EulerAttitudeStdv[1]",
                                          "EulerAttitudeStdv[2]"])):
        raw, src = _read(folder, stem)
        rows = np.arange(len(raw)) + 1
        mode = numeric(raw, ["InsGnssBIT.InsMode"], src, row_offset=1)[:, 0]
        keep = (raw["SystemTov"].to_numpy() != INVALID_SYSTEM_TIME) & (mode == INS_MODE_NAVIGATING)
        x = numeric(raw.loc[keep], cols, src, file_rows=rows[keep])
        parts.append((pd.DataFrame(x, columns=[f"c{j}" for j in range(len(cols))]).assign(row=rows[keep]), src))
    (p_df, src_p), (v_df, src_v), (a_df, src_a) = parts
    # the files can differ by a row (the stoplight velocity file is one row short): join on the system time
    merged = p_df.merge(v_df, on="c0", suffixes=("", "_v")).merge(a_df, on="c0", suffixes=("", "_a"))
    n_lost = len(p_df) - len(merged)
    if n_lost:
        warn(f"{src_p}: {n_lost} navigating row(s) without a matching velocity/attitude row dropped")
    p = merged[[f"c{j}" for j in range(7)]].to_numpy()
    v = merged[["c0"] + [f"c{j}_v" for j in range(1, 7)]].to_numpy()
    a = merged[["c0"] + [f"c{j}_a" for j in range(1, 7)]].to_numpy()
    file_rows = merged["row"].to_numpy()
    df = pd.DataFrame({
        S.T: clock(p[:, 0]),
        S.LAT: np.degrees(p[:, 1]), S.LON: np.degrees(p[:, 2]), S.H: p[:, 3],
        "vel_north_mps": v[:, 1], "vel_east_mps": v[:, 2], "vel_up_mps": -v[:, 3],
        "roll_deg": np.degrees(a[:, 1]), "pitch_deg": np.degrees(a[:, 2]),
        "heading_deg": np.mod(np.degrees(a[:, 3]), 360.0),
        "sigma_north_m": p[:, 4], "sigma_east_m": p[:, 5], "sigma_up_m": p[:, 6],
        "sigma_vel_north_mps": v[:, 4], "sigma_vel_east_mps": v[:, 5], "sigma_vel_up_mps": v[:, 6],
        "sigma_roll_deg": np.degrees(a[:, 4]), "sigma_pitch_deg": np.degrees(a[:, 5]),
        "sigma_heading_deg": np.degrees(a[:, 6]),
    })
    return validate_mapped(S.validate_truth, df, src_p, file_rows)


def read_hguide(drive: str = "hill", root: str | Path | None = None) -> HGuideDrive:
    """Read one HGuide n380 drive: IMU (all valid rows), GNSS fixes, the n380 INS solution as truth.

    Parameters
    ----------
    drive : ``hill`` (default), ``stoplight`` or a folder name under ``root``
    root : folder holding the drive folders and ``n380-meta.toml`` (default: the installed onavdata's)
    """
    folder = drive_dir(drive, root)
    meta = read_meta(folder)
    gnss, clock = read_gnss_pvt(folder)
    imu = read_imu(folder, clock, meta)
    truth = read_truth(folder, clock)
    t0 = clock.offset_s
    ins4 = imu.loc[imu["ins_mode"] == INS_MODE_NAVIGATING, S.T] if "ins_mode" in imu else imu[S.T]
    info = {
        "folder": str(folder), "meta_file": meta["_path"],
        "clock_scale": clock.scale, "clock_residual_rms_s": clock.residual_rms_s,
        "clock_residual_max_s": clock.residual_max_s, "clock_pairs": clock.n_pairs,
        "t_ins_mode4_system_s": float(ins4.iloc[0] - t0) if len(ins4) else float("nan"),
        "gps_week": int(gnss["t_gps_file_s"].iloc[0] // 604800),
    }
    return HGuideDrive(imu=imu, gnss=gnss, truth=truth, clock=clock, t_display0_s=t0,
                       R_b_sensor=R_body_sensor(meta)[1], info=info)
