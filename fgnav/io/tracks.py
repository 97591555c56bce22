"""Trajectory files for outside tools, written beside ``solution.csv``: a KF-GINS ``.nav`` and a TUM file.

- ``solution.nav``: the KF-GINS truth layout (``week sow lat lon h vN vE vD roll pitch yaw``;
  :func:`fgnav.io.kfgins.write_kfgins_nav`), so that KF-GINS/OB-GINS scripts and ``fgnav evaluate`` read it.
- ``solution.tum``: ``t x y z qx qy qz qw`` (TUM RGB-D / evo format): ``t`` GPS seconds; position in metres in a
  local ENU frame about the first row (that origin is the ``# origin`` comment line); the quaternion is
  ``q_enu_flu`` of the body (x forward, y left, z up; ROS REP 103), ``R_enu_flu = R_enu_ned · R_ned_b · R_frd_flu``.
  Fixed decimals (:data:`TUM_DECIMALS`, :func:`fgnav.io.textout.write_fixed_table`): ``t`` to 1 ns, position to
  1 µm, quaternion to 1e-9.

Only rows with attitude are written (the ``gnss`` baseline has none: no file).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..frames import R_ENU_NED, ecef_to_enu, lla_to_ecef
from ..rotations import R_to_quat, quat_mul
from ..util import atomic_open
from .kfgins import write_kfgins_nav
from .textout import write_fixed_table

#: R_frd_flu: forward-right-down <- forward-left-up
R_FRD_FLU = np.diag([1.0, -1.0, -1.0])


#: q_enu_ned and q_frd_flu (scalar first): the constant rotations about the body's NED attitude
Q_ENU_NED, Q_FRD_FLU = R_to_quat(R_ENU_NED), R_to_quat(R_FRD_FLU)

#: rows converted and written at a time (bounds the temporaries of a full-rate solution: ≈ 1 kB a row)
TRACK_CHUNK = 1 << 14
#: the columns a track row needs
_TRACK_COLUMNS = (S.T, S.LAT, S.LON, S.H, *S.VEL, *S.ATT)
#: decimals of the TUM columns ``t x y z qx qy qz qw``: time to 1 ns (GPS seconds above 2^23 s read back bit for
#: bit: their double's spacing is wider than 1e-9 s), ENU position to 1 µm, the quaternion to 1e-9 (≈ 2e-9 rad)
TUM_DECIMALS = (9, 6, 6, 6, 9, 9, 9, 9)


def _attitude_rows(traj: pd.DataFrame) -> np.ndarray:
    """(k,) indices of the rows of ``traj`` with time, position, velocity and attitude (none when a column is
    missing)."""
    if any(c not in traj for c in _TRACK_COLUMNS):
        return np.zeros(0, np.int64)
    ok = np.ones(len(traj), bool)
    for c in _TRACK_COLUMNS:
        ok &= traj[c].notna().to_numpy()
    return np.flatnonzero(ok)


def _chunks(traj: pd.DataFrame, rows: np.ndarray) -> Iterator[dict[str, np.ndarray]]:
    """The track columns of ``traj`` at ``rows``, TRACK_CHUNK rows at a time, as arrays by column name (views of
    the frame's columns where the rows are contiguous)."""
    cols = {c: traj[c].to_numpy(float) for c in _TRACK_COLUMNS}
    for i in range(0, rows.size, TRACK_CHUNK):
        k = rows[i:i + TRACK_CHUNK]
        sel = slice(int(k[0]), int(k[-1]) + 1) if k[-1] - k[0] == k.size - 1 else k
        yield {c: x[sel] for c, x in cols.items()}


def _q_ned_b(roll_rad: np.ndarray, pitch_rad: np.ndarray, heading_rad: np.ndarray) -> np.ndarray:
    """(n, 4) ``q_ned_b`` (scalar first) of z-y-x Euler angles: :func:`fgnav.rotations.euler_to_R` as a
    quaternion, from the half-angles (no rotation matrix)."""
    cr, sr = np.cos(0.5 * roll_rad), np.sin(0.5 * roll_rad)
    cp, sp = np.cos(0.5 * pitch_rad), np.sin(0.5 * pitch_rad)
    cy, sy = np.cos(0.5 * heading_rad), np.sin(0.5 * heading_rad)
    return np.stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                     cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy], axis=-1)


def _tum_table(rows, ref: tuple[float, float, float]) -> list[np.ndarray]:
    """The TUM columns ``t x y z qx qy qz qw`` of ``rows`` (arrays by column name; ENU about ``ref`` = (lat, lon
    [rad], h [m])). The quaternion ``q_enu_flu = q_enu_ned ⊗ q_ned_b ⊗ q_frd_flu``, scalar made >= 0."""
    lat, lon, h = np.radians(rows[S.LAT]), np.radians(rows[S.LON]), rows[S.H]
    enu = ecef_to_enu(lla_to_ecef(lat, lon, h), ref)
    q = quat_mul(quat_mul(Q_ENU_NED, _q_ned_b(*(np.radians(rows[c]) for c in S.ATT))), Q_FRD_FLU)
    q *= np.where(q[:, :1] < 0.0, -1.0, 1.0)
    return [rows[S.T], *enu.T, q[:, 1], q[:, 2], q[:, 3], q[:, 0]]


def write_tum(traj: pd.DataFrame, path: str | Path) -> Path | None:
    """Write ``traj`` (solution/truth schema with attitude) as a TUM file; None (nothing written) without rows.
    Converted and written TRACK_CHUNK rows at a time."""
    rows = _attitude_rows(traj)
    if rows.size == 0:
        return None
    first = rows[0]
    ref = (float(np.radians(traj[S.LAT].to_numpy()[first])), float(np.radians(traj[S.LON].to_numpy()[first])),
           float(traj[S.H].to_numpy()[first]))
    path = Path(path)
    with atomic_open(path) as f:
        f.write(f"# origin lat_deg lon_deg h_m {float(np.degrees(ref[0]))!r} {float(np.degrees(ref[1]))!r} "
                f"{ref[2]!r}\n")
        for part in _chunks(traj, rows):
            write_fixed_table(f, _tum_table(part, ref), TUM_DECIMALS, " ")
    return path


def write_nav(traj: pd.DataFrame, path: str | Path) -> Path | None:
    """Write ``traj`` as a KF-GINS ``.nav`` file; None (nothing written) without rows that have attitude.
    Written TRACK_CHUNK rows at a time, atomically (a temporary file renamed into place)."""
    rows = _attitude_rows(traj)
    if rows.size == 0:
        return None
    path = Path(path)
    with atomic_open(path) as f:
        for part in _chunks(traj, rows):
            write_kfgins_nav(f, part)
    return path


def write_tracks(traj: pd.DataFrame, out_dir: str | Path, stem: str = "solution") -> list[Path]:
    """``<stem>.nav`` and ``<stem>.tum`` in ``out_dir``; returns the files written."""
    out = [write_nav(traj, Path(out_dir) / f"{stem}.nav"), write_tum(traj, Path(out_dir) / f"{stem}.tum")]
    return [p for p in out if p is not None]
