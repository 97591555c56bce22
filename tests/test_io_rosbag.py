"""ROS bags (rosbags' own writer): the Boulder car IMU as ``sensor_msgs/Imu`` (ROS forward-left-up axes) and its
RTK track as ``sensor_msgs/NavSatFix`` + ``geometry_msgs/TwistStamped`` (ENU), stamped in Unix UTC, in a ROS 2 and
a ROS 1 bag. Read back through ``kind = "files"`` they must equal the built-in reading, show gravity at rest, and a
run on them follows the RTK track."""

from __future__ import annotations

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

from fgnav import schema as S
from fgnav.config import DatasetConfig, load_config, replace
from fgnav.datasets import load_dataset
from fgnav.pipeline import REPO_CONFIGS, run

#: GPS − UTC in July 2025 [s]; Unix seconds of the GPS epoch
LEAP_S, UNIX_GPS0_S = 18.0, 315964800.0
#: the stamps go through (sec, nanosec) integers: 1 ns, plus float64 rounding of 1.4e9 s (0.24 µs) [s]
ATOL_TIME_S = 1e-6
#: seconds of the drive written to the bags (the run starts standing for 34 s)
SPAN_S = 200.0
MAX_HORIZONTAL_RMS_M = 0.5
R_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def _stamp(ts, t_gps_s: float):
    unix = t_gps_s + UNIX_GPS0_S - LEAP_S
    sec = int(np.floor(unix))
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((unix - sec) * 1e9)) % 1_000_000_000)


def _messages(ts, car):
    T = ts.types
    V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
    ros1 = "seq" in T["std_msgs/msg/Header"].__dataclass_fields__

    def Hdr(**kw):  # a ROS 1 header also has a sequence number
        return T["std_msgs/msg/Header"](**({"seq": 0} if ros1 else {}), **kw)
    t0 = car.imu[S.T].iloc[0]
    imu = car.imu[car.imu[S.T] < t0 + SPAN_S]
    gnss = car.gnss[car.gnss[S.T] < t0 + SPAN_S]
    w, f = imu[S.GYRO].to_numpy() @ R_FLU_FRD.T, imu[S.ACC].to_numpy() @ R_FLU_FRD.T
    z9 = np.zeros(9)
    for k, t in enumerate(imu[S.T].to_numpy()):
        yield "/imu/data", "sensor_msgs/msg/Imu", t, T["sensor_msgs/msg/Imu"](
            header=Hdr(stamp=_stamp(ts, t), frame_id="imu"), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
            orientation_covariance=np.r_[-1.0, np.zeros(8)], angular_velocity=V3(x=w[k, 0], y=w[k, 1], z=w[k, 2]),
            angular_velocity_covariance=z9, linear_acceleration=V3(x=f[k, 0], y=f[k, 1], z=f[k, 2]),
            linear_acceleration_covariance=z9)
    Fix, St = T["sensor_msgs/msg/NavSatFix"], T["sensor_msgs/msg/NavSatStatus"]
    Tw, Twist = T["geometry_msgs/msg/TwistStamped"], T["geometry_msgs/msg/Twist"]
    for _, r in gnss.iterrows():
        hdr = Hdr(stamp=_stamp(ts, r[S.T]), frame_id="gps")
        cov = np.diag([r["sigma_east_m"] ** 2, r["sigma_north_m"] ** 2, r["sigma_up_m"] ** 2]).ravel()
        yield "/fix", "sensor_msgs/msg/NavSatFix", r[S.T], Fix(
            header=hdr, status=St(status=2, service=1), latitude=r[S.LAT], longitude=r[S.LON], altitude=r[S.H],
            position_covariance=cov, position_covariance_type=2)
        yield "/fix_velocity", "geometry_msgs/msg/TwistStamped", r[S.T], Tw(header=hdr, twist=Twist(
            linear=V3(x=r[S.VEL[1]], y=r[S.VEL[0]], z=r[S.VEL[2]]), angular=V3(x=0.0, y=0.0, z=0.0)))


def write_bag(car, path, ros1: bool):
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    w = Writer1(path) if ros1 else Writer2(path, version=8)
    conns = {}
    with w:
        for topic, mtype, t, msg in sorted(_messages(ts, car), key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mtype, typestore=ts)
            data = ts.serialize_ros1(msg, mtype) if ros1 else ts.serialize_cdr(msg, mtype)
            w.write(conns[topic], int(round((t + UNIX_GPS0_S - LEAP_S) * 1e9)), data)
    return path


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
    cfg = replace(base, dataset=replace(base.dataset, imu=imu, gnss=gnss, t_end_s=SPAN_S - 5.0))
    res = run(cfg, out_dir=None, progress=False, figures=False)
    assert res.solution.info["reinitialisations"] == 0
    assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] < MAX_HORIZONTAL_RMS_M
