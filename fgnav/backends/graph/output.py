"""Output of the graph backends: solution rows of keyframes and IMU samples (filtered, smoothed) with their
sigmas, ``Solution.info``, invalid and partial marks (:mod:`fgnav.backends.graph`, *IMU-rate output*)."""

from __future__ import annotations

import bisect
from typing import TYPE_CHECKING

import gtsam
import numpy as np
import pandas as pd
from gtsam.symbol_shorthand import B, E, V, X
from gtsam.symbol_shorthand import S as SF

from ... import schema as S
from ...constants import DEG
from ...frames import ecef_to_lla
from ...models.stream import T_EPS_S
from ...rotations import R_to_euler, exp_so3, log_so3
from .covariance import bridge_cov, integrate_interval, preint_cov_to_tangent
from .frame import LocalFrame
from .state import INNOVATION_COLUMNS, _Causal

if TYPE_CHECKING:
    from .navigator import GraphNavigator


def _euler_sigma(R_ned_b: np.ndarray, P_att_ned: np.ndarray) -> np.ndarray:
    """Standard deviations of roll, pitch, heading [rad] from the NED small-angle covariance, (n, 3).

    δn = Rz(ψ)Ry(θ) e1 δφ + Rz(ψ) e2 δθ + e3 δψ (left perturbation of the z-y-x Euler angles).
    """
    e = R_to_euler(R_ned_b)
    th, ps = e[:, 1], e[:, 2]
    M = np.zeros((e.shape[0], 3, 3))
    M[:, 0, 0] = np.cos(th) * np.cos(ps)
    M[:, 1, 0] = np.cos(th) * np.sin(ps)
    M[:, 2, 0] = -np.sin(th)
    M[:, 0, 1] = -np.sin(ps)
    M[:, 1, 1] = np.cos(ps)
    M[:, 2, 2] = 1.0
    Mi = np.linalg.inv(M)
    P = Mi @ P_att_ned @ np.transpose(Mi, (0, 2, 1))
    return np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0))


def trajectory_frame(frame: LocalFrame, t_s, R_t_b, p_t, v_t, P_pose=None, P_vel=None, bias=None,
                     sf=None) -> pd.DataFrame:
    """Solution DataFrame (:data:`fgnav.schema.SOLUTION_COLUMNS`) from graph states in ``t``.

    R_t_b (n, 3, 3); p_t, v_t (n, 3); P_pose (n, 6, 6) Pose3 covariances [rot_b, trans_b]; P_vel (n, 3, 3) in ``t``;
    bias (n, 6) [accel, gyro]; sf (n, 6) scale factors [accel, gyro] [-] (columns ``acc_sf_x_ppm`` ...).
    """
    R_t_b, p_t, v_t = np.asarray(R_t_b), np.asarray(p_t), np.asarray(v_t)
    pos_e = frame.world.pos_to_ecef(p_t)
    lat, lon, h = ecef_to_lla(pos_e)
    R_t_n = frame.R_t_ned(lat, lon)
    R_n_t = np.transpose(R_t_n, (0, 2, 1))
    R_n_b = R_n_t @ R_t_b
    v_n = np.einsum("nij,nj->ni", R_n_t, v_t)
    e = R_to_euler(R_n_b)
    out = {S.T: np.asarray(t_s, float), S.LAT: lat / DEG, S.LON: lon / DEG, S.H: h,
           S.VEL[0]: v_n[:, 0], S.VEL[1]: v_n[:, 1], S.VEL[2]: -v_n[:, 2],
           S.ATT[0]: e[:, 0] / DEG, S.ATT[1]: e[:, 1] / DEG, S.ATT[2]: np.mod(e[:, 2] / DEG, 360.0)}
    if P_pose is not None:
        P_pose = np.asarray(P_pose)
        P_rot_b, P_tr_b = P_pose[:, :3, :3], P_pose[:, 3:, 3:]
        Rt = np.transpose(R_n_b, (0, 2, 1))
        P_pos_n = R_n_b @ P_tr_b @ Rt
        P_att_n = R_n_b @ P_rot_b @ Rt
        sp = np.sqrt(np.diagonal(P_pos_n, axis1=1, axis2=2))
        sa = _euler_sigma(R_n_b, P_att_n)
        out.update({S.POS_SIGMA[0]: sp[:, 0], S.POS_SIGMA[1]: sp[:, 1], S.POS_SIGMA[2]: sp[:, 2],
                    S.ATT_SIGMA[0]: sa[:, 0] / DEG, S.ATT_SIGMA[1]: sa[:, 1] / DEG, S.ATT_SIGMA[2]: sa[:, 2] / DEG})
    if P_vel is not None:
        P_v_n = R_n_t @ np.asarray(P_vel) @ R_t_n
        sv = np.sqrt(np.diagonal(P_v_n, axis1=1, axis2=2))
        out.update({S.VEL_SIGMA[0]: sv[:, 0], S.VEL_SIGMA[1]: sv[:, 1], S.VEL_SIGMA[2]: sv[:, 2]})
    if bias is not None:
        bias = np.asarray(bias)
        for i, ax in enumerate("xyz"):
            out[f"acc_bias_{ax}_mps2"] = bias[:, i]
            out[f"gyro_bias_{ax}_radps"] = bias[:, 3 + i]
    if sf is not None and len(sf):
        sf = np.asarray(sf)
        for i, ax in enumerate("xyz"):
            out[f"acc_sf_{ax}_ppm"] = sf[:, i] * 1e6
            out[f"gyro_sf_{ax}_ppm"] = sf[:, 3 + i] * 1e6
    return pd.DataFrame(out)


def _values_to_frame(nav: GraphNavigator, vals: gtsam.Values, Pp, Pv) -> pd.DataFrame:
    n = len(nav.res.t_key)
    R = np.empty((n, 3, 3))
    p = np.empty((n, 3))
    v = np.empty((n, 3))
    b = np.empty((n, 6))
    sf = np.empty((n, 6)) if nav.sf_on else None
    for k in range(n):
        pose = vals.atPose3(X(k))
        R[k] = pose.rotation().matrix()
        p[k] = pose.translation()
        v[k] = vals.atVector(V(k))
        b[k] = vals.atConstantBias(B(k)).vector()
        if sf is not None:
            sf[k] = vals.atVector(SF(k))
    return trajectory_frame(nav.frame, nav.res.t_key, R, p, v, Pp, Pv, b, sf)


def _latency_info(res: _Causal, t_key: np.ndarray, block_s: float = 600.0) -> dict:
    lat = np.asarray(res.latency_s[1:]) * 1e3
    ep = np.asarray(res.epoch_time_s) * 1e3
    if lat.size == 0:
        return {}
    cpu = np.asarray(res.latency_cpu_s[1:]) * 1e3
    tk = t_key[1:1 + lat.size]
    blocks = []
    b = np.floor((tk - tk[0]) / block_s).astype(int)
    sf = np.asarray(res.solver_factors, float).reshape(-1, 3)
    b_sf = np.floor((sf[:, 0] - tk[0]) / block_s).astype(int)
    for i in np.unique(b):
        x = lat[b == i]
        c = cpu[b == i]
        last = sf[b_sf == i][-1] if np.any(b_sf == i) else None
        blocks.append({"block": int(i), "n": int(x.size), "p50_ms": float(np.percentile(x, 50)),
                       "p95_ms": float(np.percentile(x, 95)), "max_ms": float(x.max()),
                       "cpu_p50_ms": float(np.percentile(c, 50)), "cpu_p95_ms": float(np.percentile(c, 95)),
                       "cpu_max_ms": float(c.max()),
                       # the solver's factor slots and live factors at the block's last sample
                       "solver_factor_slots": None if last is None else int(last[1]),
                       "solver_factors_live": None if last is None else int(last[2])})
    return {"latency_solver_ms": {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)),
                                  "max": float(lat.max())},
            "latency_solver_cpu_ms": {"p50": float(np.percentile(cpu, 50)), "p95": float(np.percentile(cpu, 95)),
                                      "max": float(cpu.max())},
            "latency_epoch_ms": {"p50": float(np.percentile(ep, 50)), "p95": float(np.percentile(ep, 95)),
                                 "max": float(ep.max())} if ep.size else {},
            "latency_blocks": blocks}


SIGMA_COLUMNS = S.POS_SIGMA + S.VEL_SIGMA + S.ATT_SIGMA


def _node_sigmas(frame: LocalFrame, R_t_b, p_t, P9) -> np.ndarray:
    """(n, 9) sigmas (:data:`SIGMA_COLUMNS`: NED position [m], NED velocity [m/s], roll/pitch/heading [deg]) of
    states with NavState-tangent covariances P9 (n, 9, 9), converted exactly as the keyframe rows
    (:func:`trajectory_frame`)."""
    R_t_b, P9 = np.asarray(R_t_b, float).reshape(-1, 3, 3), np.asarray(P9, float).reshape(-1, 9, 9)
    n = R_t_b.shape[0]
    P_vel_t = R_t_b @ P9[:, 6:, 6:] @ np.transpose(R_t_b, (0, 2, 1))
    df = trajectory_frame(frame, np.zeros(n), R_t_b, np.asarray(p_t, float).reshape(-1, 3), np.zeros((n, 3)),
                          P9[:, :6, :6], P_vel_t)
    return df[SIGMA_COLUMNS].to_numpy()


def _interp_sigmas(t_rows: np.ndarray, t_nodes: np.ndarray, sig_nodes: np.ndarray) -> np.ndarray:
    """Sigmas (n_rows, 9) linearly interpolated between the surrounding nodes.

    Nodes are in time order; at a keyframe the interval's last node (before the keyframe's update) precedes the
    keyframe's own node, so that a row strictly between two keyframes uses nodes of its own interval only.
    """
    t_nodes = np.asarray(t_nodes, float)
    j = np.clip(np.searchsorted(t_nodes, t_rows, side="right") - 1, 0, t_nodes.size - 2)
    dt = t_nodes[j + 1] - t_nodes[j]
    a = np.where(dt > 0, (t_rows - t_nodes[j]) / np.where(dt > 0, dt, 1.0), 0.0)
    a = np.clip(a, 0.0, 1.0)[:, None]
    return (1.0 - a) * sig_nodes[j] + a * sig_nodes[j + 1]


#: IMU rows converted at a time by :func:`_rows_frame` (bounds the temporaries, as the EKF's ``TRAJ_CHUNK``)
ROWS_CHUNK = 50_000


def _rows_frame(frame: LocalFrame, t_s, R_t_b, p_t, v_t) -> pd.DataFrame:
    """:func:`trajectory_frame` without covariances, in chunks of :data:`ROWS_CHUNK` rows."""
    parts = [trajectory_frame(frame, t_s[i:i + ROWS_CHUNK], R_t_b[i:i + ROWS_CHUNK], p_t[i:i + ROWS_CHUNK],
                              v_t[i:i + ROWS_CHUNK]) for i in range(0, len(t_s), ROWS_CHUNK)]
    return parts[0] if len(parts) == 1 else pd.concat(parts, ignore_index=True)


def _merge_rows(kf: pd.DataFrame, rows: pd.DataFrame) -> pd.DataFrame:
    """Keyframe rows and the IMU rows between them in time order, column ``keyframe`` (True on keyframe rows);
    the keyframe-only columns (bias, scale factors) carried forward from the keyframe the rows were integrated
    from."""
    extra = [c for c in kf.columns if c not in S.SOLUTION_COLUMNS]
    kf = kf.assign(keyframe=True)
    rows = rows.assign(keyframe=False)
    out = pd.concat([kf, rows], ignore_index=True).sort_values(S.T, kind="mergesort").reset_index(drop=True)
    if extra:
        out[extra] = out[extra].ffill()
    return out


def filtered_rows(nav: GraphNavigator, res: _Causal, keys: slice = slice(None), imu_rows: slice = slice(None)
                  ) -> pd.DataFrame:
    """Filtered rows: the keyframes ``keys`` with their marginals and, with ``graph.output = "imu"``, the IMU rows
    ``imu_rows`` of ``res.imu_out`` between them with the propagated sigmas (module docstring, *IMU-rate output*).

    The whole run by default; :mod:`fgnav.replay` asks for the rows completed since its last call, so that an online
    replay emits exactly the rows of :func:`run_isam2`.
    """
    k0, k1, _ = keys.indices(len(res.t_key))
    kf = trajectory_frame(nav.frame, np.asarray(res.t_key[k0:k1], float), res.filt_R[k0:k1], res.filt_p[k0:k1],
                          res.filt_v[k0:k1], res.filt_P_pose[k0:k1], res.filt_P_vel[k0:k1], res.filt_bias[k0:k1],
                          res.filt_sf[k0:k1] if nav.sf_on else None)
    io = res.imu_out
    if io is None or io.n == 0:
        return kf
    i0, i1, _ = imu_rows.indices(io.n)
    keep = np.ones(max(i1 - i0, 0), bool)
    at_key = np.asarray(io.at_key, int)
    keep[at_key[(at_key >= i0) & (at_key < i1)] - i0] = False   # predictions at keyframe times: keyframe rows instead
    if not keep.any():
        return kf
    idx = i0 + np.flatnonzero(keep)
    t = io.t[idx]
    rows = _rows_frame(nav.frame, t, io.R[idx], io.p[idx], io.v[idx])
    # the nodes that bracket these rows (the interpolation of a row uses the nodes of its own interval only)
    j0 = max(bisect.bisect_right(io.node_t, t[0]) - 1, 0)
    j1 = min(bisect.bisect_right(io.node_t, t[-1]) + 1, len(io.node_t))
    sig = _node_sigmas(nav.frame, io.node_R[j0:j1], io.node_p[j0:j1], io.node_P9[j0:j1])
    rows[SIGMA_COLUMNS] = _interp_sigmas(t, np.asarray(io.node_t[j0:j1], float), sig)
    return _merge_rows(kf, rows)


def _smoothed_frame(nav: GraphNavigator, est: gtsam.Values, Pp, Pv, marg) -> pd.DataFrame:
    """Smoothed rows: the keyframes with their marginals and, with ``graph.output = "imu"``, the IMU rows between
    them (:func:`_imu_rate_smoothed`)."""
    kf = _values_to_frame(nav, est, Pp, Pv)
    rows = _imu_rate_smoothed(nav, est, marg)
    return kf if rows is None else _merge_rows(kf, rows)


def _imu_rate_smoothed(nav: GraphNavigator, est: gtsam.Values, marg) -> pd.DataFrame | None:
    """IMU rows between smoothed keyframes k and j = k + 1, with sigmas (module docstring, *IMU-rate output*).

    State: the IMU integrated from the smoothed x_k, v_k with the interval's smoothed bias (b_k; with scale
    factors e_j), corrected by the fixed-interval conditional mean: at a sigma node K δ_j, with δ_j the prediction's
    mismatch with the smoothed x_j, v_j (NavState tangent at the prediction's end) and K the bridge gain of
    :func:`bridge_cov` (the mean whose covariance is reported), expressed in the world frame (rotation, position,
    velocity) and interpolated linearly in time between the nodes (zero at t_k, δ_j at t_j), so that the rows end
    on the smoothed keyframe.
    Covariance at a sigma node: the fixed-interval combination of the two smoothed keyframes (:func:`bridge_cov`,
    from one joint marginal of (x_k, v_k, bias, x_j, v_j) per interval); at the keyframes exactly their smoothed
    marginals.
    """
    res = nav.res
    io = res.imu_out
    if io is None or not io.intervals:
        return None
    t_key = res.t_key
    node_every = io.node_every
    t_r, R_r, p_r, v_r = [], [], [], []
    # sigma nodes of every interval (time, state, covariance), converted to sigmas together at the end
    n_t, n_R, n_p, n_P = [], [], [], []
    for k, params, f_c, w, dts, t_ends in io.intervals:
        j = k + 1
        if not (est.exists(X(k)) and est.exists(X(j))):
            continue
        bkey = E(j) if nav.sf_on else B(k)
        bias = est.atConstantBias(bkey)
        pose_k, pose_j = est.atPose3(X(k)), est.atPose3(X(j))
        pim = (gtsam.PreintegratedImuMeasurements(params, bias) if nav.sf_on
               else gtsam.PreintegratedCombinedMeasurements(params, bias))
        rows, nodes = integrate_interval(pim, gtsam.NavState(pose_k, est.atVector(V(k))), bias, f_c, w, dts,
                                         t_ends, node_every)
        tk, tj = t_key[k], t_key[j]
        R_k, R_j = pose_k.rotation().matrix(), pose_j.rotation().matrix()
        # the forward prediction's mismatch at t_j in its NavState tangent [rot_b, pos_b, vel_b]
        R_fj, p_fj, v_fj = nodes[1][-1], nodes[2][-1], nodes[3][-1]
        delta_j = np.r_[log_so3(R_fj.T @ R_j), R_fj.T @ (np.asarray(pose_j.translation(), float) - p_fj),
                        R_fj.T @ (np.asarray(est.atVector(V(j)), float) - v_fj)]
        Q_tan = preint_cov_to_tangent(nodes[5], R_k, np.asarray(nodes[1]))
        P_kj = np.asarray(marg.jointMarginalCovariance(gtsam.KeyVector([X(k), V(k), bkey, X(j), V(j)]))
                          .fullMatrix(), float)
        T = np.eye(24)
        T[6:9, 6:9] = R_k.T
        T[21:24, 21:24] = R_j.T
        P_kj = T @ P_kj @ T.T                     # NavState tangents of both ends, [nav_k, b, nav_j]
        P_in, K = bridge_cov(nodes[4], Q_tan, P_kj, return_gain=True)
        if len(rows[0]) > 1:                       # all but the last (the keyframe j's row)
            # conditional-mean correction at the nodes (tangent at each node -> world frame: R δ), with zero at
            # t_k and the full mismatch at t_j, interpolated linearly in time between nodes
            R_n = np.asarray(nodes[1], float).reshape(-1, 3, 3)
            d_n = np.concatenate([K @ delta_j, delta_j[None]])                # (n, 9) at the nodes
            c_n = np.concatenate([np.einsum("nij,nj->ni", R_n, d_n[:, 3 * b:3 * b + 3]) for b in range(3)], 1)
            t_n = np.r_[tk, np.asarray(nodes[0], float)]
            c_n = np.vstack([np.zeros(9), c_n])
            t_rows = np.asarray(rows[0][:-1], float)
            c = np.column_stack([np.interp(t_rows, t_n, c_n[:, i]) for i in range(9)])
            t_r.append(t_rows)
            R_r.append(exp_so3(c[:, :3]) @ np.asarray(rows[1][:-1]))
            p_r.append(np.asarray(rows[2][:-1]) + c[:, 3:6])
            v_r.append(np.asarray(rows[3][:-1]) + c[:, 6:])
        n_t.append(np.r_[tk, np.asarray(nodes[0], float)])
        n_R.append(np.concatenate([R_k[None], np.asarray(nodes[1][:-1]).reshape(-1, 3, 3), R_j[None]]))
        n_p.append(np.vstack([np.asarray(pose_k.translation(), float), np.asarray(nodes[2][:-1]).reshape(-1, 3),
                              np.asarray(pose_j.translation(), float)]))
        n_P.append(np.concatenate([P_kj[None, :9, :9], P_in,
                                   P_kj[None, 15:, 15:]]))
    if not t_r:
        return None
    t_all = np.concatenate(t_r)
    out = _rows_frame(nav.frame, t_all, np.concatenate(R_r), np.concatenate(p_r), np.concatenate(v_r))
    sig = _node_sigmas(nav.frame, np.concatenate(n_R), np.concatenate(n_p), np.concatenate(n_P))
    out[SIGMA_COLUMNS] = _interp_sigmas(t_all, np.concatenate(n_t), sig)
    return out


def _innovations(res: _Causal) -> pd.DataFrame:
    return pd.DataFrame(res.innov, columns=INNOVATION_COLUMNS)


def _base_info(nav: GraphNavigator, res: _Causal) -> dict:
    info = dict(nav.info)
    info["alignment"] = nav.init.info
    info["n_keyframes"] = len(res.t_key)
    # rows: "keyframes", or "imu" (every IMU sample, sigmas propagated / bridged between keyframes)
    info["output"] = "imu" if res.imu_out is not None else "keyframes"
    info["n_factors"] = int(res.graph.size())
    info["factor_counts"] = dict(res.counts)
    info["aiding_counts"] = nav.policy.summary()
    info["policy_counts"] = dict(nav.policy.counts)
    info["imu_noise_scale"] = nav.noise_scale.summary()
    info["imu_noise_scale_history"] = [list(x) for x in nav.noise_scale.history]
    info.update(_latency_info(res, np.asarray(res.t_key)))
    if res.lever_key is not None:
        info["lever_arm_estimated_b_m"] = np.asarray(res.departed.atPoint3(res.lever_key)).tolist()
    if res.filt_sf:
        info["final_acc_sf_ppm"] = (res.filt_sf[-1][:3] * 1e6).tolist()
        info["final_gyro_sf_ppm"] = (res.filt_sf[-1][3:] * 1e6).tolist()
    return info


def _sf_info(info: dict, est: gtsam.Values, n: int, what: str) -> None:
    sf = np.asarray(est.atVector(SF(n - 1)), float)
    info[f"{what}_acc_sf_ppm"] = (sf[:3] * 1e6).tolist()
    info[f"{what}_gyro_sf_ppm"] = (sf[3:] * 1e6).tolist()


def _mark_invalid(traj: pd.DataFrame, nav: GraphNavigator, info: dict | None = None) -> pd.DataFrame:
    """Column ``valid``: False inside the invalid intervals (t_from, t_to] of the causal pass (module docstring,
    *Divergence*); with ``info`` also the divergence record."""
    t = traj[S.T].to_numpy()
    valid = np.ones(t.size, bool)
    for a, b in nav.invalid:
        valid &= ~((t > a + T_EPS_S) & (t <= b + T_EPS_S))
    traj["valid"] = valid
    if info is not None:
        info["reinitialisations"] = sum("t_realigned_s" in d for d in nav.divergences)
        info["divergences"] = list(nav.divergences)
        info["invalid_intervals_s"] = [tuple(iv) for iv in nav.invalid]
        info["invalid_rows"] = int((~valid).sum())
    return traj


def _mark_partial(info: dict, output: str) -> None:
    """A run ended by :func:`fgnav.runctl.stop_requested` (module docstring, *Graceful stop*)."""
    info["partial"] = True
    info["partial_output"] = output
