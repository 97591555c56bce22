"""Trajectory files for outside tools, written beside ``solution.csv``: a KF-GINS ``.nav`` and a TUM file.

- ``solution.nav``: the KF-GINS truth layout (``week sow lat lon h vN vE vD roll pitch yaw``;
  :func:`fgnav.io.kfgins.write_kfgins_nav`), so that KF-GINS/OB-GINS scripts and ``fgnav evaluate`` read it.
- ``solution.tum``: ``t x y z qx qy qz qw`` (TUM RGB-D / evo format): ``t`` GPS seconds; position in metres in a
  local ENU frame about the first row (that origin is the ``# origin`` comment line); the quaternion is
  ``q_enu_flu`` of the body (x forward, y left, z up; ROS REP 103), ``R_enu_flu = R_enu_ned · R_ned_b · R_frd_flu``.

Only rows with attitude are written (the ``gnss`` baseline has none: no file).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..frames import R_ENU_NED, ecef_to_enu, lla_to_ecef
from ..rotations import R_to_quat, euler_to_R
from ..util import atomic_open
from .kfgins import write_kfgins_nav
from .textout import write_text_table

#: R_frd_flu: forward-right-down <- forward-left-up
R_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def _with_attitude(traj: pd.DataFrame) -> pd.DataFrame:
    cols = [S.T, S.LAT, S.LON, S.H, *S.VEL, *S.ATT]
    if any(c not in traj for c in cols):
        return traj.iloc[:0]
    return traj.loc[traj[cols].notna().all(axis=1), cols].reset_index(drop=True)


def write_tum(traj: pd.DataFrame, path: str | Path) -> Path | None:
    """Write ``traj`` (solution/truth schema with attitude) as a TUM file; None (nothing written) without rows."""
    rows = _with_attitude(traj)
    if rows.empty:
        return None
    lat, lon, h = (np.radians(rows[S.LAT].to_numpy()), np.radians(rows[S.LON].to_numpy()), rows[S.H].to_numpy())
    ref = (float(lat[0]), float(lon[0]), float(h[0]))
    enu = ecef_to_enu(lla_to_ecef(lat, lon, h), ref)
    att = np.radians(rows[S.ATT].to_numpy())
    R_enu_flu = R_ENU_NED @ euler_to_R(att[:, 0], att[:, 1], att[:, 2]) @ R_FRD_FLU
    q = R_to_quat(R_enu_flu)                                   # (n, 4) w, x, y, z
    table = np.column_stack([rows[S.T].to_numpy(), enu, q[:, 1:], q[:, :1]])
    path = Path(path)
    with atomic_open(path) as f:
        f.write(f"# origin lat_deg lon_deg h_m {np.degrees(ref[0])!r} {np.degrees(ref[1])!r} {ref[2]!r}\n")
        write_text_table(f, list(table.T), " ", nan_empty=False)
    return path


def write_nav(traj: pd.DataFrame, path: str | Path) -> Path | None:
    """Write ``traj`` as a KF-GINS ``.nav`` file; None (nothing written) without rows that have attitude."""
    rows = _with_attitude(traj)
    if rows.empty:
        return None
    path = Path(path)
    write_kfgins_nav(path, rows)     # atomic (a temporary file renamed into place)
    return path


def write_tracks(traj: pd.DataFrame, out_dir: str | Path, stem: str = "solution") -> list[Path]:
    """``<stem>.nav`` and ``<stem>.tum`` in ``out_dir``; returns the files written."""
    out = [write_nav(traj, Path(out_dir) / f"{stem}.nav"), write_tum(traj, Path(out_dir) / f"{stem}.tum")]
    return [p for p in out if p is not None]
