"""Readers for the Nagoya urban-canyon set (``data/nagoya_urban``, from taroz/gtsam_gnss, MIT).

``reference.csv``
    Applanix POS LV reference at 5 Hz (tactical INS with RTK, independent of the fixes). CSV with a header whose
    names carry spaces after the commas (read with ``skipinitialspace``): ``GPS TOW (s)``, ``GPS Week``,
    ``Latitude (deg)``, ``Longitude (deg)``, ``Ellipsoid Height (m)``, ``ECEF X/Y/Z (m)``, ``Roll (deg)``,
    ``Pitch (deg)``, ``Heading (deg)``, ``East/North/Up Velocity (m/s)``.
    Conversions: week + TOW -> GPS seconds since 1980-01-06; lat/lon/height as they are; ENU velocity ->
    ``vel_north/east/up_mps``; roll/pitch/heading [deg] as they are (heading wrapped to [0, 360)). The POS LV
    reports its own reference point; the lever arm to any IMU is not given (none exists in this set).
    The ECEF columns are kept as ``x_ecef_m, y_ecef_m, z_ecef_m``.
``rover_1Hz_spp.pos``
    RTKLIB single-point solution (Q = 5), read by :func:`fgnav.io.rtklib.read_rtklib_pos`.
``base_position.txt``
    Base station ECEF x y z [m] (first line) and lat [deg], lon [deg], h [m] (second line).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from .common import gps_seconds, numeric, read_csv_checked
from .rtklib import read_rtklib_pos

_REF_COLUMNS = {
    "Latitude (deg)": S.LAT, "Longitude (deg)": S.LON, "Ellipsoid Height (m)": S.H,
    "North Velocity (m/s)": "vel_north_mps", "East Velocity (m/s)": "vel_east_mps",
    "Up Velocity (m/s)": "vel_up_mps",
    "Roll (deg)": "roll_deg", "Pitch (deg)": "pitch_deg", "Heading (deg)": "heading_deg",
    "ECEF X (m)": "x_ecef_m", "ECEF Y (m)": "y_ecef_m", "ECEF Z (m)": "z_ecef_m",
}


def read_nagoya_reference(path: str | Path) -> pd.DataFrame:
    """POS LV ``reference.csv`` -> validated truth DataFrame (GPS seconds, lat/lon/h, NEU velocity, attitude)."""
    source = str(path)
    raw = read_csv_checked(path, skipinitialspace=True)
    x = numeric(raw, ["GPS Week", "GPS TOW (s)", *_REF_COLUMNS], source, row_offset=1)
    df = pd.DataFrame({S.T: gps_seconds(x[:, 0], x[:, 1])})
    for j, col in enumerate(_REF_COLUMNS.values()):
        df[col] = x[:, 2 + j]
    df["heading_deg"] = np.mod(df["heading_deg"].to_numpy(), 360.0)
    order = [S.T, S.LAT, S.LON, S.H, *S.VEL, *S.ATT, "x_ecef_m", "y_ecef_m", "z_ecef_m"]
    return S.validate_truth(df[order], source=source, row_offset=1)


def read_nagoya_fixes(path: str | Path) -> pd.DataFrame:
    """The RTKLIB SPP fixes (``rover_1Hz_spp.pos``) as a validated GNSS DataFrame."""
    return read_rtklib_pos(path)


def read_base_position(path: str | Path) -> dict:
    """Base station position: ``{"ecef_m": (3,), "lat_deg", "lon_deg", "h_m"}`` from ``base_position.txt``."""
    lines = [ln.split() for ln in Path(path).read_text().splitlines() if ln.strip()]
    try:
        ecef = np.array([float(v) for v in lines[0][:3]])
        lat, lon, h = (float(v) for v in lines[1][:3])
    except (IndexError, ValueError) as err:
        raise S.InputError(f"expected 'x y z' then 'lat lon h' lines ({err})", str(path)) from None
    return {"ecef_m": ecef, "lat_deg": lat, "lon_deg": lon, "h_m": h}
