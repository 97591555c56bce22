"""KITTI drive of the gtsam wheel: formats and frames checked against the GPS track."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.frames import lla_to_ned
from fgnav.io import kitti

ATOL_LOCAL_M = 1e-6       # 1 µm: ENU -> lat/lon/h -> ENU round trip of the local GPS coordinates


@pytest.fixture(scope="module")
def data():
    folder = kitti.gtsam_data_dir()
    if not (folder / kitti.IMU_FILE).is_file():
        pytest.skip(f"{folder / kitti.IMU_FILE} not in this gtsam wheel")
    return kitti.read_kitti_imu(folder / kitti.IMU_FILE), kitti.read_kitti_gps(folder / kitti.GPS_FILE), folder


def _gps_track(gps):
    t = gps[S.T].to_numpy()
    p = gps[["x_enu_m", "y_enu_m", "z_enu_m"]].to_numpy()
    v = np.gradient(p, t, axis=0)
    speed = np.hypot(v[:, 0], v[:, 1])
    heading = np.arctan2(v[:, 0], v[:, 1])     # clockwise from north (Y), if X is east
    return t, speed, np.gradient(np.unwrap(heading), t), np.gradient(speed, t)


def _mean_at(imu, t, col):
    ti = imu[S.T].to_numpy()
    c = np.cumsum(np.r_[0.0, imu[col].to_numpy()[1:] * np.diff(ti)])
    return np.gradient(np.interp(t, ti, c), t)


def test_counts_and_metadata(data):
    imu, gps, folder = data
    raw = pd.read_csv(folder / kitti.IMU_FILE, sep=" ")
    assert len(imu) == len(raw) - 1           # the first row (undefined interval) is dropped
    assert len(gps) == 470
    meta = kitti.read_kitti_meta(folder / kitti.META_FILE)
    assert [meta[k] for k in ("BodyPtx", "BodyPty", "BodyPtz", "BodyPrx", "BodyPry", "BodyPrz")] == [0.0] * 6
    assert meta["AverageDeltaT"] == pytest.approx(np.mean(np.diff(imu[S.T])), rel=0.01)


def test_frd_body_frame_against_gps_track(data):
    imu, gps, _ = data
    t, speed, heading_rate, accel = _gps_track(gps)
    moving = speed > 2.0
    wz = _mean_at(imu, t, "gyro_z_radps")
    fx = _mean_at(imu, t, "acc_x_mps2")
    fy = _mean_at(imu, t, "acc_y_mps2")
    fz = _mean_at(imu, t, "acc_z_mps2")
    # FRD: yaw rate positive clockwise = heading rate of a track whose X is east and Y north
    assert np.corrcoef(wz[moving], heading_rate[moving])[0, 1] > 0.98
    assert np.corrcoef(fx[moving], accel[moving])[0, 1] > 0.95
    assert np.corrcoef(fy[moving], (speed * heading_rate)[moving])[0, 1] > 0.9
    assert np.median(fz) == pytest.approx(-9.81, abs=0.3)


def test_gps_local_coordinates_round_trip_through_the_assumed_anchor(data):
    _, gps, _ = data
    lat0, lon0, h0 = kitti.ASSUMED_ANCHOR_LLA
    ned = lla_to_ned(np.radians(gps[S.LAT]), np.radians(gps[S.LON]), gps[S.H].to_numpy(),
                     (np.radians(lat0), np.radians(lon0), h0))
    enu = ned[:, [1, 0, 2]] * np.array([1.0, 1.0, -1.0])
    np.testing.assert_allclose(enu, gps[["x_enu_m", "y_enu_m", "z_enu_m"]].to_numpy(), atol=ATOL_LOCAL_M)
    np.testing.assert_allclose(gps[S.POS_SIGMA].to_numpy(), np.sqrt(0.07), rtol=1e-12)


def test_truncated_gps_file(data, tmp_path):
    _, _, folder = data
    lines = (folder / kitti.GPS_FILE).read_text().splitlines()[:20]
    lines[-1] = lines[-1].rsplit(",", 2)[0]
    bad = tmp_path / "gps.txt"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(S.InputError, match=r"gps\.txt, column 'Y', row 19"):
        kitti.read_kitti_gps(bad)
