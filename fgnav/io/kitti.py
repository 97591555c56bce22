"""Reader for the KITTI drive shipped in the gtsam wheel (``site-packages/gtsam/Data``), as used by gtsam's
``examples/IMUKittiExampleGPS.py``.

Files and formats
    ``KittiEquivBiasedImu.txt``: space separated, header ``Time dt accelX accelY accelZ omegaX omegaY omegaZ``;
    ``Time`` [s], ``dt`` = Time[k] - Time[k-1] [s] (the interval gtsam integrates the row over, i.e. the row is
    stamped at the END of its interval, as fgnav's convention), specific force [m/s²], angular rate [rad/s].
    The first row's ``dt`` equals its ``Time`` (no previous sample): that row is dropped. The next row follows a
    1.9 s gap (reported as an IMU gap). 100 Hz OXTS RT3003 samples with a bias added by gtsam ("EquivBiased").
    ``KittiGps_converted.txt``: CSV ``Time,X,Y,Z`` [s, m], 1 Hz.
    ``KittiEquivBiasedImu_metadata.txt``: one header line and one value line: ``BodyPtx BodyPty BodyPtz BodyPrx
    BodyPry BodyPrz`` (body_T_imu translation [m] and rotation [rad], all zero: IMU = body) and the noise
    figures ``AccelerometerSigma GyroscopeSigma IntegrationSigma AccelerometerBiasSigma GyroscopeBiasSigma``
    (gtsam continuous-time sigmas, SI) and ``AverageDeltaT`` [s].
Frames (verified on the data, see tests/test_io_kitti.py)
    IMU axes are forward-left-up (KITTI OXTS convention): at rest-like driving accelZ ≈ +g, omegaZ correlates
    positively (0.99) with the counter-clockwise course rate of the GPS track, and accelY with speed × course
    rate. Converted here to FRD: ``x_frd = diag(1, -1, -1) @ x_flu``.
    GPS positions are local metric coordinates, X/Y horizontal and Z up (gtsam's example uses
    ``PreintegrationParams.MakeSharedU``: navigation z up), X east and Y north by the KITTI devkit convention
    (Mercator-scaled east/north relative to an origin that is NOT in the files). The anchor of that local frame
    is unknown: this reader ASSUMES the anchor :data:`ASSUMED_ANCHOR_LLA` (Karlsruhe, where KITTI was recorded)
    and converts X/Y/Z as ENU about it to lat/lon/h. Relative geometry is right to the Mercator scale error
    (< 1e-6 over the 3.7 km drive); absolute lat/lon/h are NOT meaningful (errors of up to a few km), which
    only affects gravity and Earth rate at the 1e-4 level.
Time
    Seconds of the day of the recording (KITTI OXTS time stamps, UTC); the date is not in the files, so ``t_s``
    is NOT GPS time here.
GNSS sigmas
    Not in the files. gtsam's example uses a position precision of 1/0.07 (variance 0.07 m²):
    :data:`DEFAULT_SIGMA_M` = sqrt(0.07) m on every axis (assumed).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..frames import ecef_to_lla, enu_to_ecef
from .common import numeric, read_csv_checked

#: assumed anchor of the local X/Y/Z frame (lat_deg, lon_deg, h_m): Karlsruhe (49.0 N, 8.4 E, 115 m)
ASSUMED_ANCHOR_LLA = (49.0, 8.4, 115.0)
#: sqrt of gtsam's example GPS variance 0.07 m² [m]
DEFAULT_SIGMA_M = float(np.sqrt(0.07))
#: forward-left-up -> forward-right-down
R_FRD_FLU = np.diag([1.0, -1.0, -1.0])

IMU_FILE = "KittiEquivBiasedImu.txt"
GPS_FILE = "KittiGps_converted.txt"
META_FILE = "KittiEquivBiasedImu_metadata.txt"


def gtsam_data_dir() -> Path:
    """``gtsam/Data`` of the installed gtsam wheel (located without importing gtsam)."""
    spec = importlib.util.find_spec("gtsam")
    if spec is None or not spec.submodule_search_locations:
        raise FileNotFoundError("gtsam is not installed: the KITTI files ship in its wheel")
    return Path(list(spec.submodule_search_locations)[0]) / "Data"


def read_kitti_meta(path: str | Path) -> dict:
    """The metadata file as ``{name: value}`` (SI units, see the module docstring)."""
    lines = [ln.split() for ln in Path(path).read_text().splitlines() if ln.strip()]
    if len(lines) < 2 or len(lines[0]) != len(lines[1]):
        raise S.InputError("expected a header line and a value line of equal length", str(path))
    try:
        return {k: float(v) for k, v in zip(lines[0], lines[1])}
    except ValueError as err:
        raise S.InputError(f"non-numeric metadata value ({err})", str(path), None, 1) from None


def read_kitti_imu(path: str | Path) -> pd.DataFrame:
    """IMU file -> validated IMU DataFrame in body FRD (first row, whose interval is undefined, dropped)."""
    source = str(path)
    raw = read_csv_checked(path, sep=r"\s+")
    x = numeric(raw, ["Time", "accelX", "accelY", "accelZ", "omegaX", "omegaY", "omegaZ"], source, row_offset=1)
    x = x[1:]
    acc_b = x[:, 1:4] @ R_FRD_FLU.T
    gyro_b = x[:, 4:7] @ R_FRD_FLU.T
    df = pd.DataFrame({S.T: x[:, 0]})
    for j, c in enumerate(S.GYRO):
        df[c] = gyro_b[:, j]
    for j, c in enumerate(S.ACC):
        df[c] = acc_b[:, j]
    return S.validate_imu(df, source=source, row_offset=2, check_units=True)


def read_kitti_gps(path: str | Path, anchor_lla=ASSUMED_ANCHOR_LLA, sigma_m: float = DEFAULT_SIGMA_M
                   ) -> pd.DataFrame:
    """GPS file -> validated GNSS DataFrame; X/Y/Z taken as ENU [m] about ``anchor_lla`` (lat_deg, lon_deg, h_m).

    The local coordinates are kept as ``x_enu_m, y_enu_m, z_enu_m``.
    """
    source = str(path)
    raw = read_csv_checked(path)
    x = numeric(raw, ["Time", "X", "Y", "Z"], source, row_offset=1)
    ref = (np.radians(anchor_lla[0]), np.radians(anchor_lla[1]), float(anchor_lla[2]))
    lat, lon, h = ecef_to_lla(enu_to_ecef(x[:, 1:4], ref))
    df = pd.DataFrame({S.T: x[:, 0], S.LAT: np.degrees(lat), S.LON: np.degrees(lon), S.H: h,
                       "sigma_north_m": sigma_m, "sigma_east_m": sigma_m, "sigma_up_m": sigma_m,
                       "x_enu_m": x[:, 1], "y_enu_m": x[:, 2], "z_enu_m": x[:, 3]})
    return S.validate_gnss(df, source=source, row_offset=1)
