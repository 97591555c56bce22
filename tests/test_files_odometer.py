"""``[dataset.odometer]`` of ``kind = "files"``: a wheel-speed CSV (column map, Unix UTC milliseconds) and a ROS 2
bag with a ``nav_msgs/Odometry`` topic, both written from the Boulder car drive's RTK speed at 10 Hz (between the
4 Hz fixes) with white noise. Read back they must follow the GNSS speed of the same drive at zero lag, stand still
at the start, agree with each other; a ``kind = "files"`` config with the odometer on runs end to end."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.config import ConfigError, DatasetConfig, load_config, replace
from fgnav.datasets import load_dataset
from fgnav.frames import lla_to_ned
from fgnav.examples import LEAP_S, UNIX_GPS0_S, write_bag
from fgnav.pipeline import REPO_CONFIGS, run

#: white noise of the written wheel speed [m/s]
ODO_SIGMA_MPS = 0.03
ODO_RATE_HZ = 10.0
#: seconds of the drive written (starts with a 34 s standstill)
SPAN_S = 120.0
#: the residual RMS against the GNSS speed is the written noise within this fraction (linear interpolation of the
#: 4 Hz speed between fixes adds a little) [-]
RTOL_NOISE_RMS = 0.3
#: lags scanned for the best match of odometer and GNSS speed [s]; a time-base error (leap seconds 18 s, a
#: millisecond/second mix-up) or an offset moves the best lag off zero
LAGS_S = np.arange(-2.0, 2.0001, 0.05)
#: a standing car: mean speed below this [m/s] (the RTK speed itself is 0.005-0.01 m/s there: |v| of noise)
STILL_SPEED_MPS = 0.05
#: the bag stamps go through (sec, nanosec) integers and float64 Unix seconds (0.24 µs at 1.4e9 s) [s]
ATOL_TIME_S = 1e-6
MAX_HORIZONTAL_RMS_M = 0.5
#: ENU -> ECEF -> geodetic -> NED round trip of the pose positions (float64 at 6.4e6 m: ~1e-9 m; ecef_to_lla < 1 µm)
ATOL_POSE_M = 1e-5


@pytest.fixture(scope="module")
def car():
    return load_dataset(load_config(REPO_CONFIGS / "rtklib-car-files.toml").dataset)


def _gnss_speed(gnss, t):
    """Horizontal speed of the fixes [m/s] linearly interpolated at ``t`` [GPS s]."""
    v = np.hypot(gnss[S.VEL[0]].to_numpy(), gnss[S.VEL[1]].to_numpy())
    return np.interp(t, gnss[S.T].to_numpy(), v)


@pytest.fixture(scope="module")
def wheel(car):
    """(t GPS s, noisy forward speed m/s) at 10 Hz, offset 0.05 s from the fixes: the car drives forwards only."""
    t0 = float(car.gnss[S.T].iloc[0])
    t = t0 + 0.05 + np.arange(0.0, SPAN_S, 1.0 / ODO_RATE_HZ)
    rng = np.random.default_rng(14)
    df = pd.DataFrame({S.T: t, "speed_mps": _gnss_speed(car.gnss, t) + rng.normal(0.0, ODO_SIGMA_MPS, t.size)})
    ned = _track_ned(car.gnss, t)       # the pose: the track in ENU about the first fix
    df["east_m"], df["north_m"], df["up_m"] = ned[:, 1], ned[:, 0], -ned[:, 2]
    return df


def _origin(gnss):
    r = gnss.iloc[0]
    return [float(r[S.LAT]), float(r[S.LON]), float(r[S.H])]


def _track_ned(gnss, t):
    """(n, 3) NED [m] of the fixes about the first fix, linearly interpolated at ``t``."""
    o = np.radians(_origin(gnss)[:2])
    ned = lla_to_ned(np.radians(gnss[S.LAT].to_numpy()), np.radians(gnss[S.LON].to_numpy()), gnss[S.H].to_numpy(),
                     (o[0], o[1], _origin(gnss)[2]))
    return np.column_stack([np.interp(t, gnss[S.T].to_numpy(), ned[:, j]) for j in range(3)])


@pytest.fixture(scope="module")
def csv_table(wheel, tmp_path_factory):
    p = tmp_path_factory.mktemp("odo") / "wheels.csv"
    pd.DataFrame({"unix_ms": (wheel[S.T] + UNIX_GPS0_S - LEAP_S) * 1e3, "v_fwd": wheel["speed_mps"]}).to_csv(
        p, index=False, float_format="%.17g")
    return {"path": str(p), "format": "csv", "columns": {"t": "unix_ms", "speed": "v_fwd"}, "time": "unix-utc",
            "time_scale": 1e-3}


@pytest.fixture(scope="module")
def bag(car, wheel, tmp_path_factory):
    return write_bag(car, tmp_path_factory.mktemp("odo_bag") / "drive", ros1=False, odometer=wheel)


def _car_cfg():
    return load_config(REPO_CONFIGS / "rtklib-car-files.toml").dataset


def _with_odometer(car, table):
    """The car drive (IMU CSV, .pos fixes and truth) with this odometer table."""
    return load_dataset(replace(_car_cfg(), odometer=table))


def _best_lag_and_rms(odo, gnss):
    t, v = odo[S.T].to_numpy(), odo["speed_mps"].to_numpy()
    rms = [float(np.sqrt(np.mean((v - _gnss_speed(gnss, t + lag)) ** 2))) for lag in LAGS_S]
    k = int(np.argmin(rms))
    return float(LAGS_S[k]), rms[LAGS_S.size // 2]


def _check_physics(odo, gnss):
    assert list(odo.columns) == [S.T, "speed_mps"]
    assert 1.0 / np.median(np.diff(odo[S.T])) == pytest.approx(ODO_RATE_HZ, rel=1e-3)
    lag, rms0 = _best_lag_and_rms(odo, gnss)
    assert abs(lag) < 1e-9, lag
    assert rms0 == pytest.approx(ODO_SIGMA_MPS, rel=RTOL_NOISE_RMS)
    # the first 30 s the car stands: the wheels read zero there (mean below the stillness speed)
    still = odo[S.T] < odo[S.T].iloc[0] + 30.0
    assert abs(odo.loc[still, "speed_mps"].mean()) < STILL_SPEED_MPS
    assert odo["speed_mps"].max() > 5.0      # and it drives


def test_csv_odometer_follows_the_gnss_speed(car, csv_table):
    d = _with_odometer(car, csv_table)
    _check_physics(d.odometer, d.gnss)
    assert d.meta["formats"]["odometer"] == "csv" and d.meta["odometer_rate_hz"] == pytest.approx(ODO_RATE_HZ, 1e-3)


def test_bag_odometry_reads_the_same_as_the_csv(car, csv_table, bag):
    from_csv = _with_odometer(car, csv_table).odometer
    d = _with_odometer(car, {"path": str(bag), "format": "rosbag"})   # the only Odometry topic: /odom
    _check_physics(d.odometer, d.gnss)
    np.testing.assert_allclose(d.odometer[S.T], from_csv[S.T], rtol=0, atol=ATOL_TIME_S)
    np.testing.assert_allclose(d.odometer["speed_mps"], from_csv["speed_mps"], rtol=0, atol=1e-12)


def test_a_named_twiststamped_topic_is_read_as_linear_x(car, bag):
    """TwistStamped only by name: /fix_velocity (ENU) read as an 'odometer' gives linear.x = the east velocity."""
    d = _with_odometer(car, {"path": str(bag), "format": "rosbag", "topic": "/fix_velocity"})
    ref = car.gnss.iloc[:len(d.odometer)]
    np.testing.assert_allclose(d.odometer["speed_mps"], ref[S.VEL[1]], atol=1e-12)


def test_a_bag_without_odometry_and_bad_tables_name_the_problem(car, tmp_path, csv_table):
    plain = write_bag(car, tmp_path / "plain", ros1=False)
    with pytest.raises(S.InputError, match="0 topics of type nav_msgs/msg/Odometry.*the bag has"):
        _with_odometer(car, {"path": str(plain), "format": "rosbag"})
    with pytest.raises(ConfigError, match="dataset.odometer.format"):
        _with_odometer(car, {**csv_table, "format": "nmea"})
    with pytest.raises(ConfigError, match="dataset.odometer.sigma_mps"):
        _with_odometer(car, {**csv_table, "sigma_mps": 0.1})
    with pytest.raises(ValueError, match="column map needs \\['speed'\\]"):
        _with_odometer(car, {**csv_table, "columns": {"t": "unix_ms"}})


def test_odometer_path_in_a_config_is_relative_to_it(tmp_path, csv_table):
    (tmp_path / "w.csv").write_bytes(open(csv_table["path"], "rb").read())
    cols = '{ t = "unix_ms", speed = "v_fwd" }'
    (tmp_path / "c.toml").write_text(f'extends = "{(REPO_CONFIGS / "rtklib-car-files.toml").as_posix()}"\n'
                                     f'[dataset.odometer]\npath = "w.csv"\nformat = "csv"\ncolumns = {cols}\n'
                                     f'time = "unix-utc"\ntime_scale = 1e-3\n')
    cfg = load_config(tmp_path / "c.toml")
    assert cfg.dataset.odometer["path"] == str((tmp_path / "w.csv").resolve())
    assert isinstance(cfg.dataset, DatasetConfig)


def test_the_odometry_pose_as_a_truth_is_the_track(car, bag):
    """origin_llh: the pose positions are ENU about it; read back as geodetic they lie on the track (the same
    points, through ENU and back)."""
    d = _with_odometer(car, {"path": str(bag), "format": "rosbag"})
    truth = load_dataset(replace(_car_cfg(), truth={"path": str(bag), "format": "rosbag",
                                                 "origin_llh": _origin(car.gnss)})).truth
    assert S.ATT[0] not in truth and S.VEL[0] not in truth
    np.testing.assert_allclose(truth[S.T], d.odometer[S.T], rtol=0, atol=ATOL_TIME_S)
    o = np.radians(_origin(car.gnss)[:2])
    ned = lla_to_ned(np.radians(truth[S.LAT].to_numpy()), np.radians(truth[S.LON].to_numpy()), truth[S.H].to_numpy(),
                     (o[0], o[1], _origin(car.gnss)[2]))
    ref = _track_ned(car.gnss, truth[S.T].to_numpy())
    assert np.abs(ned - ref).max() < ATOL_POSE_M
    assert np.hypot(ref[:, 0], ref[:, 1]).max() > 100.0     # the car went somewhere
    with pytest.raises(ConfigError, match="dataset.truth.origin_llh"):
        load_dataset(replace(_car_cfg(), truth={"path": str(bag), "format": "rosbag", "origin_llh": [40.0, -105.0]}))


@pytest.mark.slow
def test_files_config_with_the_odometer_runs_end_to_end(csv_table):
    base = load_config(REPO_CONFIGS / "rtklib-car-files.toml")
    cfg = replace(base, dataset=replace(base.dataset, odometer=csv_table, t_end_s=SPAN_S - 5.0),
                  aiding=replace(base.aiding, odometer=replace(base.aiding.odometer, use=True, sigma_mps=0.05)))
    res = run(cfg, out_dir=None, progress=False, figures=False)
    assert res.solution.info["reinitialisations"] == 0
    assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] < MAX_HORIZONTAL_RMS_M
    inn = res.solution.innovations
    rows = inn[inn["kind"] == "odometer"]
    acc = rows[rows["accepted"].astype(bool)]
    print(f"odometer updates: {len(acc)} of {len(rows)} accepted, normalised RMS "
          f"{np.sqrt(np.mean(acc['normalized'].to_numpy(float) ** 2)):.2f}")
    # one update per constraint slot over the drive, nearly all accepted
    assert len(rows) > 0.5 * (SPAN_S - 5.0) * cfg.aiding.constraints.rate_hz
    assert len(acc) >= 0.95 * len(rows)
