"""``fgnav inspect PATH[=FORMAT]... [--write-config FILE]``: look at a user's files and write a starter config.

For each file the format is guessed (``.pos`` RTKLIB, ``$``-lines NMEA, ``Fix,``/``UncalAccel,`` GnssLogger, a
bag, ``.nav`` KF-GINS truth, a CSV by its header) or given (``imu.txt=kfgins`` with ``--week``). The IMU and GNSS
streams are read with the ``kind = "files"`` readers (:mod:`fgnav.datasets.files`) and reported: rate, gaps, span,
clock overlap, unit checks, standstills (GNSS speed < 0.05 m/s for 2 s, else the quietest IMU windows), noise of the
quietest standstill (the std of 1-s means × √1 s, which keeps engine vibration; the Allan deviation at τ = 1 s when
the standstill lasts ≥ 10 s), the grade it suggests, and two estimates a user rarely knows:

- the sensor-to-body rotation: roll/pitch level the mean specific force of the standstills onto −z (body down);
  the yaw is the 2-D rotation that best maps the levelled horizontal specific force onto the GNSS along-track and
  centripetal accelerations while driving (orthogonal Procrustes, Umeyama 1991 in 2-D);
- the IMU time offset: the lag that maximises the cross-correlation of the levelled gyro yaw rate with the GNSS
  course rate (parabolic peak interpolation).

``--write-config`` writes a ``kind = "files"`` TOML that ``fgnav run`` accepts as it is.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from . import schema as S
from .rotations import euler_to_R

#: standstill: GNSS speed below this for at least STILL_MIN_S [m/s], [s]
STILL_SPEED_MPS, STILL_MIN_S = 0.05, 2.0
#: driving samples used for the yaw of the mounting: speed above this [m/s]
DRIVE_SPEED_MPS = 2.0
#: largest IMU time offset searched [s]
MAX_LAG_S = 1.0
#: Allan deviation only from standstills at least this long [s]; noise only from standstills this long [s]
ALLAN_MIN_S, NOISE_MIN_S = 10.0, 5.0
#: the time offset goes into the config only if the two halves of the drive agree within this [s]
OFFSET_AGREE_S = 0.05
#: grades by the measured gyro noise density [deg/√h] (upper bounds; vibration included)
GRADES = ((0.01, "navigation"), (0.3, "tactical"), (1.5, "industrial MEMS"), (np.inf, "consumer MEMS"))
#: in-run bias and turn-on sigmas per grade: gyro [deg/h], acc [mg], gyro turn-on [deg/h], acc turn-on [mg]
GRADE_BIAS = {"navigation": (0.01, 0.025, 0.1, 0.1), "tactical": (1.0, 0.1, 100.0, 5.0),
              "industrial MEMS": (20.0, 0.1, 500.0, 20.0), "consumer MEMS": (100.0, 0.1, 1000.0, 30.0)}
#: fixes better than this are RTK [m]; a MEMS IMU with vibration cannot follow them that tightly, the floors below
#: (measured on the Boulder car: re-initialisations with 0.05 m / 0.02 m/s, none with these) [m], [m/s]
RTK_SIGMA_M, RTK_POS_FLOOR_M, RTK_VEL_FLOOR_MPS = 0.05, 0.2, 0.1


@dataclass
class Stream:
    role: str
    table: dict
    df: pd.DataFrame | None = None
    notes: list[str] = field(default_factory=list)


# ------------------------------------------------------------------------------------------------ format guesses
#: first fields of GnssLogger records
GNSSLOGGER_RECORDS = ("Fix", "UncalAccel", "UncalGyro", "UncalMag", "Accel", "Gyro", "Mag", "Raw", "Status")


def _first_line(path: Path) -> str:
    """The first line that is not empty and not a comment (a GnssLogger ``# Version`` header line counts)."""
    with open(path, encoding="utf-8", errors="replace") as f:
        for line in f:
            if (line.strip() and not line.startswith("#")) or line.startswith("# Version"):
                return line.strip()
    return ""


def _pick(cols: list[str], *needles: str) -> str | None:
    """The first column whose lower-case name contains every needle."""
    for c in cols:
        low = c.lower()
        if all(n in low for n in needles):
            return c
    return None


def _axis(cols: list[str], stem: str, axis: str) -> str | None:
    """The ``stem`` column of ``axis``: the axis is a token of the name (``gyro_y_rps``) or its last letter (``gyroY``)."""
    for c in cols:
        low = c.lower()
        tokens = re.split(r"[^a-z0-9]+", low)
        if stem in low and (axis in tokens or re.sub(r"[^a-z]", "", low).endswith(axis)):
            return c
    return None


def _csv_tables(path: Path) -> list[Stream]:
    cols = list(pd.read_csv(path, nrows=0).columns)
    t = _pick(cols, "time") or _pick(cols, "gps") or _pick(cols, "stamp") or _pick(cols, "t") or cols[0]
    gyro = [_axis(cols, "gyr", a) for a in "xyz"]
    acc = [_axis(cols, "acc", a) for a in "xyz"]
    if all(gyro) and all(acc):
        units = {"gyro_unit": "deg/s" if "deg" in gyro[0].lower() else "rad/s",
                 "acc_unit": "g" if gyro and acc[0].lower().endswith("_g") else "m/s2"}
        cmap = {"t": t, **{f"gyro_{a}": g for a, g in zip("xyz", gyro)}, **{f"acc_{a}": c for a, c in zip("xyz", acc)}}
        return [Stream("imu", {"format": "csv", "columns": cmap, **units})]
    lat, lon, h = _pick(cols, "lat"), _pick(cols, "lon"), _pick(cols, "h") or _pick(cols, "alt")
    if lat and lon and h:
        return [Stream("gnss", {"format": "csv", "columns": {"t": t, "lat": lat, "lon": lon, "h": h}})]
    raise ValueError(f"{path}: cannot tell what this CSV holds (no gyro/acc x y z or lat/lon/h columns in {cols}); "
                     f"write the [dataset.*] table by hand (README, 'Your own drive')")


def guess(path: Path, fmt: str | None = None) -> list[Stream]:
    """The streams a file holds, with its format (guessed unless ``fmt``)."""
    suffix = path.suffix.lower()
    if fmt is None:
        if path.is_dir() and (path / "metadata.yaml").is_file() or suffix == ".bag":
            fmt = "rosbag"
        elif suffix == ".pos":
            fmt = "rtklib-pos"
        elif suffix == ".nav":
            fmt = "kfgins-nav"
        elif suffix == ".csv":
            fmt = "csv"
        elif path.is_file():
            first = _first_line(path)
            if first.startswith("$"):
                fmt = "nmea"
            elif first.startswith("# Version") or first.split(",")[0] in GNSSLOGGER_RECORDS:
                fmt = "gnsslogger"
        if fmt is None:
            raise ValueError(f"{path}: cannot guess the format; give it as PATH=FORMAT (one of kfgins, csv, "
                             f"rtklib-pos, nmea, rosbag, gnsslogger, kfgins-nav)")
    roles = {"rosbag": ("imu", "gnss"), "gnsslogger": ("imu", "gnss"), "kfgins-nav": ("truth",),
             "rtklib-pos": ("gnss",), "nmea": ("gnss",), "kfgins": ("imu",), "csv": ()}.get(fmt)
    if roles is None:
        raise ValueError(f"{path}: format {fmt!r} is not one fgnav inspect reads; choose one of kfgins, csv, "
                         f"rtklib-pos, nmea, rosbag, gnsslogger, kfgins-nav")
    if fmt == "csv":
        found = _csv_tables(path)
        for st in found:
            st.table["path"] = str(path)
        return found
    return [Stream(r, {"path": str(path), "format": fmt}) for r in roles]


# ------------------------------------------------------------------------------------------------ analysis
def _span(df) -> tuple[float, float]:
    return float(df[S.T].iloc[0]), float(df[S.T].iloc[-1])


def _gaps(t: np.ndarray) -> tuple[int, float]:
    d = np.diff(t)
    long = d > S.IMU_GAP_FACTOR * np.median(d)
    return int(long.sum()), float(d.max()) if d.size else 0.0


def _gnss_speed(gnss) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, v_north, v_east) of the fixes: their velocity, or differences of the positions."""
    t = gnss[S.T].to_numpy()
    if S.VEL[0] in gnss:
        return t, gnss[S.VEL[0]].to_numpy(), gnss[S.VEL[1]].to_numpy()
    lat = np.radians(gnss[S.LAT].to_numpy())
    n = np.gradient(lat * 6.371e6, t)
    e = np.gradient(np.radians(gnss[S.LON].to_numpy()) * 6.371e6 * np.cos(lat), t)
    return t, n, e


def standstills(gnss) -> list[tuple[float, float]]:
    """[(t_start, t_end)] where the GNSS speed stays below STILL_SPEED_MPS for STILL_MIN_S or longer."""
    t, vn, ve = _gnss_speed(gnss)
    still = np.hypot(vn, ve) < STILL_SPEED_MPS
    out, k = [], 0
    while k < still.size:
        if still[k]:
            j = k
            while j + 1 < still.size and still[j + 1]:
                j += 1
            if t[j] - t[k] >= STILL_MIN_S:
                out.append((float(t[k]), float(t[j])))
            k = j + 1
        else:
            k += 1
    return out


def allan_deviation(x: np.ndarray, dt_s: float, tau_s: float) -> np.ndarray:
    """Overlapping Allan deviation (IEEE Std 952 eq. C.7 on rate samples) of each column of ``x`` (n, k) at τ."""
    m = max(1, int(round(tau_s / dt_s)))
    c = np.cumsum(np.vstack([np.zeros(x.shape[1]), x]), axis=0) * dt_s     # integrated rate
    d = c[2 * m:] - 2 * c[m:-m] + c[:-2 * m]
    return np.sqrt(0.5 * np.mean(d ** 2, axis=0)) / (m * dt_s)


def noise(imu, window: tuple[float, float]) -> dict:
    """Noise densities of one standstill: gyro [deg/√h], accelerometer [m/s/√h], and their means."""
    t = imu[S.T].to_numpy()
    sel = (t >= window[0]) & (t <= window[1])
    g, a = imu.loc[sel, S.GYRO].to_numpy(), imu.loc[sel, S.ACC].to_numpy()
    dt = float(np.median(np.diff(t[sel])))
    n1 = max(1, int(round(1.0 / dt)))
    k = (len(g) // n1) * n1
    mean_std_g = g[:k].reshape(-1, n1, 3).mean(axis=1).std(axis=0) if k >= 2 * n1 else np.full(3, np.nan)
    mean_std_a = a[:k].reshape(-1, n1, 3).mean(axis=1).std(axis=0) if k >= 2 * n1 else np.full(3, np.nan)
    if window[1] - window[0] >= ALLAN_MIN_S:
        sg, sa, how = allan_deviation(g, dt, 1.0), allan_deviation(a, dt, 1.0), "Allan deviation at tau = 1 s"
    else:
        sg, sa, how = mean_std_g, mean_std_a, "std of 1-s means"
    # white-noise density N = σ(τ) √τ at τ = 1 s: rad/s/√Hz -> deg/√h (× 180/π × 60), m/s²/√Hz -> m/s/√h (× 60)
    return {"gyro_arw_deg_rthr": np.degrees(sg) * 60.0, "acc_vrw_mps_rthr": sa * 60.0, "how": how,
            "gyro_mean_radps": g.mean(axis=0), "acc_mean_mps2": a.mean(axis=0),
            "window_std_gyro_radps": float(np.max(g.std(axis=0))), "window_std_acc_mps2": float(np.max(a.std(axis=0))),
            "mean1s_std_gyro_radps": float(np.nanmax(mean_std_g)), "mean1s_std_acc_mps2": float(np.nanmax(mean_std_a))}


def grade_of(gyro_arw_deg_rthr: float) -> str:
    return next(name for bound, name in GRADES if gyro_arw_deg_rthr < bound)


def level_rotation(f_sensor: np.ndarray) -> np.ndarray:
    """``R_level_sensor`` (3, 3), no yaw, that turns the at-rest specific force ``f_sensor`` (3,) onto −z (up is −z
    in FRD): accelerometer levelling, roll = atan2(−f_y, −f_z), pitch = atan2(f_x, √(f_y² + f_z²)) (Groves eq. 5.101)."""
    fx, fy, fz = f_sensor
    return euler_to_R(np.arctan2(-fy, -fz), np.arctan2(fx, np.hypot(fy, fz)), 0.0)


def mount_yaw(imu, gnss, R_level: np.ndarray) -> float | None:
    """Yaw ψ [rad] of the body about the levelled sensor (``R_b_sensor = Rz(ψ) R_level``), from the horizontal
    specific force while driving against the GNSS along-track and centripetal accelerations (FRD: right positive)."""
    t, vn, ve = _gnss_speed(gnss)
    speed = np.hypot(vn, ve)
    drive = speed > DRIVE_SPEED_MPS
    if drive.sum() < 20:
        return None
    a_body = np.c_[np.gradient(speed, t), speed * np.gradient(np.unwrap(np.arctan2(ve, vn)), t)][drive]
    ti = imu[S.T].to_numpy()
    n = max(1, int(round(float(np.median(np.diff(t))) / float(np.median(np.diff(ti))))))
    f_l = pd.DataFrame(imu[S.ACC].to_numpy() @ R_level.T).rolling(n, center=True, min_periods=1).mean().to_numpy()
    b = np.c_[np.interp(t, ti, f_l[:, 0]), np.interp(t, ti, f_l[:, 1])][drive]
    # 2-D orthogonal Procrustes: a ≈ R(ψ) b with ψ = atan2(Σ b × a, Σ b · a)
    return float(np.arctan2(np.sum(b[:, 0] * a_body[:, 1] - b[:, 1] * a_body[:, 0]), np.sum(b * a_body)))


def _lag_s(grid, c, ti, yaw, dt) -> float:
    """The lag [s] maximising Σ c(t) yaw(t + lag) over ``grid`` (parabolic interpolation of the peak)."""
    lags = np.arange(-int(MAX_LAG_S / dt), int(MAX_LAG_S / dt) + 1)
    score = np.array([np.dot(c, np.interp(grid + k * dt, ti, yaw)) for k in lags])
    j = int(np.argmax(score))
    frac = 0.0
    if 0 < j < len(lags) - 1:
        y0, y1, y2 = score[j - 1:j + 2]
        frac = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
    return float((lags[j] + frac) * dt)


def time_offset(imu, gnss, R_b_sensor: np.ndarray) -> tuple[float, float] | None:
    """IMU time offset [s] to add to the IMU stamps, and the estimates of the two halves of the drive apart [s]
    (gyro yaw rate vs GNSS course rate; None without turns). The IMU sample at t + lag matches the GNSS at t: the
    IMU stamps are late by the lag, so the offset is −lag."""
    t, vn, ve = _gnss_speed(gnss)
    ok = np.hypot(vn, ve) > DRIVE_SPEED_MPS
    if ok.sum() < 20:
        return None
    course_rate = np.gradient(np.unwrap(np.arctan2(ve, vn)), t)
    course_rate[~ok] = 0.0
    ti = imu[S.T].to_numpy()
    dt = float(np.median(np.diff(ti)))
    grid = np.arange(max(t[0], ti[0]) + MAX_LAG_S, min(t[-1], ti[-1]) - MAX_LAG_S, dt)
    yaw = (imu[S.GYRO].to_numpy() @ R_b_sensor.T)[:, 2]    # FRD z is down: +ω_z turns the heading clockwise
    c = np.interp(grid, t, course_rate)
    half = grid.size // 2
    lag = _lag_s(grid, c, ti, yaw, dt)
    spread = abs(_lag_s(grid[:half], c[:half], ti, yaw, dt) - _lag_s(grid[half:], c[half:], ti, yaw, dt))
    return -lag, spread
