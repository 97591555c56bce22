"""Generic CSV streams with a column map: IMU, GNSS fixes, truth.

``columns`` maps fgnav's short names to the file's header names:

- IMU: ``t``, ``gyro_x gyro_y gyro_z``, ``acc_x acc_y acc_z`` (sensor axes), optional ``mag_x mag_y mag_z`` [µT,
  same axes], ``week``;
- GNSS: ``t``, ``lat lon`` [deg], ``h`` [m ellipsoidal], optional ``sigma_north sigma_east sigma_up`` [m] (or
  ``sigma_h`` horizontal, ``sigma_v``), ``vel_north vel_east vel_up`` [m/s], ``week``;
- truth: ``t``, ``lat lon h``, optional ``vel_north vel_east vel_up``, ``roll pitch heading`` [deg], ``week``;
- odometer: ``t``, ``speed`` [m/s, signed forward speed of the odometer point], optional ``week``.

Units (explicit, see :class:`ImuUnits`): gyro ``rad/s`` or ``deg/s``, accelerometer ``m/s2`` or ``g``, values
``rates`` or ``increments`` (Δθ [rad or deg], Δv [m/s or g·s] over (t[k-1], t[k]], each row's own Δt). After the
conversion fgnav's unit checks still run (:func:`fgnav.io.checks.check_imu_units`): a file that says rad/s but holds
deg/s is an error naming the column. Rotation into the body frame and time bases are applied by the caller
(:mod:`fgnav.datasets.files`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..constants import STANDARD_GRAVITY_MPS2
from .common import numeric, read_csv_checked
from .timebase import TimeBase, to_gps_seconds

_IMU_KEYS = ["gyro_x", "gyro_y", "gyro_z", "acc_x", "acc_y", "acc_z"]
_MAG_KEYS = ["mag_x", "mag_y", "mag_z"]
_VEL_KEYS = ["vel_north", "vel_east", "vel_up"]
_SIG_KEYS = ["sigma_north", "sigma_east", "sigma_up"]
_ATT_KEYS = ["roll", "pitch", "heading"]


@dataclass(frozen=True)
class ImuUnits:
    """Units of an IMU file: ``gyro`` ``rad/s`` | ``deg/s``; ``acc`` ``m/s2`` | ``g``; ``values`` ``rates`` |
    ``increments``."""

    gyro: str = "rad/s"
    acc: str = "m/s2"
    values: str = "rates"

    def __post_init__(self):
        for name, v, ok in (("gyro_unit", self.gyro, ("rad/s", "deg/s")), ("acc_unit", self.acc, ("m/s2", "g")),
                            ("values", self.values, ("rates", "increments"))):
            if v not in ok:
                raise ValueError(f"{name} {v!r}: choose one of {list(ok)}")


def _read(path, columns: dict, required: list[str], optional: list[str]):
    """The file and the mapped columns present; a missing required mapping or column names it."""
    source = str(path)
    raw = read_csv_checked(path)
    missing_keys = [k for k in required if k not in columns]
    if missing_keys:
        raise ValueError(f"{source}: the column map needs {missing_keys} (columns = {{ {missing_keys[0]} = "
                         f"\"<header name>\", ... }})")
    keys = required + [k for k in optional if k in columns]
    absent = [columns[k] for k in keys if columns[k] not in raw.columns]
    if absent:
        raise S.InputError(f"no column {absent[0]!r} (the file has {list(raw.columns)})", source, absent[0], 0)
    x = numeric(raw, [columns[k] for k in keys], source, row_offset=1)
    return {k: x[:, j] for j, k in enumerate(keys)}, source


def _time(v: dict, base: TimeBase) -> np.ndarray:
    return to_gps_seconds(v["t"], base, v.get("week"))


def read_csv_imu(path: str | Path, columns: dict, base: TimeBase, units: ImuUnits,
                 R_b_sensor: np.ndarray) -> pd.DataFrame:
    """A CSV IMU -> validated IMU DataFrame (mean rates, body FRD via ``R_b_sensor`` (3, 3), GPS seconds)."""
    v, source = _read(path, columns, ["t", *_IMU_KEYS], ["week", *_MAG_KEYS])
    t = _time(v, base)
    gyro = np.column_stack([v[k] for k in _IMU_KEYS[:3]])
    acc = np.column_stack([v[k] for k in _IMU_KEYS[3:]])
    if units.gyro == "deg/s":
        gyro = np.radians(gyro)
    if units.acc == "g":
        acc = acc * STANDARD_GRAVITY_MPS2
    if units.values == "increments":
        d = np.diff(t)
        dt = np.r_[np.median(d) if d.size else 1.0, d]     # each row's own interval; the first: the median
        gyro, acc = gyro / dt[:, None], acc / dt[:, None]
    df = pd.DataFrame({S.T: t})
    vectors = [(S.GYRO, gyro @ R_b_sensor.T), (S.ACC, acc @ R_b_sensor.T)]
    if all(k in v for k in _MAG_KEYS):  # magnetometer [µT], same sensor axes, sampled with the IMU rows
        vectors.append((S.MAG, np.column_stack([v[k] for k in _MAG_KEYS]) @ R_b_sensor.T))
    for cols, val in vectors:
        for j, c in enumerate(cols):
            df[c] = val[:, j]
    return S.validate_imu(df, source=source, row_offset=1, check_units=True)


def read_csv_gnss(path: str | Path, columns: dict, base: TimeBase) -> pd.DataFrame:
    """A CSV of fixes -> GNSS DataFrame (sigmas only where mapped; the caller fills defaults and validates)."""
    v, source = _read(path, columns, ["t", "lat", "lon", "h"], [*_SIG_KEYS, "sigma_h", "sigma_v", *_VEL_KEYS, "week"])
    df = pd.DataFrame({S.T: _time(v, base), S.LAT: v["lat"], S.LON: v["lon"], S.H: v["h"]})
    if "sigma_h" in v:
        df[S.POS_SIGMA[0]] = df[S.POS_SIGMA[1]] = v["sigma_h"] / np.sqrt(2.0)  # horizontal = √2 × per axis
    for k, c in zip(_SIG_KEYS, S.POS_SIGMA):
        if k in v:
            df[c] = v[k]
    if "sigma_v" in v:
        df[S.POS_SIGMA[2]] = v["sigma_v"]
    if all(k in v for k in _VEL_KEYS):
        for k, c in zip(_VEL_KEYS, S.VEL):
            df[c] = v[k]
    df.attrs["source"] = source
    return df


def read_csv_truth(path: str | Path, columns: dict, base: TimeBase) -> pd.DataFrame:
    """A CSV reference -> validated truth DataFrame (velocity and attitude where mapped: what is absent is not
    scored)."""
    v, source = _read(path, columns, ["t", "lat", "lon", "h"], [*_VEL_KEYS, *_ATT_KEYS, "week"])
    df = pd.DataFrame({S.T: _time(v, base), S.LAT: v["lat"], S.LON: v["lon"], S.H: v["h"]})
    for keys, cols in ((_VEL_KEYS, S.VEL), (_ATT_KEYS, S.ATT)):
        if all(k in v for k in keys):
            for k, c in zip(keys, cols):
                df[c] = v[k]
    if S.ATT[2] in df:
        df[S.ATT[2]] = np.mod(df[S.ATT[2]], 360.0)
    return S.validate_truth(df, source=source, row_offset=1)


def read_csv_odometer(path: str | Path, columns: dict, base: TimeBase) -> pd.DataFrame:
    """A CSV of wheel speeds -> validated odometer DataFrame (``t_s`` GPS seconds, ``speed_mps`` signed forward)."""
    v, source = _read(path, columns, ["t", "speed"], ["week"])
    df = pd.DataFrame({S.T: _time(v, base), S.ODOMETER_REQUIRED[1]: v["speed"]})
    return S.validate_odometer(df, source=source, row_offset=1)
