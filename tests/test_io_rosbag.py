"""ROS bags (rosbags' own writer): the Boulder car IMU as ``sensor_msgs/Imu`` (ROS forward-left-up axes) and its
RTK track as ``sensor_msgs/NavSatFix`` + ``geometry_msgs/TwistStamped`` (ENU), stamped in Unix UTC, in a ROS 2 and
a ROS 1 bag. Read back through ``kind = "files"`` they must equal the built-in reading, show gravity at rest, and a
run on them follows the RTK track."""

from __future__ import annotations

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.config import DatasetConfig, load_config, replace
from fgnav.datasets import load_dataset
from fgnav.examples import SPAN_S, write_bag
from fgnav.pipeline import REPO_CONFIGS, run

#: the stamps go through (sec, nanosec) integers: 1 ns, plus float64 rounding of 1.4e9 s (0.24 µs) [s]
ATOL_TIME_S = 1e-6
MAX_HORIZONTAL_RMS_M = 0.5


@pytest.fixture(scope="module")
def car():
    return load_dataset(load_config(REPO_CONFIGS / "rtklib-car-files.toml").dataset)


@pytest.fixture(scope="module", params=["ros2", "ros1"])
def bag(request, car, tmp_path_factory):
    ros1 = request.param == "ros1"
    return write_bag(car, tmp_path_factory.mktemp(request.param) / ("drive.bag" if ros1 else "drive"), ros1)


def _streams(bag):
    return ({"path": str(bag), "format": "rosbag", "topic": "/imu/data"},
            {"path": str(bag), "format": "rosbag", "velocity_topic": "/fix_velocity", "lever_arm_b_m": [0, -0.05, 0]})


def test_bag_reads_back_the_drive(bag, car):
    imu, gnss = _streams(bag)
    d = load_dataset(DatasetConfig(name="bag", kind="files", imu=imu, gnss=gnss))
    ref_imu = car.imu.iloc[:len(d.imu)]
    np.testing.assert_allclose(d.imu[S.T], ref_imu[S.T], rtol=0, atol=ATOL_TIME_S)
    np.testing.assert_allclose(d.imu[S.GYRO + S.ACC].to_numpy(), ref_imu[S.GYRO + S.ACC].to_numpy(), atol=1e-12)
    ref_g = car.gnss.iloc[:len(d.gnss)]
    np.testing.assert_allclose(d.gnss[[S.LAT, S.LON, S.H]].to_numpy(), ref_g[[S.LAT, S.LON, S.H]].to_numpy(), atol=1e-12)
    np.testing.assert_allclose(d.gnss[S.POS_SIGMA + S.VEL].to_numpy(), ref_g[S.POS_SIGMA + S.VEL].to_numpy(),
                               atol=1e-12)
    # gravity at rest (first 30 s standing): specific force up, body z down -> f_z ≈ -|f|
    f = d.imu.loc[d.imu[S.T] < d.imu[S.T].iloc[0] + 30.0, S.ACC].to_numpy().mean(axis=0)
    assert f[2] < -0.95 * np.linalg.norm(f)


def test_a_missing_topic_lists_the_bag_topics(bag):
    imu, gnss = _streams(bag)
    with pytest.raises(S.InputError, match="no topic '/imu/raw'.*the bag has.*/imu/data"):
        load_dataset(DatasetConfig(name="bag", kind="files", imu={**imu, "topic": "/imu/raw"}, gnss=gnss))


@pytest.mark.slow
def test_bag_config_runs_end_to_end(bag, car):
    """The car's noise settings, IMU and GNSS from the bag, truth from the .pos: follows the RTK track."""
    base = load_config(REPO_CONFIGS / "rtklib-car-files.toml")
    imu, gnss = _streams(bag)
    imu = {**imu, "time_offset_s": 0.0}   # the bag was written from the drive with its IMU delay applied: stated
    cfg = replace(base, dataset=replace(base.dataset, imu=imu, gnss=gnss, t_end_s=SPAN_S - 5.0))
    res = run(cfg, out_dir=None, progress=False, figures=False)
    assert res.solution.info["reinitialisations"] == 0
    assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] < MAX_HORIZONTAL_RMS_M
