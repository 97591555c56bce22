"""EKF output: Solution trajectory frames, covariance blocks, the Euler-angle Jacobian, the info dict, invalid-row
marking and the innovations frame.

Output: one row per epoch (the GNSS fixes, and the constraint grid where there is no fix, e.g. in outages) or,
with ``ekf.output = "imu"``, one per IMU sample; sigmas from P (attitude sigmas through the Euler-angle Jacobian of
:func:`_euler_jacobian`); ``Solution.innovations`` holds every linearised measurement (innovation, its sigma,
normalised value, NIS, accepted). Output rows from the last GNSS fix that passed the gate before a gate-run reset or
a divergence up to that event are marked ``valid = False`` (:func:`_mark_invalid`: the state was wrong there and its
sigmas did not know it).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from ... import schema as S
from ...constants import DEG
from ...frames import R_ned_ecef, ecef_to_lla
from ...ins.error_model import Err
from ...ins.noise import DEG_PER_H, MG
from ...models.stream import T_EPS_S
from ...rotations import R_to_euler, quat_to_R
from ...types import InitialState
from .filter import _Filter


def _euler_jacobian(R_n_b: np.ndarray) -> np.ndarray:
    """∂(roll, pitch, heading)/∂δn for a left NED perturbation, shape (n, 3, 3): M(φ, θ) R_b_n."""
    eul = R_to_euler(R_n_b)
    sr, cr = np.sin(eul[:, 0]), np.cos(eul[:, 0])
    tp, cp = np.tan(eul[:, 1]), np.cos(eul[:, 1])
    M = np.zeros((eul.shape[0], 3, 3))
    M[:, 0, 0] = 1.0
    M[:, 0, 1] = sr * tp
    M[:, 0, 2] = cr * tp
    M[:, 1, 1] = cr
    M[:, 1, 2] = -sr
    M[:, 2, 1] = sr / cp
    M[:, 2, 2] = cr / cp
    return M @ np.swapaxes(R_n_b, 1, 2)


#: rows converted at a time by :func:`traj_into` (bounds the temporaries of IMU-rate output: ≈ 0.8 kB a row)
TRAJ_CHUNK = 16_384


def _traj(t, r, v, q, Pb, rows: np.ndarray | None = None) -> pd.DataFrame:
    """Solution DataFrame from ECEF states (N, 3), quaternions (N, 4) and pos/vel/att blocks (N, 3, 3, 3) float32 or
    float64; ``rows`` (n,): the rows of those arrays to convert (default all). Converted by :func:`traj_into` into
    the preallocated columns of the frame: no full-length temporaries, no concatenation."""
    n = len(t) if rows is None else len(rows)
    cols = {c: np.empty(n) for c in _TRAJ_COLUMNS}
    traj_into(cols, 0, t, r, v, q, Pb, rows)
    return pd.DataFrame(cols, copy=False)


def traj_into(cols: dict[str, np.ndarray], at: int, t, r, v, q, Pb, rows: np.ndarray | None = None) -> int:
    """Convert the ``rows`` (default all) of the state arrays (as :func:`_traj`) into ``cols[c][at:at + n]`` for
    every column of :data:`_TRAJ_COLUMNS`, TRAJ_CHUNK rows at a time; returns n."""
    idx = np.arange(len(t)) if rows is None else np.asarray(rows)
    n = idx.size
    for i in range(0, n, TRAJ_CHUNK):
        k = idx[i:i + TRAJ_CHUNK]
        contiguous = k.size and k[-1] - k[0] == k.size - 1
        sel = slice(int(k[0]), int(k[-1]) + 1) if contiguous else k
        part = _traj_chunk(t[sel], r[sel], v[sel], q[sel], np.asarray(Pb[sel], float))
        for c, x in part.items():
            cols[c][at + i:at + i + k.size] = x
    return n


def _traj_chunk(t, r, v, q, Pb) -> dict[str, np.ndarray]:
    """:func:`_traj` for at most TRAJ_CHUNK rows: LLA, NED velocity (up positive), roll/pitch/heading, sigmas."""
    lat, lon, h = ecef_to_lla(r)
    R_n_e = R_ned_ecef(lat, lon)
    vel_ned = np.einsum("nij,nj->ni", R_n_e, v)
    R_n_b = R_n_e @ quat_to_R(q)
    eul = R_to_euler(R_n_b)
    R_e_n = np.swapaxes(R_n_e, 1, 2)
    P_pos = R_n_e @ Pb[:, 0] @ R_e_n
    P_vel = R_n_e @ Pb[:, 1] @ R_e_n
    J = _euler_jacobian(R_n_b) @ R_n_e
    P_att = J @ Pb[:, 2] @ np.swapaxes(J, 1, 2)
    out = {S.T: t, S.LAT: lat / DEG, S.LON: lon / DEG, S.H: h,
           S.VEL[0]: vel_ned[:, 0], S.VEL[1]: vel_ned[:, 1], S.VEL[2]: -vel_ned[:, 2],
           S.ATT[0]: eul[:, 0] / DEG, S.ATT[1]: eul[:, 1] / DEG, S.ATT[2]: np.mod(eul[:, 2] / DEG, 360.0)}
    for i, c in enumerate(S.POS_SIGMA):
        out[c] = np.sqrt(np.maximum(P_pos[:, i, i], 0.0))
    for i, c in enumerate(S.VEL_SIGMA):
        out[c] = np.sqrt(np.maximum(P_vel[:, i, i], 0.0))
    for i, c in enumerate(S.ATT_SIGMA):
        out[c] = np.sqrt(np.maximum(P_att[:, i, i], 0.0)) / DEG
    return out


#: the columns of :func:`_traj`, in order
_TRAJ_COLUMNS = (S.T, S.LAT, S.LON, S.H, *S.VEL, *S.ATT, *S.POS_SIGMA, *S.VEL_SIGMA, *S.ATT_SIGMA)


def _blocks(P9: np.ndarray) -> np.ndarray:
    """(n, 9, 9) -> (n, 3, 3, 3) diagonal pos/vel/att blocks."""
    return np.stack([P9[:, Err.POS, Err.POS], P9[:, Err.VEL, Err.VEL], P9[:, Err.ATT, Err.ATT]], axis=1)


def _mark_invalid(traj: pd.DataFrame, info: dict) -> pd.DataFrame:
    """Column ``valid``: False inside ``info["invalid_intervals_s"]`` (module docstring)."""
    t = traj[S.T].to_numpy()
    valid = np.ones(t.size, bool)
    for a, b in info.get("invalid_intervals_s", []):
        valid &= ~((t > a + T_EPS_S) & (t <= b + T_EPS_S))
    traj["valid"] = valid
    info["invalid_rows"] = int((~valid).sum())
    return traj


def _info(f: _Filter, init: InitialState, stream_info: dict) -> dict:
    """``Solution.info`` of a forward pass: layout, counts, final estimates (biases, scale factors, installation)."""
    nom, lay = f.nom, f.layout
    info = {"n_states": lay.n, "n_core_states": lay.n_core, "alignment": init.info, **f.calib_info,
            "update_counts": dict(sorted(f.counts.items())), **stream_info}
    info["aiding_counts"] = f.policy.summary()
    info["rejected_counts"] = info["aiding_counts"]["rejected"]
    info["downweighted_counts"] = info["aiding_counts"]["downweighted"]
    pc = f.cfg.aiding.policy
    info["robust_kernel"] = {"kernel": pc.robust_kernel, "k": pc.robust_k}
    info["final_gyro_bias_deg_per_h"] = ((nom.bg + nom.bg0) / DEG_PER_H).tolist()
    info["final_acc_bias_mg"] = ((nom.ba + nom.ba0) / MG).tolist()
    if lay.n_core >= 21:
        info["final_gyro_sf_ppm"] = (nom.sg * 1e6).tolist()
        info["final_acc_sf_ppm"] = (nom.sa * 1e6).tolist()
    estimated = []
    if lay.lever is not None:
        estimated.append("lever_arm")
        info["lever_arm_estimated_b_m"] = nom.calib.lever_arm_b_m.tolist()
        info["lever_arm_sigma_b_m"] = np.sqrt(np.diag(f.P[lay.lever, lay.lever])).tolist()
    if lay.mount is not None:
        estimated.append("mounting")
        info["mounting_estimated_rpy_deg"] = (R_to_euler(nom.calib.R_v_b) / DEG).tolist()
        info["mounting_sigma_deg"] = (np.sqrt(np.diag(f.P[lay.mount, lay.mount])) / DEG).tolist()
    if lay.nhc_point is not None:
        estimated.append("nhc_point")
        info["nhc_point_estimated_b_m"] = nom.calib.nhc_point_b_m.tolist()
        info["nhc_point_sigma_b_m"] = np.sqrt(np.diag(f.P[lay.nhc_point, lay.nhc_point])).tolist()
    info["estimated_installation"] = estimated
    if lay.gnss_err is not None:
        lat, lon, _ = ecef_to_lla(nom.r)
        info["gnss_err_final_ned_m"] = (R_ned_ecef(lat, lon) @ nom.calib.gnss_err_w_m).tolist()
    info["final_P_min_eigenvalue"] = float(np.linalg.eigvalsh(f.P).min())
    return info


def _innovations(f: _Filter) -> pd.DataFrame:
    """Every linearised measurement of the run, one row per component (module docstring)."""
    return pd.DataFrame(f.innov, columns=[S.T, "kind", "component", "innovation", "sigma", "normalized",
                                          "accepted", "nis"])


def epoch_rows(rec, a: int, b: int) -> pd.DataFrame:
    """Solution rows of the recorded epochs ``[a, b)`` of ``rec`` (:class:`fgnav.backends.ekf.filter._Record`)."""
    return _traj(np.array(rec.t[a:b]), np.array(rec.r[a:b]), np.array(rec.v[a:b]), np.array(rec.q[a:b]),
                 _blocks(np.array(rec.Pb[a:b])))
