"""Align a solution with the reference trajectory and form the differences solution − reference.

The reference (truth) is interpolated at the solution epochs:

* position linearly in ECEF (exact along straight chords; no trouble at the antimeridian or the poles),
* velocity (NED) linearly per component,
* attitude by quaternion slerp of ``q_ned_b`` (never through Euler angles, so 359° -> 1° passes through 0°),

only inside the truth's time span and never across a truth gap longer than ``max_gap_s``. The reference is then
moved from the point the truth describes (``Dataset.truth_lever_arm_b_m`` from the IMU, body FRD) to the point
being evaluated — the IMU, or the GNSS antenna (``Dataset.lever_arm_b_m``) for the raw ``gnss`` baseline:

    r_point = r_truth + R_ned_b (l_point − l_truth)            (rigid body, position)
    v_point = v_truth + R_ned_b (ω_nb_b × (l_point − l_truth))   (rigid body, velocity)

with ω_nb_b from the finite difference of the bracketing truth attitudes (the Earth-rate part, < 1e-4 m/s per
metre of lever arm, is neglected).

Differences are expressed in the local NED frame at the reference point and reported as north/east/up [m],
velocity north/east/up [m/s], and roll/pitch/heading Euler-angle differences [deg] wrapped to (-180, 180], as in
the thesis tables.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from .. import schema as S
from ..frames import R_ecef_ned, ecef_to_lla, lla_to_ecef
from ..rotations import (
    R_to_euler,
    log_so3,
    quat_conj,
    quat_from_rotvec,
    quat_mul,
    quat_to_R,
    wrap_180,
)
from ..results import POINT_ANTENNA, POINT_IMU  # the evaluation points
from ..types import Solution

DEG = np.pi / 180.0

#: difference columns of the error table, in thesis Table 5-4 order
POS_ERR = ["north_m", "east_m", "up_m"]
VEL_ERR = ["vel_north_mps", "vel_east_mps", "vel_up_mps"]
ATT_ERR = ["roll_deg", "pitch_deg", "heading_deg"]
ERROR_COLUMNS = [*POS_ERR, *VEL_ERR, *ATT_ERR]
#: solution standard-deviation column for each difference column
SIGMA_OF = dict(zip(ERROR_COLUMNS, [*S.POS_SIGMA, *S.VEL_SIGMA, *S.ATT_SIGMA]))
#: reference columns kept in the error frame (for figures): reference point, reference and solution heading
REF_COLUMNS = ["ref_lat_deg", "ref_lon_deg", "ref_h_m", "ref_heading_deg", "sol_heading_deg"]

#: default largest truth gap interpolated across: this multiple of the truth's median Δt
TRUTH_GAP_FACTOR = 5.0


class EvaluationWarning(UserWarning):
    """Something the evaluation could not do as asked (missing attitude for a lever arm, no overlap ...)."""


def quat_from_euler(roll_rad, pitch_rad, heading_rad) -> np.ndarray:
    """``q_ned_b`` (scalar first) of z-y-x Euler angles [rad], q = q_z(ψ) ⊗ q_y(θ) ⊗ q_x(φ); shape (..., 4)."""
    hr, hp, hy = 0.5 * np.asarray(roll_rad, float), 0.5 * np.asarray(pitch_rad, float), \
        0.5 * np.asarray(heading_rad, float)
    cr, sr, cp, sp, cy, sy = np.cos(hr), np.sin(hr), np.cos(hp), np.sin(hp), np.cos(hy), np.sin(hy)
    return np.stack([
        cy * cp * cr + sy * sp * sr,
        cy * cp * sr - sy * sp * cr,
        cy * sp * cr + sy * cp * sr,
        sy * cp * cr - cy * sp * sr,
    ], axis=-1)


def quat_slerp(q0: np.ndarray, q1: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation between unit quaternions (n, 4) at fractions ``tau`` (n,) in [0, 1].

    q(τ) = q0 ⊗ exp(τ log(q0* ⊗ q1)), taking the shorter arc (q1 flipped when q0·q1 < 0).
    """
    q0 = np.asarray(q0, float)
    q1 = np.asarray(q1, float)
    q1 = np.where((np.sum(q0 * q1, axis=-1) < 0)[..., None], -q1, q1)
    dq = quat_mul(quat_conj(q0), q1)
    vn = np.linalg.norm(dq[..., 1:], axis=-1)
    angle = 2.0 * np.arctan2(vn, dq[..., 0])
    axis = dq[..., 1:] / np.where(vn > 0, vn, 1.0)[..., None]
    rotvec = (angle * np.asarray(tau, float))[..., None] * axis
    q = quat_mul(q0, quat_from_rotvec(rotvec))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def resample_indices(t_s: np.ndarray, rate_hz: float) -> np.ndarray:
    """Indices of the epochs nearest to a regular grid of ``rate_hz`` on the data clock.

    The grid is the multiples of 1/rate_hz inside [t_s[0], t_s[-1]] (so that every backend is sampled at the
    same instants); a grid point takes the nearest epoch within half a period, none if the solution has a gap
    there, and an epoch is used at most once. ``rate_hz`` = 0 returns every index.

    Parameters
    ----------
    t_s : (n,) strictly increasing epoch times [s]
    rate_hz : grid rate [Hz]
    """
    t = np.asarray(t_s, float)
    if rate_hz <= 0 or t.size == 0:
        return np.arange(t.size)
    period = 1.0 / rate_hz
    k0, k1 = np.ceil(t[0] * rate_hz - 1e-9), np.floor(t[-1] * rate_hz + 1e-9)
    if k1 < k0:
        return np.array([int(np.argmin(np.abs(t - 0.5 * (t[0] + t[-1]))))])
    grid = np.arange(k0, k1 + 1) * period
    j = np.clip(np.searchsorted(t, grid), 1, t.size - 1) if t.size > 1 else np.zeros(grid.size, int)
    if t.size > 1:
        j = np.where(np.abs(t[j - 1] - grid) <= np.abs(t[j] - grid), j - 1, j)
    ok = np.abs(t[j] - grid) <= 0.5 * period + 1e-9
    return np.unique(j[ok])


def _truth_attitude(truth: pd.DataFrame) -> np.ndarray | None:
    """``q_ned_b`` (n, 4) of the truth rows (NaN rows where attitude is missing), None without attitude."""
    if not all(c in truth.columns for c in S.ATT):
        return None
    att = truth[S.ATT].to_numpy(float) * DEG
    if not np.isfinite(att).any():
        return None
    return quat_from_euler(att[:, 0], att[:, 1], att[:, 2])


def _bracket(t_tr: np.ndarray, t_s: np.ndarray, max_gap_s: float | None):
    """For each time: usable flag, index k of the truth sample with t_k <= t <= t_{k+1}, fraction τ."""
    if t_tr.size < 2:
        raise ValueError("the reference needs at least two epochs")
    dt_tr = np.diff(t_tr)
    if max_gap_s is None:
        max_gap_s = TRUTH_GAP_FACTOR * float(np.median(dt_tr))
    k = np.clip(np.searchsorted(t_tr, t_s, side="right") - 1, 0, t_tr.size - 2)
    on_sample = (t_s == t_tr[k]) | (t_s == t_tr[k + 1])  # a truth epoch next to a gap is still usable
    ok = (t_s >= t_tr[0]) & (t_s <= t_tr[-1]) & ((dt_tr[k] <= max_gap_s + 1e-9) | on_sample)
    tau = (t_s - t_tr[k]) / dt_tr[k]
    return ok, k, tau


def _reference_at(truth: pd.DataFrame, k: np.ndarray, tau: np.ndarray) -> dict:
    """Truth interpolated between samples k and k+1 at fractions τ: ``pos_ecef`` (n, 3) [m], ``vel_neu``
    (n, 3) north/east/up [m/s] or None, ``q_ned_b`` (n, 4) or None (NaN rows where attitude is missing),
    ``omega_nb_b`` (n, 3) [rad/s] or None (finite-difference body rate over the interval)."""
    t_tr = truth[S.T].to_numpy(float)
    pos_tr = lla_to_ecef(truth[S.LAT].to_numpy(float) * DEG, truth[S.LON].to_numpy(float) * DEG,
                         truth[S.H].to_numpy(float))
    out = {"pos_ecef": pos_tr[k] + tau[:, None] * (pos_tr[k + 1] - pos_tr[k]), "vel_neu": None,
           "q_ned_b": None, "omega_nb_b": None}
    if all(c in truth.columns for c in S.VEL):
        v = truth[S.VEL].to_numpy(float)
        out["vel_neu"] = v[k] + tau[:, None] * (v[k + 1] - v[k])
    q = _truth_attitude(truth)
    if q is not None:
        out["q_ned_b"] = quat_slerp(q[k], q[k + 1], tau)
        good = np.isfinite(q[k]).all(axis=1) & np.isfinite(q[k + 1]).all(axis=1)
        omega = np.full((k.size, 3), np.nan)
        if good.any():
            R0, R1 = quat_to_R(q[k[good]]), quat_to_R(q[k[good] + 1])
            omega[good] = log_so3(np.swapaxes(R0, -1, -2) @ R1) / (t_tr[k[good] + 1] - t_tr[k[good]])[:, None]
        out["omega_nb_b"] = omega
    return out


def _error_frame(sol: pd.DataFrame, pos_ref_ecef: np.ndarray, v_ref_neu: np.ndarray,
                 euler_ref_deg: np.ndarray) -> pd.DataFrame:
    """The error frame of :func:`compute_errors`: solution rows ``sol`` against the reference at the evaluated
    point (ECEF position (n, 3) [m], north-east-up velocity (n, 3) [m/s], roll/pitch/heading (n, 3) [deg])."""
    lat_ref, lon_ref, h_ref = ecef_to_lla(pos_ref_ecef)
    R_e_n = R_ecef_ned(lat_ref, lon_ref)
    # differences solution − reference in NED at the reference point: R_ned_ecef (x_sol − x_ref)
    pos_sol_ecef = lla_to_ecef(sol[S.LAT].to_numpy(float) * DEG, sol[S.LON].to_numpy(float) * DEG,
                               sol[S.H].to_numpy(float))
    d_ned = np.einsum("nji,nj->ni", R_e_n, pos_sol_ecef - pos_ref_ecef)
    out = pd.DataFrame({S.T: sol[S.T].to_numpy(float)})
    out["north_m"], out["east_m"], out["up_m"] = d_ned[:, 0], d_ned[:, 1], -d_ned[:, 2]
    dv = sol[S.VEL].to_numpy(float) - v_ref_neu
    for j, c in enumerate(VEL_ERR):
        out[c] = dv[:, j]
    datt = wrap_180(sol[S.ATT].to_numpy(float) - euler_ref_deg)
    for j, c in enumerate(ATT_ERR):
        out[c] = datt[:, j]
    for c in ERROR_COLUMNS:
        out[SIGMA_OF[c]] = sol[SIGMA_OF[c]].to_numpy(float)
    out["ref_lat_deg"], out["ref_lon_deg"], out["ref_h_m"] = lat_ref / DEG, lon_ref / DEG, h_ref
    out["ref_heading_deg"] = np.mod(euler_ref_deg[:, 2], 360.0)
    out["sol_heading_deg"] = np.mod(sol[S.ATT[2]].to_numpy(float), 360.0)
    return out


#: solution rows evaluated at a time by :func:`compute_errors`
ERROR_CHUNK = 50_000


def _errors_chunk(sol: pd.DataFrame, truth: pd.DataFrame, k: np.ndarray, tau: np.ndarray,
                  d_b: np.ndarray) -> tuple[pd.DataFrame, int, bool]:
    """The error frame of solution rows ``sol`` (bracketing truth samples ``k``, fractions ``tau``), the reference
    moved by ``d_b`` (body FRD [m]); returns (frame, rows dropped for lack of reference attitude, lever applied)."""
    n = k.size
    ref = _reference_at(truth, k, tau)
    pos_ref_ecef = ref["pos_ecef"]
    v_ref_neu = ref["vel_neu"] if ref["vel_neu"] is not None else np.full((n, 3), np.nan)
    if ref["q_ned_b"] is not None:
        att_ok = np.isfinite(ref["q_ned_b"]).all(axis=1)
        R_n_b = quat_to_R(np.where(att_ok[:, None], ref["q_ned_b"], [1.0, 0.0, 0.0, 0.0]))
        euler_ref_deg = np.where(att_ok[:, None], R_to_euler(R_n_b) / DEG, np.nan)
    else:
        att_ok = np.zeros(n, bool)
        R_n_b = np.broadcast_to(np.eye(3), (n, 3, 3))
        euler_ref_deg = np.full((n, 3), np.nan)
    # lever-arm transfer from the truth point to the evaluated point (rigid body)
    lever_applied, n_no_att = False, 0
    if np.any(d_b != 0.0) and n and ref["q_ned_b"] is not None:
        lat0, lon0, _ = ecef_to_lla(pos_ref_ecef)
        d_ned = R_n_b @ d_b                                                       # R_ned_b l [m]
        pos_ref_ecef = pos_ref_ecef + np.einsum("nij,nj->ni", R_ecef_ned(lat0, lon0), d_ned)
        dv_ned = np.einsum("nij,nj->ni", R_n_b, np.cross(ref["omega_nb_b"], d_b))  # R_ned_b (ω × l)
        v_ref_neu = v_ref_neu + dv_ned * np.array([1.0, 1.0, -1.0])
        pos_ref_ecef = np.where(att_ok[:, None], pos_ref_ecef, np.nan)
        v_ref_neu = np.where(att_ok[:, None], v_ref_neu, np.nan)
        lever_applied = True
        if not att_ok.all():
            keep = att_ok
            n_no_att = int((~keep).sum())
            sol, pos_ref_ecef, v_ref_neu = sol.loc[keep], pos_ref_ecef[keep], v_ref_neu[keep]
            euler_ref_deg = euler_ref_deg[keep]
    return _error_frame(sol, pos_ref_ecef, v_ref_neu, euler_ref_deg), n_no_att, lever_applied


def _concat_columns(parts: list[pd.DataFrame]) -> pd.DataFrame:
    """The chunks' frames as one frame, filled column by column into preallocated arrays (no concat copies)."""
    if len(parts) == 1:
        return parts[0]
    n = sum(len(p) for p in parts)
    cols = {c: np.empty(n, parts[0][c].dtype) for c in parts[0].columns}
    i = 0
    for p in parts:
        for c in cols:
            cols[c][i:i + len(p)] = p[c].to_numpy()
        i += len(p)
    return pd.DataFrame(cols, copy=False)


def compute_errors(traj: pd.DataFrame | Solution, truth: pd.DataFrame, *,
                   truth_lever_arm_b_m=None, point: str = POINT_IMU, antenna_lever_arm_b_m=None,
                   max_gap_s: float | None = None, rate_hz: float = 0.0) -> pd.DataFrame:
    """Differences solution − reference at the solution epochs that the truth covers.

    Parameters
    ----------
    traj : solution trajectory (:data:`fgnav.schema.SOLUTION_COLUMNS`) or a :class:`~fgnav.types.Solution`
    truth : reference trajectory (:data:`fgnav.schema.TRUTH_REQUIRED`, optional velocity and attitude)
    truth_lever_arm_b_m : (3,) point the truth describes, relative to the IMU, body FRD [m] (default zero)
    point : ``"imu"`` (default) or ``"antenna"``: the point the solution describes
    antenna_lever_arm_b_m : (3,) antenna relative to the IMU, body FRD [m]; needed for ``point="antenna"``
        (None: unknown, the IMU point is used with a warning)
    max_gap_s : largest truth gap interpolated across [s] (default :data:`TRUTH_GAP_FACTOR` × median truth Δt)
    rate_hz : if > 0, evaluate only the solution epochs nearest to a regular grid of this rate
        (:func:`resample_indices`), so that IMU-rate and GNSS-rate solutions weigh time alike

    Returns
    -------
    DataFrame with ``t_s``, :data:`ERROR_COLUMNS` (NaN where the solution or the reference lacks the quantity),
    the solution's sigma columns (:data:`SIGMA_OF`) and :data:`REF_COLUMNS`; one row per evaluated epoch.
    Its ``attrs`` hold ``point`` (the point actually evaluated) and ``lever_arm_applied``.
    """
    if isinstance(traj, Solution):
        traj = traj.traj
    missing = [c for c in S.SOLUTION_COLUMNS if c not in traj.columns]
    if missing:
        traj = traj.assign(**{c: np.nan for c in missing})
    if point not in (POINT_IMU, POINT_ANTENNA):
        raise ValueError(f"point must be 'imu' or 'antenna', got {point!r}")
    l_truth = np.zeros(3) if truth_lever_arm_b_m is None else np.asarray(truth_lever_arm_b_m, float).reshape(3)
    if point == POINT_ANTENNA and antenna_lever_arm_b_m is None:
        warnings.warn("antenna lever arm unknown: the antenna solution (e.g. raw GNSS fixes) is compared with "
                      "the reference at the IMU",
                      EvaluationWarning, stacklevel=2)
        point = POINT_IMU
    l_point = np.zeros(3) if point == POINT_IMU else np.asarray(antenna_lever_arm_b_m, float).reshape(3)
    d_b = l_point - l_truth  # evaluated point relative to the truth point, body FRD [m]

    # the (possibly IMU-rate) trajectory is never copied whole
    sol = traj if rate_hz <= 0 else traj.iloc[resample_indices(traj[S.T].to_numpy(float), rate_hz)]
    sol = sol.reset_index(drop=True)
    ok, k, tau = _bracket(truth[S.T].to_numpy(float), sol[S.T].to_numpy(float), max_gap_s)
    if not ok.any():
        warnings.warn("no solution epoch lies inside the reference's time span (or all fall in reference gaps)",
                      EvaluationWarning, stacklevel=2)
    rows = np.flatnonzero(ok)  # the solution rows evaluated (taken chunk by chunk below: no full copy)
    k, tau = k[ok], tau[ok]
    if np.any(d_b != 0.0) and k.size and _truth_attitude(truth) is None:
        warnings.warn(f"the reference has no attitude: cannot move it by the lever arm {d_b.tolist()} m "
                      f"(truth point -> {point}); comparing at the truth point", EvaluationWarning,
                      stacklevel=2)
    # row by row: chunks of ERROR_CHUNK rows bound the temporaries of IMU-rate solutions
    parts, n_no_att, lever_applied = [], 0, False
    for i in range(0, max(k.size, 1), ERROR_CHUNK):
        part, no_att, lever_applied = _errors_chunk(sol.iloc[rows[i:i + ERROR_CHUNK]], truth, k[i:i + ERROR_CHUNK],
                                                    tau[i:i + ERROR_CHUNK], d_b)
        parts.append(part)
        n_no_att += no_att
    if n_no_att:
        warnings.warn(f"{n_no_att} epoch(s) without reference attitude: the reference "
                      f"cannot be moved by the lever arm there; they are not evaluated",
                      EvaluationWarning, stacklevel=2)
    out = _concat_columns(parts)
    out.attrs["point"] = point
    out.attrs["lever_arm_applied"] = lever_applied
    return out


def evaluation_rows(t_s: np.ndarray, truth: pd.DataFrame, rate_hz: float, windows=()
                    ) -> tuple[np.ndarray, np.ndarray] | None:
    """The solution rows whose errors the metrics use, so that an IMU-rate solution is not evaluated whole.

    The metrics take the errors at every epoch :func:`compute_errors` evaluates, resampled to ``rate_hz``
    (:func:`resample_indices`), and at every such epoch inside ``windows`` (the outage maxima). Those are the
    epochs the truth covers (:func:`_bracket`) unless the reference attitude has gaps (then a lever-arm move also
    drops epochs, known only once they are evaluated).

    Parameters
    ----------
    t_s : (n,) solution epoch times [s], increasing
    truth : the reference trajectory
    rate_hz : evaluation rate [Hz]
    windows : (t_start_s, t_end_s) intervals, end excluded, whose every epoch is needed

    Returns
    -------
    (rows, pick): increasing solution row indices to evaluate, and the positions in ``rows`` of the resampled
    epochs; None where every row must be evaluated (``rate_hz`` <= 0, reference attitude with gaps, no epoch
    inside the truth).
    """
    q = _truth_attitude(truth)
    if rate_hz <= 0 or (q is not None and not np.isfinite(q).all()):
        return None
    t_s = np.asarray(t_s, float)
    ok = _bracket(truth[S.T].to_numpy(float), t_s, None)[0]
    covered = np.flatnonzero(ok)
    if covered.size == 0:
        return None
    resampled = covered[resample_indices(t_s[covered], rate_hz)]
    need = np.zeros(t_s.size, bool)
    need[resampled] = True
    for t0, t1 in windows:
        need |= ok & (t_s >= t0) & (t_s < t1)
    rows = np.flatnonzero(need)
    return rows, np.searchsorted(rows, resampled)


def interpolate_truth(truth: pd.DataFrame, t_s, max_gap_s: float | None = None) -> pd.DataFrame:
    """The truth interpolated at times ``t_s`` [s] (ECEF-linear position, linear velocity, slerped attitude).

    Returns a truth-schema DataFrame with one row per time (heading in [0, 360) deg); rows outside the
    truth's span or inside a gap longer than ``max_gap_s`` are NaN.
    """
    t_s = np.asarray(t_s, float)
    ok, k, tau = _bracket(truth[S.T].to_numpy(float), t_s, max_gap_s)
    ref = _reference_at(truth, k[ok], tau[ok])
    out = pd.DataFrame({S.T: t_s})
    lat, lon, h = ecef_to_lla(ref["pos_ecef"])
    for c, v in ((S.LAT, lat / DEG), (S.LON, lon / DEG), (S.H, h)):
        col = np.full(t_s.size, np.nan)
        col[ok] = v
        out[c] = col
    if ref["vel_neu"] is not None:
        for j, c in enumerate(S.VEL):
            col = np.full(t_s.size, np.nan)
            col[ok] = ref["vel_neu"][:, j]
            out[c] = col
    if ref["q_ned_b"] is not None:
        e = np.full((ok.sum(), 3), np.nan)
        good = np.isfinite(ref["q_ned_b"]).all(axis=1)
        e[good] = R_to_euler(quat_to_R(ref["q_ned_b"][good])) / DEG
        e[:, 2] = np.mod(e[:, 2], 360.0)
        for j, c in enumerate(S.ATT):
            col = np.full(t_s.size, np.nan)
            col[ok] = e[:, j]
            out[c] = col
    return out


__all__ = [
    "ERROR_COLUMNS", "POS_ERR", "VEL_ERR", "ATT_ERR", "SIGMA_OF", "REF_COLUMNS", "TRUTH_GAP_FACTOR",
    "POINT_IMU", "POINT_ANTENNA", "EvaluationWarning", "compute_errors", "evaluation_rows", "interpolate_truth",
    "quat_from_euler", "quat_slerp", "resample_indices",
]
