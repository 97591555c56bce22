"""EKF output: Solution trajectory frames, covariance blocks, the info dict, invalid-row marking and the
innovations frame.

Output: one row per epoch (the GNSS fixes, and the constraint grid where there is no fix, e.g. in outages) or,
with ``ekf.output = "imu"``, one per IMU sample; sigmas from P (attitude sigmas through the Euler-angle Jacobian;
the conversion is :mod:`fgnav.backends.ekf.traj_kernel`); ``Solution.innovations`` holds every linearised
measurement (innovation, its sigma, normalised value, NIS, accepted). Output rows from the last GNSS fix that passed the gate before a gate-run reset or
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
from ...rotations import R_to_euler
from ...types import InitialState
from .filter import _Filter
from .traj_kernel import N_OUT, convert_rows


#: rows converted at a time by :func:`traj_into` (bounds the temporaries of IMU-rate output: 152 B a row)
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
    every column of :data:`_TRAJ_COLUMNS`, TRAJ_CHUNK rows at a time; returns n. The conversion (LLA, NED
    velocity with up positive, roll/pitch/heading, the sigmas from the blocks rotated to NED, the attitude sigmas
    through the Euler-angle Jacobian M(φ, θ) R_b_n) is :func:`fgnav.backends.ekf.traj_kernel.convert_rows`."""
    idx = np.arange(len(t)) if rows is None else np.asarray(rows, np.int64)
    n = idx.size
    arrays = [np.asarray(x, float) for x in (t, r, v, q)]
    Pb = np.asarray(Pb)
    for i in range(0, n, TRAJ_CHUNK):
        k = idx[i:i + TRAJ_CHUNK]
        out = np.empty((N_OUT, k.size))
        convert_rows(*arrays, Pb, k, out)
        for c, x in zip(_TRAJ_COLUMNS, out):
            cols[c][at + i:at + i + k.size] = x
    return n


def warm_up_traj(imu_rate: bool, epochs: bool) -> None:
    """Compile (or load from numba's disk cache) the conversion kernel for the covariance blocks the run converts:
    float32 (``imu_rate``: ``ekf.output = "imu"``, the kernel's store), float64 (``epochs``: the epoch records)."""
    for dtype, used in ((np.float32, imu_rate), (np.float64, epochs)):
        if used:
            _traj(np.zeros(1), np.ones((1, 3)), np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]),
                  np.zeros((1, 3, 3, 3), dtype))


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
