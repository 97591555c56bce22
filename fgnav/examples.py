"""Example files of every format family, written from the shipped Boulder car drive (data/rtklib_car, BSD-3):
an NMEA log of the RTK track, an Android GnssLogger log and ROS 1 / ROS 2 bags of the IMU and the track, with the
``kind = "files"`` configs that read them. The tests use the same writers; users get a worked example per format:

    python -m fgnav.examples DIR      # writes DIR/drive.nmea, DIR/gnss_log.txt, DIR/drive_bag/, DIR/*.toml
    fgnav run DIR/nmea.toml           # (or gnsslogger.toml, rosbag.toml)

Times: the files carry UTC (NMEA, GnssLogger ``utcTimeMillis``, ROS stamps) = GPS time − LEAP_S; the GnssLogger
device clock (``elapsedRealtimeNanos``) is GPS time − DEVICE_OFFSET_S. Axes: ROS messages in forward-left-up,
GnssLogger values in phone axes (``R_phone_b = R_B_PHONE_DEFAULT.T``); NMEA altitude above an assumed geoid
(GEOID_SEP_M).
"""

from __future__ import annotations

import datetime as dt
import sys
from pathlib import Path

import numpy as np

from . import schema as S
from .io.android import R_B_PHONE_DEFAULT
from .io.nmea import KNOT_MPS

#: GPS − UTC in July 2025 [s]; Unix seconds of the GPS epoch
LEAP_S, UNIX_GPS0_S = 18.0, 315964800.0
#: an assumed geoid separation for the NMEA log [m]
GEOID_SEP_M = -16.5
#: device clock (elapsedRealtimeNanos) = GPS time − this [s]
DEVICE_OFFSET_S = 1.436e9
#: seconds of the drive written to the GnssLogger log and the bags (the drive starts standing for 34 s)
SPAN_S = 200.0
#: R_flu_frd (= R_frd_flu): fgnav body FRD -> ROS forward-left-up
R_FLU_FRD = np.diag([1.0, -1.0, -1.0])


def _ddmm(deg: float, lat: bool) -> tuple[str, str]:
    a = abs(deg)
    d = int(a)
    return (f"{d:02d}" if lat else f"{d:03d}") + f"{(a - d) * 60:011.8f}", ("N" if deg >= 0 else "S") if lat else (
        "E" if deg >= 0 else "W")


def write_nmea(track, path, with_gst=True, with_rmc=True):
    """Write GGA (+ RMC, GST) sentences for each row of a GNSS DataFrame (GPS seconds -> UTC)."""
    import pynmea2  # noqa: PLC0415 (only to write the example)

    lines = []
    for _, r in track.iterrows():
        utc = dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc) + dt.timedelta(seconds=r[S.T] - LEAP_S)
        hms = utc.strftime("%H%M%S.") + f"{utc.microsecond // 10000:02d}"
        la, ns = _ddmm(r[S.LAT], True)
        lo, ew = _ddmm(r[S.LON], False)
        lines.append(pynmea2.GGA("GN", "GGA", (hms, la, ns, lo, ew, "4", "12", "0.8", f"{r[S.H] - GEOID_SEP_M:.3f}",
                                               "M", f"{GEOID_SEP_M:.1f}", "M", "", "")))
        if with_rmc:
            v_n, v_e = r[S.VEL[0]], r[S.VEL[1]]
            lines.append(pynmea2.RMC("GN", "RMC", (hms, "A", la, ns, lo, ew, f"{np.hypot(v_n, v_e) / KNOT_MPS:.3f}",
                                                   f"{np.degrees(np.arctan2(v_e, v_n)) % 360:.2f}",
                                                   utc.strftime("%d%m%y"), "", "", "D")))
        if with_gst:
            lines.append(pynmea2.GST("GN", "GST", (hms, "0.1", "0.02", "0.01", "0", f"{r['sigma_north_m']:.3f}",
                                                   f"{r['sigma_east_m']:.3f}", f"{r['sigma_up_m']:.3f}")))
    path.write_text("\n".join(str(m) for m in lines) + "\n")
    return path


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


def _odometry_messages(ts, odometer):
    """``nav_msgs/Odometry`` on /odom from an odometer DataFrame (``t_s`` GPS s, ``speed_mps``, optional ``east_m
    north_m up_m``): the forward speed as ``twist.twist.linear.x`` of the child frame base_link (FLU); the pose
    position = the ENU columns in the odom frame (else the origin), its orientation the identity (not written)."""
    T = ts.types
    ros1 = "seq" in T["std_msgs/msg/Header"].__dataclass_fields__
    V3, Q, P = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Point"]
    z36 = np.zeros(36)
    n = len(odometer)
    enu = odometer[["east_m", "north_m", "up_m"]].to_numpy() if "east_m" in odometer else np.zeros((n, 3))
    for k, (t, v) in enumerate(zip(odometer[S.T].to_numpy(), odometer["speed_mps"].to_numpy())):
        hdr = T["std_msgs/msg/Header"](**({"seq": 0} if ros1 else {}), stamp=_stamp(ts, t), frame_id="odom")
        pose = T["geometry_msgs/msg/PoseWithCovariance"](pose=T["geometry_msgs/msg/Pose"](
            position=P(x=enu[k, 0], y=enu[k, 1], z=enu[k, 2]), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0)),
            covariance=z36)
        twist = T["geometry_msgs/msg/TwistWithCovariance"](twist=T["geometry_msgs/msg/Twist"](
            linear=V3(x=float(v), y=0.0, z=0.0), angular=V3(x=0.0, y=0.0, z=0.0)), covariance=z36)
        yield "/odom", "nav_msgs/msg/Odometry", t, T["nav_msgs/msg/Odometry"](
            header=hdr, child_frame_id="base_link", pose=pose, twist=twist)


def write_bag(car, path, ros1: bool, odometer=None):
    """The first SPAN_S of the drive as a ROS 1 ``.bag`` file or a ROS 2 bag folder (topics /imu/data, /fix,
    /fix_velocity; with an ``odometer`` DataFrame (``t_s``, ``speed_mps``) also /odom, ``nav_msgs/Odometry``)."""
    from rosbags.rosbag1 import Writer as Writer1  # noqa: PLC0415 (rosbags only for bags)
    from rosbags.rosbag2 import Writer as Writer2  # noqa: PLC0415
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    w = Writer1(path) if ros1 else Writer2(path, version=8)
    conns = {}
    with w:
        msgs = list(_messages(ts, car)) + ([] if odometer is None else list(_odometry_messages(ts, odometer)))
        for topic, mtype, t, msg in sorted(msgs, key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, mtype, typestore=ts)
            data = ts.serialize_ros1(msg, mtype) if ros1 else ts.serialize_cdr(msg, mtype)
            w.write(conns[topic], int(round((t + UNIX_GPS0_S - LEAP_S) * 1e9)), data)
    return path


def write_gnsslogger(car, path):
    """UncalGyro/UncalAccel rows (phone axes, R_phone_b = R_B_PHONE_DEFAULT.T) and 1 Hz Fix rows of the first
    SPAN_S seconds."""
    t0 = car.imu[S.T].iloc[0]
    imu = car.imu[car.imu[S.T] < t0 + SPAN_S]
    R_phone_b = R_B_PHONE_DEFAULT.T
    w, f = imu[S.GYRO].to_numpy() @ R_phone_b.T, imu[S.ACC].to_numpy() @ R_phone_b.T
    rows = ["# Version: v3.0.5.6 Platform: 13 Manufacturer: test Model: Boulder-car-as-phone"]
    for k, t in enumerate(imu[S.T].to_numpy()):
        utc_ms, e_ns = int(round((t + UNIX_GPS0_S - LEAP_S) * 1e3)), int(round((t - DEVICE_OFFSET_S) * 1e9))
        rows.append(f"UncalGyro,{utc_ms},{e_ns},{w[k, 0]:.17g},{w[k, 1]:.17g},{w[k, 2]:.17g},0.0,0.0,0.0")
        rows.append(f"UncalAccel,{utc_ms},{e_ns},{f[k, 0]:.17g},{f[k, 1]:.17g},{f[k, 2]:.17g},0.0,0.0,0.0")
    g = car.gnss[(car.gnss[S.T] < t0 + SPAN_S) & (np.abs(car.gnss[S.T] - np.round(car.gnss[S.T])) < 1e-3)]
    for _, r in g.iterrows():
        utc_ms, e_ns = int(round((r[S.T] + UNIX_GPS0_S - LEAP_S) * 1e3)), int(round((r[S.T] - DEVICE_OFFSET_S) * 1e9))
        v_n, v_e = r[S.VEL[0]], r[S.VEL[1]]
        rows.append(f"Fix,GPS,{r[S.LAT]:.12f},{r[S.LON]:.12f},{r[S.H]:.4f},{np.hypot(v_n, v_e):.3f},0.5,"
                    f"{np.degrees(np.arctan2(v_e, v_n)) % 360:.2f},{utc_ms},0.1,5.0,{e_ns},1.0,0")
    path.write_text("\n".join(rows) + "\n")
    return path


#: the [dataset] section of each example config (the rest: the Boulder car's noise settings)
_DATASETS = {
    "nmea": '''[dataset]
name = "example-nmea"
kind = "files"
[dataset.imu]
path = "{imu}"
format = "csv"
columns = {{ t = "gpst_unix_s", gyro_x = "gyro_x_rps", gyro_y = "gyro_y_rps", gyro_z = "gyro_z_rps", acc_x = "acc_x_mps2", acc_y = "acc_y_mps2", acc_z = "acc_z_mps2" }}
time = "gpst-unix"
time_offset_s = -0.125
R_b_sensor = {R}
[dataset.gnss]
path = "drive.nmea"
format = "nmea"
lever_arm_b_m = [0.0, -0.05, 0.0]
''',
    "gnsslogger": '''[dataset]
name = "example-gnsslogger"
kind = "files"
t_end_s = {t_end}
[dataset.imu]
path = "gnss_log.txt"
format = "gnsslogger"
# the IMU's logging delay was removed when these files were written: the streams' offset is stated, zero
time_offset_s = 0.0
[dataset.gnss]
path = "gnss_log.txt"
format = "gnsslogger"
lever_arm_b_m = [0.0, -0.05, 0.0]
''',
    "rosbag": '''[dataset]
name = "example-rosbag"
kind = "files"
t_end_s = {t_end}
[dataset.imu]
path = "drive_bag"
format = "rosbag"
topic = "/imu/data"
# the IMU's logging delay was removed when this bag was written: the streams' offset is stated, zero
time_offset_s = 0.0
[dataset.gnss]
path = "drive_bag"
format = "rosbag"
velocity_topic = "/fix_velocity"
lever_arm_b_m = [0.0, -0.05, 0.0]
''',
}


def write_examples(folder: str | Path) -> list[Path]:
    """Write the example files and their configs (``nmea.toml``, ``gnsslogger.toml``, ``rosbag.toml``) into
    ``folder``; the truth of each is the shipped RTK track. Returns the configs."""
    from .config import load_config  # noqa: PLC0415 (the writers above need no config machinery)
    from .datasets import data_dir, load_dataset  # noqa: PLC0415
    from .pipeline import REPO_CONFIGS  # noqa: PLC0415

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    base_path = REPO_CONFIGS / "rtklib-car-files.toml"
    car = load_dataset(load_config(base_path).dataset)
    write_nmea(car.gnss, folder / "drive.nmea", with_gst=False)
    write_gnsslogger(car, folder / "gnss_log.txt")
    write_bag(car, folder / "drive_bag", ros1=False)
    base = base_path.read_text(encoding="utf-8")
    rest = base[base.index("\n[imu]"):]
    pos = (data_dir() / "rtklib_car" / "gnss_1934_sf.pos").resolve().as_posix()
    R = np.round(load_config(base_path).dataset.imu["R_b_sensor"], 12).tolist()
    out = []
    for name, ds in _DATASETS.items():
        text = ds.format(imu=(data_dir() / "rtklib_car" / "imu_1934_gpst.csv").resolve().as_posix(), R=R,
                         t_end=SPAN_S - 5.0)
        truth = f'[dataset.truth]\npath = "{pos}"\nformat = "rtklib-pos"\nlever_arm_b_m = [0.0, -0.05, 0.0]\n'
        gnss_sig = 'sigma_h_m = 0.02\nsigma_v_m = 0.04\n' if name == "nmea" else ""
        p = folder / f"{name}.toml"
        p.write_text(f"# example written by python -m fgnav.examples: the Boulder car drive as {name} files\n"
                     f'backend = "ekf"\n\n{text}{gnss_sig}{truth}{rest}', encoding="utf-8")
        out.append(p)
    return out


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit("usage: python -m fgnav.examples DIR")
    for path in write_examples(sys.argv[1]):
        print(f"fgnav run {path}")
