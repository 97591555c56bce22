"""rtklib_car IMU reader: the sensor -> body rotation and the time base proven physically against the RTK track.

Data: data/rtklib_car (rtklibexplorer/GNSS_IMU drive_0708, BSD-3). No attitude truth exists, so the
mounting is checked with gravity at the stops, the RTK course rate, the RTK speed change and the centripetal
acceleration.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.frames import normal_gravity
from fgnav.io import rtklib_car as rc
from fgnav.rotations import euler_to_R

GRAVITY_ATOL_MPS2 = 0.2        # consumer MEMS accelerometer: bias + scale error up to 20 mg
TILT_STOP_MAX_MPS2 = 0.8       # horizontal specific force at any stop: road slope < 4.7 deg
TILT_MEAN_MAX_MPS2 = 0.25      # mean over the stops (slopes of different sign cancel partly)
CORR_YAW_MIN = 0.98
CORR_FWD_MIN = 0.8
LATERAL_CORR_MAX = 0.1         # |corr(lateral residual, d(speed)/dt)| with the right yaw misalignment
LATERAL_CORR_BAD_MIN = 0.2     # ... which the wrong or missing yaw misalignment exceed
SMOOTH_SAMPLES = 25            # 0.25 s moving mean of the 100 Hz IMU, the RTK epoch length


@pytest.fixture(scope="module")
def drive(data):
    d = data / "rtklib_car"
    raw = pd.read_csv(d / rc.IMU_FILE)
    return rc.read_rtklib_car_imu(d / rc.IMU_FILE), rc.read_rtklib_car_gnss(d / rc.GNSS_FILE), raw


def _stops(imu, gnss):
    """Boolean mask of IMU rows inside RTK standstill (speed < 3 cm/s), labelled by stop."""
    t = imu[S.T].to_numpy()
    speed = np.hypot(gnss["vel_north_mps"], gnss["vel_east_mps"]).to_numpy()
    rest = np.interp(t, gnss[S.T], (speed < 0.03).astype(float)) > 0.99
    label = np.cumsum(np.r_[0, np.diff(rest.astype(int)) != 0])
    return rest, label


def _at_gnss(imu, gnss, cols):
    sm = imu[cols].rolling(SMOOTH_SAMPLES, center=True, min_periods=1).mean().to_numpy()
    return np.column_stack([np.interp(gnss[S.T], imu[S.T], sm[:, k]) for k in range(len(cols))])


def _track(gnss):
    t = gnss[S.T].to_numpy()
    vn, ve = gnss["vel_north_mps"].to_numpy(), gnss["vel_east_mps"].to_numpy()
    speed = np.hypot(vn, ve)
    course_rate = np.gradient(np.unwrap(np.arctan2(ve, vn)), t)   # clockwise from north: right turn > 0
    return speed, course_rate, np.gradient(speed, t)


def _lateral_corr(imu, gnss):
    speed, course_rate, accel = _track(gnss)
    fy = _at_gnss(imu, gnss, ["acc_y_mps2"])[:, 0]
    moving = speed > 3.0
    # FRD: a right turn pulls the car to the right, specific force +y = speed × yaw rate (centripetal)
    return np.corrcoef(fy[moving] - speed[moving] * course_rate[moving], accel[moving])[0, 1]


def test_time_base_and_rates(drive):
    imu, gnss, raw = drive
    assert len(imu) == 54858                                      # README sample count
    t_expected = raw["gpst_unix_s"].to_numpy() - 315964800.0 - 0.125
    np.testing.assert_allclose(imu[S.T], t_expected, atol=1e-6)
    assert np.median(np.diff(imu[S.T])) == pytest.approx(0.01, abs=1e-4)
    # IMU and RTK cover the same 9 minutes
    assert abs(imu[S.T].iloc[0] - gnss[S.T].iloc[0]) < 5.0
    assert abs(imu[S.T].iloc[-1] - gnss[S.T].iloc[-1]) < 5.0


def test_gravity_at_stops_is_minus_g_on_body_z(drive):
    imu, gnss, _ = drive
    rest, label = _stops(imu, gnss)
    f = imu[S.ACC].to_numpy()
    gamma = normal_gravity(np.radians(gnss[S.LAT].iloc[0]), gnss[S.H].iloc[0])
    means = [f[rest & (label == k)].mean(axis=0) for k in np.unique(label[rest])
             if np.count_nonzero(rest & (label == k)) >= 200]
    assert len(means) >= 3
    for m in means:
        assert m[2] == pytest.approx(-gamma, abs=GRAVITY_ATOL_MPS2)
        assert np.hypot(m[0], m[1]) < TILT_STOP_MAX_MPS2
    assert np.hypot(*np.mean(means, axis=0)[:2]) < TILT_MEAN_MAX_MPS2


def test_yaw_rate_positive_in_right_turns(drive):
    imu, gnss, _ = drive
    speed, course_rate, _ = _track(gnss)
    wz = _at_gnss(imu, gnss, ["gyro_z_radps"])[:, 0]
    moving = speed > 3.0
    assert np.corrcoef(wz[moving], course_rate[moving])[0, 1] > CORR_YAW_MIN
    slope = np.polyfit(course_rate[moving], wz[moving], 1)[0]
    assert slope == pytest.approx(1.0, abs=0.1)


def test_forward_accel_follows_speed_change(drive):
    imu, gnss, _ = drive
    speed, _, accel = _track(gnss)
    fx = _at_gnss(imu, gnss, ["acc_x_mps2"])[:, 0]
    moving = speed > 3.0
    assert np.corrcoef(fx[moving], accel[moving])[0, 1] > CORR_FWD_MIN


def test_yaw_misalignment_sign_and_convention(drive):
    """With the README yaw misalignment applied the lateral residual is uncorrelated with the speed change;
    leaving it out or flipping its sign leaks the forward acceleration into the lateral axis."""
    imu, gnss, raw = drive
    assert abs(_lateral_corr(imu, gnss)) < LATERAL_CORR_MAX
    s = raw[["gyro_x_rps", "gyro_y_rps", "gyro_z_rps", "acc_x_mps2", "acc_y_mps2", "acc_z_mps2"]].to_numpy()
    for mis in ([0.0, -6.79, 0.0], [0.0, -6.79, -5.35]):
        R = rc.R_body_sensor(misalignment_rpy_deg=mis)
        alt = imu[[S.T]].copy()
        alt["acc_y_mps2"] = s[:, 3:] @ R[1]
        assert abs(_lateral_corr(alt, gnss)) > LATERAL_CORR_BAD_MIN


def test_rotation_is_upstream_additive_euler():
    R = rc.R_body_sensor()
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R, euler_to_R(*np.radians([180.0, -6.79, 185.35])).T, atol=1e-12)
    # without misalignment: [180, 0, 180] maps sensor x -> body -x, y -> y, z -> -z
    np.testing.assert_allclose(rc.R_body_sensor(misalignment_rpy_deg=[0, 0, 0]), np.diag([-1.0, 1.0, -1.0]),
                               atol=1e-12)


def test_lever_arm_from_readme():
    np.testing.assert_allclose(rc.LEVER_ARM_ANTENNA_B_M, [0.0, -0.05, 0.0], atol=1e-12)


def test_corrupted_imu_csv_names_file_column_row(drive, tmp_path):
    _, _, raw = drive
    bad = raw.iloc[:300].astype(str)
    bad.loc[123, "gyro_z_rps"] = "--"
    p = tmp_path / "imu.csv"
    bad.to_csv(p, index=False)
    with pytest.raises(S.InputError, match=r"imu\.csv, column 'gyro_z_rps', row 124: non-numeric"):
        rc.read_rtklib_car_imu(p)
