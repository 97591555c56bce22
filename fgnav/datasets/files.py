"""``[dataset] kind = "files"``: a user's own drive, one table per stream.

```toml
[dataset]
name = "mydrive"
kind = "files"
[dataset.imu]
path = "imu.csv"                 # relative to the config file
format = "csv"                   # kfgins | csv | rosbag | gnsslogger | hguide | kitti
columns = { t = "time", gyro_x = "gx", gyro_y = "gy", gyro_z = "gz", acc_x = "ax", acc_y = "ay", acc_z = "az" }
time = "gpst-unix"               # fgnav.io.timebase.KINDS; with week / date / clock_offset_s / time_scale
gyro_unit = "rad/s"              # or "deg/s"
acc_unit = "m/s2"                # or "g"
values = "rates"                 # or "increments"
euler_b_sensor_deg = [180, -6.79, 185.35]   # or R_b_sensor = [[...], [...], [...]]
time_offset_s = -0.125
[dataset.gnss]
path = "fixes.pos"
format = "rtklib-pos"            # rtklib-pos | kfgins | nmea | csv | rosbag | gnsslogger | hguide | kitti
lever_arm_b_m = [0.0, -0.05, 0.0]
[dataset.truth]                  # optional; rtklib-pos | kfgins-nav | nmea | csv | rosbag | hguide
path = "fixes.pos"
format = "rtklib-pos"
# (a truth from a bag's nav_msgs/Odometry pose: format = "rosbag", origin_llh = [lat_deg, lon_deg, h_m] of its
#  ENU frame; positions only)
[dataset.odometer]               # optional wheel speed (used when aiding.odometer.use); csv | rosbag
path = "wheels.csv"
format = "csv"
columns = { t = "time", speed = "v_fwd" }   # signed forward speed [m/s]
time = "gpst-unix"
```

Rotation convention: ``R_b_sensor`` takes sensor axes to the body frame FRD (``v_b = R_b_sensor @ v_sensor``);
``euler_b_sensor_deg = [roll, pitch, yaw]`` are the z-y-x Euler angles of ``R_b_sensor`` (the same convention as
the attitude: ``R_b_sensor = Rz(yaw) Ry(pitch) Rx(roll)``). Formats already in body axes default to the identity;
``rosbag`` defaults to ``diag(1, -1, -1)`` (ROS forward-left-up) and to ``time = "unix-utc"`` (header stamps);
``topic`` picks the bag topic (default: the only one of the message type), ``velocity_topic`` a TwistStamped.
An odometer from a bag is a ``nav_msgs/Odometry`` topic (``twist.twist.linear.x``) or, stated by ``topic``, a
``geometry_msgs/TwistStamped`` in the vehicle frame (``twist.linear.x``); see :mod:`fgnav.io.rosbag`.
GNSS without sigmas (csv without ``sigma_*`` columns, NMEA without GST) gets ``sigma_h_m`` / ``sigma_v_m`` (defaults
:data:`DEFAULT_SIGMA_H_M`, :data:`DEFAULT_SIGMA_V_M`) and a warning unless they are stated.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..config import ConfigError, DatasetConfig
from ..io import csvmap, kfgins, rtklib
from ..io.common import warn
from ..io.timebase import KINDS as TIME_KINDS
from ..io.timebase import TimeBase, to_gps_seconds
from ..rotations import euler_to_R
from ..types import Dataset

#: per-axis horizontal / vertical sigma given to fixes that carry none [m] (a single-point receiver's scale)
DEFAULT_SIGMA_H_M = 3.0
DEFAULT_SIGMA_V_M = 5.0

FORMATS = {
    "imu": ("kfgins", "csv", "rosbag", "gnsslogger", "hguide", "kitti"),
    "gnss": ("rtklib-pos", "kfgins", "nmea", "csv", "rosbag", "gnsslogger", "hguide", "kitti"),
    "truth": ("rtklib-pos", "kfgins-nav", "nmea", "csv", "rosbag", "hguide"),
    "odometer": ("csv", "rosbag"),
}
#: formats whose IMU and GNSS streams, read from the same log, carry one clock (an integrated GNSS/INS unit's
#: output or a format that stamps both in GPS time: KF-GINS text, HGuide n380 CSV, KITTI OXTS)
ONE_CLOCK_FORMATS = ("kfgins", "hguide", "kitti")
_COMMON = {"path": None, "format": None, "columns": {}, "topic": None, "time": "gps", "week": None, "date": None,
           "clock_offset_s": 0.0, "time_scale": 1.0, "time_offset_s": 0.0}
_ALLOWED = {
    "imu": {**_COMMON, "gyro_unit": "rad/s", "acc_unit": "m/s2", "values": "rates", "R_b_sensor": None,
            "euler_b_sensor_deg": None, "rate_hz": None},
    "gnss": {**_COMMON, "lever_arm_b_m": None, "sigma_h_m": None, "sigma_v_m": None, "velocity_topic": None},
    "truth": {**_COMMON, "lever_arm_b_m": None, "origin_llh": None},
    "odometer": dict(_COMMON),
}


def _stream_options(stream: str, table: dict) -> dict:
    """The table over the defaults; unknown keys, a missing path/format and unknown formats name the key."""
    key = f"dataset.{stream}"
    unknown = sorted(set(table) - set(_ALLOWED[stream]))
    if unknown:
        raise ConfigError(f"config key '{key}.{unknown[0]}': unknown; allowed: {sorted(_ALLOWED[stream])}")
    opt = {**_ALLOWED[stream], **table}
    if opt["format"] == "rosbag" and "time" not in table:
        opt["time"] = "unix-utc"                     # ROS header stamps are Unix time
    for k in ("path", "format"):
        if not isinstance(opt[k], str):
            raise ConfigError(f"config key '{key}.{k}': required (a string) for dataset kind 'files'")
    if opt["format"] not in FORMATS[stream]:
        raise ConfigError(f"config key '{key}.format': unknown format {opt['format']!r} for this stream; choose one "
                          f"of {list(FORMATS[stream])}")
    if opt["time"] not in TIME_KINDS:
        raise ConfigError(f"config key '{key}.time': unknown time base {opt['time']!r}; choose one of "
                          f"{list(TIME_KINDS)}")
    if not isinstance(opt["columns"], dict):
        raise ConfigError(f"config key '{key}.columns': must be a table {{ t = \"...\", ... }}")
    return opt


def _number(opt: dict, key: str, stream: str, positive: bool = False):
    v = opt[key]
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or (positive and v <= 0):
        raise ConfigError(f"config key 'dataset.{stream}.{key}': must be a finite number{' > 0' if positive else ''}"
                          f", got {v!r}")
    return float(v)


def _vector(opt: dict, key: str, stream: str, shape: tuple) -> np.ndarray | None:
    v = opt[key]
    if v is None:
        return None
    try:
        a = np.asarray(v, float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != shape or not np.all(np.isfinite(a)):
        raise ConfigError(f"config key 'dataset.{stream}.{key}': needs {'x'.join(map(str, shape))} finite numbers, "
                          f"got {v!r}")
    return a


def _time_base(opt: dict, stream: str) -> TimeBase:
    week = _number(opt, "week", stream)
    try:
        return TimeBase(kind=opt["time"], week=None if week is None else int(week), date=opt["date"],
                        clock_offset_s=_number(opt, "clock_offset_s", stream),
                        scale=_number(opt, "time_scale", stream, positive=True),
                        offset_s=_number(opt, "time_offset_s", stream))
    except ValueError as e:
        raise ConfigError(f"config key 'dataset.{stream}.time': {e}") from None


def R_b_sensor_of(opt: dict, stream: str = "imu") -> np.ndarray:
    """(3, 3) ``R_b_sensor`` from ``R_b_sensor`` or ``euler_b_sensor_deg`` (z-y-x), default identity."""
    R = _vector(opt, "R_b_sensor", stream, (3, 3))
    e = _vector(opt, "euler_b_sensor_deg", stream, (3,))
    if R is not None and e is not None:
        raise ConfigError(f"config key 'dataset.{stream}.R_b_sensor': give R_b_sensor or euler_b_sensor_deg, not both")
    if e is not None:
        return euler_to_R(*np.radians(e))
    if R is None:
        return np.eye(3)
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ConfigError(f"config key 'dataset.{stream}.R_b_sensor': not a rotation matrix (R Rᵀ ≠ I or det < 0)")
    return R


def _shift(df, offset_s: float):
    if df is not None and offset_s:
        df = df.copy()
        df[S.T] = df[S.T] + offset_s
    return df


def _week(opt: dict, stream: str) -> int:
    if opt["week"] is None:
        raise ConfigError(f"config key 'dataset.{stream}.week': required for format 'kfgins' (GPS week of the "
                          f"seconds of week)")
    return int(_number(opt, "week", stream))


def _read_imu(opt: dict):
    fmt, path = opt["format"], Path(opt["path"])
    R = R_b_sensor_of(opt)
    if fmt == "csv":
        units = csvmap.ImuUnits(opt["gyro_unit"], opt["acc_unit"], opt["values"])
        return csvmap.read_csv_imu(path, opt["columns"], _time_base(opt, "imu"), units, R)
    if fmt == "rosbag":
        return _rosbag_imu(opt, path)
    if fmt == "kfgins":
        rate = _number(opt, "rate_hz", "imu", positive=True)
        imu = kfgins.read_kfgins_imu(path, _week(opt, "imu"), rate_hz=rate)
    elif fmt == "gnsslogger":
        from ..io.android import read_gnsslogger  # noqa: PLC0415 (only for phone logs)

        kw = {} if opt["R_b_sensor"] is None and opt["euler_b_sensor_deg"] is None else {"R_b_phone": R}
        return read_gnsslogger(path, **kw).imu
    elif fmt == "hguide":
        imu = _hguide(path).imu
    else:  # kitti
        from ..io import kitti  # noqa: PLC0415

        imu = kitti.read_kitti_imu(path)
    if not np.allclose(R, np.eye(3)):
        imu = imu.copy()
        imu[S.GYRO] = imu[S.GYRO].to_numpy() @ R.T
        imu[S.ACC] = imu[S.ACC].to_numpy() @ R.T
    return imu


def _rosbag_imu(opt: dict, path: Path):
    from ..io.rosbag import R_FRD_FLU, read_rosbag_imu  # noqa: PLC0415 (rosbags only for bags)

    stated = opt["R_b_sensor"] is not None or opt["euler_b_sensor_deg"] is not None
    R = R_b_sensor_of(opt) if stated else R_FRD_FLU
    t, w, f = read_rosbag_imu(path, opt["topic"])
    df = pd.DataFrame({S.T: to_gps_seconds(t, _time_base(opt, "imu"))})
    for cols, val in ((S.GYRO, w @ R.T), (S.ACC, f @ R.T)):
        for j, c in enumerate(cols):
            df[c] = val[:, j]
    return S.validate_imu(df, source=str(path), check_units=True)


def _rosbag_fixes(opt: dict, path: Path, stream: str):
    from ..io.rosbag import read_rosbag_fixes  # noqa: PLC0415 (rosbags only for bags)

    df = read_rosbag_fixes(path, opt["topic"], opt.get("velocity_topic"))
    df[S.T] = to_gps_seconds(df[S.T].to_numpy(), _time_base(opt, stream))
    return df


def _rosbag_odometry_truth(opt: dict, path: Path):
    """An Odometry topic's pose positions, ENU about ``origin_llh = [lat_deg, lon_deg, h_m]``, as a truth."""
    from ..frames import ecef_to_lla, enu_to_ecef  # noqa: PLC0415 (with the bag reader, below)
    from ..io.rosbag import read_rosbag_odometry_enu  # noqa: PLC0415 (rosbags only for bags)

    o = _vector(opt, "origin_llh", "truth", (3,))
    t, p_enu = read_rosbag_odometry_enu(path, opt["topic"])
    lat, lon, h = ecef_to_lla(enu_to_ecef(p_enu, (np.radians(o[0]), np.radians(o[1]), o[2])))
    df = pd.DataFrame({S.T: to_gps_seconds(t, _time_base(opt, "truth")), S.LAT: np.degrees(lat),
                       S.LON: np.degrees(lon), S.H: h})
    return S.validate_truth(df, source=str(path))


def _hguide(folder: Path):
    from ..io import hguide  # noqa: PLC0415

    return hguide.read_hguide(folder.name, folder.parent)


def _fill_sigmas(gnss, opt: dict, source: str):
    """Fixes without sigmas get the stated (or default, with a warning) per-axis sigmas."""
    missing = [c for c in S.POS_SIGMA if c not in gnss]
    if not missing:
        return gnss
    sh, sv = _number(opt, "sigma_h_m", "gnss", True), _number(opt, "sigma_v_m", "gnss", True)
    if sh is None or sv is None:
        warn(f"{source}: the fixes carry no {', '.join(missing)}; using sigma_h_m = {sh or DEFAULT_SIGMA_H_M} m, "
             f"sigma_v_m = {sv or DEFAULT_SIGMA_V_M} m per axis (state dataset.gnss.sigma_h_m / sigma_v_m)")
    gnss = gnss.copy()
    for c in missing:
        gnss[c] = (sv or DEFAULT_SIGMA_V_M) if c == S.POS_SIGMA[2] else (sh or DEFAULT_SIGMA_H_M)
    return gnss


def _read_gnss(opt: dict):
    fmt, path = opt["format"], Path(opt["path"])
    if fmt == "rtklib-pos":
        return rtklib.read_rtklib_pos(path)
    if fmt == "kfgins":
        return kfgins.read_kfgins_gnss(path, _week(opt, "gnss"))
    if fmt == "csv":
        df = csvmap.read_csv_gnss(path, opt["columns"], _time_base(opt, "gnss"))
        return S.validate_gnss(_fill_sigmas(df, opt, str(path)), source=str(path), row_offset=1)
    if fmt == "nmea":
        from ..io.nmea import read_nmea  # noqa: PLC0415 (pynmea2 only for NMEA logs)

        df = read_nmea(path, date=opt["date"], offset_s=_number(opt, "time_offset_s", "gnss"))
        return S.validate_gnss(_fill_sigmas(df, opt, str(path)), source=str(path))
    if fmt == "rosbag":
        df = _rosbag_fixes(opt, path, "gnss")
        return S.validate_gnss(_fill_sigmas(df, opt, str(path)), source=str(path))
    if fmt == "gnsslogger":
        from ..io.android import read_gnsslogger  # noqa: PLC0415

        gnss = read_gnsslogger(path).gnss
        if gnss is None:
            raise S.InputError("the log has fewer than two Fix records of provider GPS", str(path), "Fix")
        return gnss
    if fmt == "hguide":
        return _hguide(path).gnss
    from ..io import kitti  # noqa: PLC0415

    return kitti.read_kitti_gps(path)


def _read_truth(opt: dict):
    fmt, path = opt["format"], Path(opt["path"])
    if fmt == "rtklib-pos":
        pos = rtklib.read_rtklib_pos(path)
        cols = [S.T, S.LAT, S.LON, S.H, *[c for c in S.VEL if c in pos]]
        return S.validate_truth(pos[cols].copy(), source=str(path))
    if fmt == "kfgins-nav":
        return kfgins.read_kfgins_nav(path)
    if fmt == "csv":
        return csvmap.read_csv_truth(path, opt["columns"], _time_base(opt, "truth"))
    if fmt == "rosbag":
        if opt["origin_llh"] is not None:
            return _rosbag_odometry_truth(opt, path)
        df = _rosbag_fixes(opt, path, "truth")
        return S.validate_truth(df[[S.T, S.LAT, S.LON, S.H]].copy(), source=str(path))
    if fmt == "nmea":
        from ..io.nmea import read_nmea  # noqa: PLC0415

        df = read_nmea(path, date=opt["date"], offset_s=_number(opt, "time_offset_s", "truth"))
        return S.validate_truth(df[[S.T, S.LAT, S.LON, S.H]].copy(), source=str(path))
    return _hguide(path).truth


def _read_odometer(opt: dict):
    path = Path(opt["path"])
    if opt["format"] == "csv":
        return csvmap.read_csv_odometer(path, opt["columns"], _time_base(opt, "odometer"))
    from ..io.rosbag import read_rosbag_speed  # noqa: PLC0415 (rosbags only for bags)

    df = read_rosbag_speed(path, opt["topic"])
    df[S.T] = to_gps_seconds(df[S.T].to_numpy(), _time_base(opt, "odometer"))
    return S.validate_odometer(df, source=str(path))


#: formats whose reader applies the time base and offset itself (the others are shifted after reading)
_OWN_TIME = ("csv", "nmea", "rosbag")


def read_stream(stream: str, table: dict):
    """One stream (``imu``, ``gnss``, ``truth`` or ``odometer``) from its table, as :func:`load_files` reads it."""
    opt = _stream_options(stream, table)
    df = {"imu": _read_imu, "gnss": _read_gnss, "truth": _read_truth, "odometer": _read_odometer}[stream](opt)
    if opt["format"] not in _OWN_TIME:
        df = _shift(df, _number(opt, "time_offset_s", stream) or 0.0)
    return df


def _rates(df) -> float:
    t = df[S.T].to_numpy()
    return float(1.0 / np.median(np.diff(t))) if t.size > 1 else 0.0


def load_files(cfg: DatasetConfig) -> Dataset:
    """Read the ``[dataset.imu]``, ``[dataset.gnss]`` and optional ``[dataset.truth]``, ``[dataset.odometer]``
    streams."""
    if cfg.options:
        raise ConfigError("config key 'dataset.options': not used by kind 'files' (one table per stream: "
                          "[dataset.imu], [dataset.gnss], [dataset.truth], [dataset.odometer])")
    for name in ("imu", "gnss"):
        if not cfg.__dict__[name]:
            raise ConfigError(f"config key 'dataset.{name}': required for dataset kind 'files' (path and format)")
    o_imu = _stream_options("imu", cfg.imu)
    o_gnss = _stream_options("gnss", cfg.gnss)
    o_truth = _stream_options("truth", cfg.truth) if cfg.truth else None
    o_odo = _stream_options("odometer", cfg.odometer) if cfg.odometer else None
    try:
        imu, gnss = read_stream("imu", cfg.imu), read_stream("gnss", cfg.gnss)
        truth = read_stream("truth", cfg.truth) if o_truth else None
        odometer = read_stream("odometer", cfg.odometer) if o_odo else None
    except ValueError as e:
        if isinstance(e, (S.InputError, ConfigError)):
            raise
        raise ConfigError(f"config table 'dataset': {e}") from None
    lever = _vector(o_gnss, "lever_arm_b_m", "gnss", (3,))
    truth_lever = None if o_truth is None else _vector(o_truth, "lever_arm_b_m", "truth", (3,))
    opts = (("imu", o_imu), ("gnss", o_gnss), ("truth", o_truth), ("odometer", o_odo))
    meta = {"source": {k: o["path"] for k, o in opts if o}, "formats": {k: o["format"] for k, o in opts if o},
            "licence": "the user's own data", "truth_source": o_truth["path"] if o_truth else "none",
            "imu_rate_hz": _rates(imu), "gnss_rate_hz": _rates(gnss)}
    if odometer is not None:
        meta.update(odometer_source=o_odo["path"], odometer_rate_hz=_rates(odometer))
    if any("time_offset_s" in (cfg.__dict__[name] or {}) for name in ("imu", "gnss")):
        meta[S.GNSS_IMU_CLOCK_KEY] = S.CLOCK_STATED      # the user stated the streams' offset
    elif o_imu["format"] == o_gnss["format"] and o_imu["format"] in ONE_CLOCK_FORMATS:
        meta[S.GNSS_IMU_CLOCK_KEY] = S.CLOCK_SHARED      # both streams from one integrated unit's log
    return Dataset(name=cfg.name, imu=imu, gnss=gnss, truth=truth, lever_arm_b_m=lever,
                   truth_lever_arm_b_m=np.zeros(3) if truth_lever is None else truth_lever, R_v_b=None,
                   t_display0_s=float(imu[S.T].iloc[0]), meta=meta, odometer=odometer)
