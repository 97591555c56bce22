"""ROS 1 (``.bag``) and ROS 2 (folder with ``metadata.yaml``) bags, read with the pure-Python ``rosbags``.

- ``sensor_msgs/Imu``: ``angular_velocity`` [rad/s] and ``linear_acceleration`` [m/s², specific force: +g up at
  rest, REP 145] in the message's frame, which by ROS convention (REP 103) is forward-left-up: the files loader's
  default ``R_b_sensor`` for a bag is ``diag(1, -1, -1)`` (FLU -> FRD).
- ``sensor_msgs/NavSatFix``: latitude, longitude [deg], altitude [m above the WGS84 ellipsoid, REP 145]; the
  diagonal of ``position_covariance`` (ENU, m²) gives the sigmas when its type is not UNKNOWN; fixes with
  ``status.status < 0`` (no fix) are dropped.
- ``geometry_msgs/TwistStamped`` (``velocity_topic``): ENU linear velocity [m/s], joined to the fix of the same
  stamp (within 1 ms).
- ``nav_msgs/Odometry`` (odometer stream): the forward speed is ``twist.twist.linear.x`` [m/s], the velocity of the
  ``child_frame_id`` frame in its own axes (REP 105: x forward), signed (negative in reverse). A
  ``geometry_msgs/TwistStamped`` topic can be the odometer instead when it is stated by name (``topic``): its
  ``twist.linear.x`` is then taken as the forward speed in the vehicle frame (the GNSS ``velocity_topic`` is ENU:
  never an odometer by default). As a truth (``origin_llh`` stated), its ``pose.pose.position`` is taken as ENU
  metres about that origin (the ``header.frame_id`` frame must be a local ENU frame, REP 105 ``map``/``odom``
  anchored there); the orientation is not read (the truth then has positions only).

Time stamps are the messages' ``header.stamp`` (seconds + nanoseconds), returned as they are: the caller's time base
maps them (``unix-utc`` by default for bags). A topic is chosen by name, or is the only one of its message type.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from .common import warn

IMU_TYPES = ("sensor_msgs/msg/Imu", "sensor_msgs/Imu")
FIX_TYPES = ("sensor_msgs/msg/NavSatFix", "sensor_msgs/NavSatFix")
TWIST_TYPES = ("geometry_msgs/msg/TwistStamped", "geometry_msgs/TwistStamped")
ODOMETRY_TYPES = ("nav_msgs/msg/Odometry", "nav_msgs/Odometry")
#: R_frd_flu: ROS body axes (forward-left-up) -> fgnav's FRD
R_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def _messages(path: Path, types: tuple[str, ...], topic: str | None):
    """(stamp_s, message) of one topic of the given types."""
    from rosbags.highlevel import AnyReader  # noqa: PLC0415 (rosbags only for bags)
    from rosbags.typesys import Stores, get_typestore  # noqa: PLC0415

    src = str(path)
    if not path.exists():
        raise FileNotFoundError(f"{src}: no such bag (file or folder)")
    try:
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except Exception as e:  # rosbags raises its own error classes for a damaged or foreign file
        raise S.InputError(f"not a readable ROS bag: {type(e).__name__}: {e}", src) from None
    try:
        conns = [c for c in reader.connections if c.msgtype in types and (topic is None or c.topic == topic)]
        topics = sorted({c.topic for c in conns})
        if len(topics) != 1:
            have = sorted({f"{c.topic} ({c.msgtype})" for c in reader.connections})
            what = f"no topic {topic!r} of type {types[0]}" if topic else (
                f"{len(topics)} topics of type {types[0]}" + (" (state dataset.<stream>.topic)" if topics else ""))
            raise S.InputError(f"{what}; the bag has {have}", src)
        out = []
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            st = msg.header.stamp
            out.append((st.sec + 1e-9 * (st.nanosec if hasattr(st, "nanosec") else st.nsec), msg))
    finally:
        reader.close()
    out.sort(key=lambda m: m[0])
    return out


def read_rosbag_imu(path: str | Path, topic: str | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t_stamp_s (n,), gyro_radps (n, 3), acc_mps2 (n, 3))`` in the message frame."""
    msgs = _messages(Path(path), IMU_TYPES, topic)
    t = np.array([m[0] for m in msgs])
    w = np.array([[m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z] for _, m in msgs])
    f = np.array([[m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z] for _, m in msgs])
    return t, w, f


def read_rosbag_speed(path: str | Path, topic: str | None = None) -> pd.DataFrame:
    """Odometry (or a named TwistStamped topic) -> ``t_s`` = the stamp in seconds (not yet on GPS time),
    ``speed_mps`` = ``linear.x`` (signed forward speed of the child frame) [m/s]."""
    path = Path(path)
    types = ODOMETRY_TYPES + (TWIST_TYPES if topic is not None else ())
    msgs = _messages(path, types, topic)
    # Odometry nests the twist with its covariance (twist.twist); TwistStamped holds it directly (twist)
    v = [(m.twist.twist if hasattr(m.twist, "twist") else m.twist).linear.x for _, m in msgs]
    return pd.DataFrame({S.T: np.array([t for t, _ in msgs], float), S.ODOMETER_REQUIRED[1]: np.array(v, float)})


def read_rosbag_odometry_enu(path: str | Path, topic: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(t_stamp_s (n,), pos_enu_m (n, 3))``: the Odometry pose positions in their (local ENU) frame."""
    msgs = _messages(Path(path), ODOMETRY_TYPES, topic)
    p = np.array([[m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z] for _, m in msgs])
    return np.array([t for t, _ in msgs], float), p.reshape(-1, 3)


def read_rosbag_fixes(path: str | Path, topic: str | None = None,
                      velocity_topic: str | None = None) -> pd.DataFrame:
    """NavSatFix (+ TwistStamped) -> GNSS frame with ``t_s`` = the stamp in seconds (not yet on GPS time)."""
    path = Path(path)
    rows = []
    for t, m in _messages(path, FIX_TYPES, topic):
        if m.status.status < 0:
            continue
        r = {S.T: t, S.LAT: m.latitude, S.LON: m.longitude, S.H: m.altitude}
        if m.position_covariance_type > 0:
            c = np.asarray(m.position_covariance, float).reshape(3, 3)
            r.update({S.POS_SIGMA[0]: np.sqrt(c[1, 1]), S.POS_SIGMA[1]: np.sqrt(c[0, 0]),
                      S.POS_SIGMA[2]: np.sqrt(c[2, 2])})
        rows.append(r)
    if not rows:
        raise S.InputError("no NavSatFix message with a fix (status >= 0)", str(path))
    df = pd.DataFrame(rows)
    if velocity_topic:
        tw = _messages(path, TWIST_TYPES, velocity_topic)
        tv = np.array([m[0] for m in tw])
        v_enu = np.array([[m.twist.linear.x, m.twist.linear.y, m.twist.linear.z] for _, m in tw])
        k = np.clip(np.searchsorted(tv, df[S.T].to_numpy()), 0, len(tv) - 1)
        k = np.where(np.abs(tv[np.maximum(k - 1, 0)] - df[S.T]) < np.abs(tv[k] - df[S.T]), np.maximum(k - 1, 0), k)
        ok = np.abs(tv[k] - df[S.T].to_numpy()) < 1e-3
        if ok.all():
            df[S.VEL[0]], df[S.VEL[1]], df[S.VEL[2]] = v_enu[k, 1], v_enu[k, 0], v_enu[k, 2]
        else:
            warn(f"{path}: {int((~ok).sum())} of {ok.size} fixes have no {velocity_topic} message of the same stamp "
                 f"(within 1 ms): the velocity is not used")
    return df
