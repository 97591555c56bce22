"""Reader for the ``rtklib_car`` drive (``data/rtklib_car``; rtklibexplorer/GNSS_IMU data/drive_0708, BSD-3):
a TDK ICM-45686 MEMS IMU at 100 Hz and a u-blox RTK solution at 4 Hz on a car roof.

IMU file ``imu_1934_gpst.csv``
    Columns ``gpst_unix_s`` (GPS time written as Unix-style seconds, no leap-second offset), ``acc_x/y/z_mps2``
    (specific force), ``gyro_x/y/z_rps`` [rad/s], all in the SENSOR frame. Samples (not increments): each row is
    taken as the mean over the preceding interval, as fgnav's IMU convention asks (error ≤ half a sample of lag).
Time
    ``t_s = gpst_unix_s - 315964800 + time_offset_s``, with the README's logging delay ``time_offset_s = -0.125``.
Mounting (sensor -> body FRD)
    The README gives the IMU orientation roll/pitch/yaw ``[180, 0, 180]`` deg "plus" a misalignment
    ``[0, -6.79, 5.35]`` deg. Upstream (``drive_config.py``) ADDS the two triples into one Euler triple
    ``e = [180, -6.79, 185.35]`` deg and converts it with Groves' ``Euler_to_CTM``; in fgnav terms the triple
    is the z-y-x Euler angles of ``R_sensor_body``, so ``R_b_sensor = euler_to_R(e).T``
    (:func:`R_body_sensor`). Physical proof (tests/test_io_rtklib_car.py): at rest the body specific force is
    ≈ [0, 0, -g] (horizontal part within the road tilt, < 0.8 m/s² at every stop and ≈ 0.1 m/s² on average),
    the body z gyro correlates positively with the RTK course rate (right turn = positive yaw rate, FRD),
    forward specific force follows d(speed)/dt, and the lateral specific force minus the centripetal term is
    uncorrelated with d(speed)/dt (with the yaw misalignment left out, or of the wrong sign, it is not).
    The composition ``R(misalignment) @ R(orientation)`` passes the same checks (it differs by 0.63 deg) but
    leaves a larger mean lateral tilt at the stops; the additive form is upstream's and is used.
    After this rotation the body axes are the car's: ``R_v_b = I``.
Lever arms (README, body FRD, from the system origin)
    IMU ``[0, 0, -0.65]`` m, antenna ``[0, -0.05, -0.65]`` m, so the antenna relative to the IMU is
    ``[0, -0.05, 0]`` m (:data:`LEVER_ARM_ANTENNA_B_M`).
GNSS file ``gnss_1934_sf.pos``
    RTKLIB solution, read by :func:`fgnav.io.rtklib.read_rtklib_pos`.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..rotations import euler_to_R
from .common import gpst_unix_to_gps_seconds, numeric, read_csv_checked
from .rtklib import read_rtklib_pos

#: README: IMU orientation and misalignment, roll/pitch/yaw [deg]
IMU_ORIENTATION_RPY_DEG = np.array([180.0, 0.0, 180.0])
IMU_MISALIGNMENT_RPY_DEG = np.array([0.0, -6.79, 5.35])
#: README: logging delay to add to the IMU time stamps [s]
IMU_TIME_OFFSET_S = -0.125
#: README lever arms from the system origin, body FRD [m]
IMU_OFFSET_B_M = np.array([0.0, 0.0, -0.65])
ANTENNA_OFFSET_B_M = np.array([0.0, -0.05, -0.65])
#: GNSS antenna relative to the IMU, body FRD [m]
LEVER_ARM_ANTENNA_B_M = ANTENNA_OFFSET_B_M - IMU_OFFSET_B_M

IMU_FILE = "imu_1934_gpst.csv"
GNSS_FILE = "gnss_1934_sf.pos"
_RAW_ACC = ["acc_x_mps2", "acc_y_mps2", "acc_z_mps2"]
_RAW_GYRO = ["gyro_x_rps", "gyro_y_rps", "gyro_z_rps"]


def R_body_sensor(orientation_rpy_deg=IMU_ORIENTATION_RPY_DEG,
                  misalignment_rpy_deg=IMU_MISALIGNMENT_RPY_DEG) -> np.ndarray:
    """``R_b_sensor`` (3, 3): the summed Euler triple is the z-y-x Euler angles of ``R_sensor_b`` (upstream's
    ``Euler_to_CTM(orientation + misalignment)``)."""
    e = np.radians(np.asarray(orientation_rpy_deg, float) + np.asarray(misalignment_rpy_deg, float))
    return euler_to_R(*e).T


def read_rtklib_car_imu(path: str | Path, time_offset_s: float = IMU_TIME_OFFSET_S,
                        R_b_sensor: np.ndarray | None = None) -> pd.DataFrame:
    """The IMU CSV -> validated IMU DataFrame in body FRD, GPS seconds (logging delay applied)."""
    source = str(path)
    raw = read_csv_checked(path)
    x = numeric(raw, ["gpst_unix_s", *_RAW_GYRO, *_RAW_ACC], source, row_offset=1)
    R = R_body_sensor() if R_b_sensor is None else np.asarray(R_b_sensor, float)
    df = pd.DataFrame({S.T: gpst_unix_to_gps_seconds(x[:, 0]) + time_offset_s})
    gyro_b = x[:, 1:4] @ R.T
    acc_b = x[:, 4:7] @ R.T
    for j, c in enumerate(S.GYRO):
        df[c] = gyro_b[:, j]
    for j, c in enumerate(S.ACC):
        df[c] = acc_b[:, j]
    return S.validate_imu(df, source=source, row_offset=1, check_units=True)


def read_rtklib_car_gnss(path: str | Path) -> pd.DataFrame:
    """The RTK ``.pos`` file -> validated GNSS DataFrame (antenna positions)."""
    return read_rtklib_pos(path)
