"""Covariances of the graph's IMU-rate output: joint tangent covariance of a keyframe, preintegration covariance
in the NavState tangent, the interval integration with its sigma nodes, and the fixed-interval (bridge) covariance
(:mod:`fgnav.backends.graph`, *IMU-rate output*)."""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from ...rotations import log_so3, skew


def joint_tangent_cov(src, k: int, R_t_b: np.ndarray, bias_key: int | None = None,
                      bias_scale: np.ndarray | None = None) -> np.ndarray:
    """(15, 15) joint marginal covariance of (x_k, v_k, bias) in the preintegration's coordinates.

    ``src``: anything with ``jointMarginalCovariance`` (ISAM2, ``gtsam.Marginals``). Order: NavState tangent
    [rot_b, pos_b, vel_b] (body-frame perturbations of keyframe k; the velocity variable lives in ``t``, its
    covariance is rotated into the body with ``R_t_b`` (3, 3)), then the bias [acc, gyro] of ``bias_key``
    (default b_k), scaled per component by ``bias_scale`` (6,) where the rows were divided by (1 + ŝ).
    """
    bias_key = B(k) if bias_key is None else bias_key
    P = np.asarray(src.jointMarginalCovariance(gtsam.KeyVector([X(k), V(k), bias_key])).fullMatrix(), float)
    return _to_tangent(P, R_t_b, bias_scale)


def _to_tangent(P: np.ndarray, R_t_b: np.ndarray, bias_scale: np.ndarray | None = None) -> np.ndarray:
    """(15, 15) covariance of (x, v in ``t``, bias) -> (NavState tangent [rot_b, pos_b, vel_b], scaled bias)."""
    T = np.eye(15)
    T[6:9, 6:9] = np.asarray(R_t_b, float).T
    if bias_scale is not None:
        T[9:, 9:] = np.diag(bias_scale)
    return T @ P @ T.T


def integrate_interval(pim, nav0, bias, f_c: np.ndarray, w: np.ndarray, dts: np.ndarray, t_ends: np.ndarray,
                       node_every: int):
    """Integrate one keyframe interval's sub-steps into ``pim`` and predict the state at every sub-step.

    Parameters
    ----------
    pim : the interval's (fresh) ``PreintegratedCombinedMeasurements`` / ``PreintegratedImuMeasurements``
    nav0 : ``gtsam.NavState`` at the interval's start keyframe; bias : ``imuBias.ConstantBias`` of the interval
    f_c, w : (m, 3) specific force (rotation-compensated) [m/s²] and angular rate [rad/s], body; dts (m,) [s];
    t_ends (m,) sub-step end times [s] (the last one is the next keyframe's time)
    node_every : a sigma node every this many sub-steps (and at the last one)

    Returns
    -------
    rows : (t, R_t_b, p_t, v_t) lists, one per sub-step (the last one at the next keyframe's time)
    nodes : (t, R_t_b, p_t, v_t, Phi (n, 9, 15), Q (n, 15, 15)) at the node sub-steps: the prediction's Jacobian
        [∂nav/∂nav0, ∂nav/∂bias] (NavState tangent [rot_b, pos_b, vel_b]) and ``preintMeasCov`` (GTSAM's
        covariance of the IMU factor's error, bias block zero without the combined bias random walk), so that
        the state at a node has the covariance Phi P0 Phiᵀ + Q[:9, :9] for a joint covariance P0 (15, 15) of
        (nav0, bias) in these coordinates (:func:`joint_tangent_cov`).
    """
    m = dts.size
    R_r, p_r, v_r = [], [], []
    nodes: tuple = ([], [], [], [], [], [])
    H1 = np.zeros((9, 9), order="F")
    H2 = np.zeros((9, 6), order="F")
    integrate, predict = pim.integrateMeasurement, pim.predict
    for i in range(m):
        integrate(f_c[i], w[i], float(dts[i]))
        is_node = i == m - 1 or (i + 1) % node_every == 0
        nav = predict(nav0, bias, H1, H2) if is_node else predict(nav0, bias)
        Mx = nav.matrix()                      # [[R, p, v], [0, 1, 0], [0, 0, 1]]: one call instead of three
        R, p, v = Mx[:3, :3], Mx[:3, 3], Mx[:3, 4]
        R_r.append(R)
        p_r.append(p)
        v_r.append(v)
        if is_node:
            C = pim.preintMeasCov()
            Q = np.zeros((15, 15))
            Q[:C.shape[0], :C.shape[0]] = C
            for lst, x in zip(nodes, (float(t_ends[i]), R, p, v, np.hstack([H1, H2]), Q)):
                lst.append(x)
    rows = (np.asarray(t_ends, float).tolist(), R_r, p_r, v_r)
    return rows, nodes[:4] + (np.asarray(nodes[4]).reshape(-1, 9, 15), np.asarray(nodes[5]).reshape(-1, 15, 15))


#: sigma columns in the order of :func:`_node_sigmas`


def _so3_right_jacobian(theta: np.ndarray) -> np.ndarray:
    """J_r(θ) (3, 3): Exp(θ + δ) = Exp(θ) Exp(J_r(θ) δ) to first order."""
    a = float(np.linalg.norm(theta))
    K = skew(theta)
    if a < 1e-8:
        return np.eye(3) - 0.5 * K
    return np.eye(3) - (1.0 - np.cos(a)) / a**2 * K + (a - np.sin(a)) / a**3 * K @ K


def preint_cov_to_tangent(Q: np.ndarray, R_k: np.ndarray, R_t: np.ndarray) -> np.ndarray:
    """``preintMeasCov`` Q (n, 15, 15) mapped into the NavState tangent at the predicted states (n, 9, 9).

    GTSAM's tangent preintegration ζ = [θ, Δp, Δv] lives in the frame of keyframe k (θ in log coordinates); the
    prediction is R_t = R_k Exp(θ), p_t = p_k + R_k Δp, v_t likewise (corrections for gravity and the Earth rate do
    not depend on ζ), so the tangent error at t is M δζ with M = diag(J_r(θ), ΔRᵀ, ΔRᵀ), ΔR = R_kᵀ R_t, θ = Log ΔR.
    ``R_k`` (3, 3), ``R_t`` (n, 3, 3): attitudes R_t_b of the keyframe and of the predicted states.
    """
    R_t = np.asarray(R_t, float).reshape(-1, 3, 3)
    dR = np.asarray(R_k, float).T @ R_t
    M = np.zeros((R_t.shape[0], 9, 9))
    for i in range(R_t.shape[0]):
        M[i, :3, :3] = _so3_right_jacobian(log_so3(dR[i]))
        M[i, 3:6, 3:6] = M[i, 6:9, 6:9] = dR[i].T
    return M @ np.asarray(Q, float)[:, :9, :9] @ np.transpose(M, (0, 2, 1))


def bridge_cov(Phi: np.ndarray, Q: np.ndarray, P_kj: np.ndarray, return_gain: bool = False):
    """Smoothed covariances (n - 1, 9, 9) at the nodes inside a measurement-free keyframe interval k → j.

    Linearised model (NavState tangent, bias b constant over the interval): nav(t) = A_t nav_k + G_t b + u_t,
    nav_j = A_j nav_k + G_j b + u_j with u_j = A_{j,t} u_t + r_t, A_{j,t} = A_j A_t⁻¹, Cov u_t = Q_t, r_t ⟂ u_t.
    No measurement acts between the keyframes, so given (nav_k, b, nav_j) the state at t is independent of all
    data: the fixed-interval (Brownian-bridge) conditional E = A_t nav_k + G_t b + K (nav_j − A_j nav_k − G_j b),
    K = Q_t A_{j,t}ᵀ Q_j⁻¹, covariance Q_t − K A_{j,t} Q_t; averaged over the smoothed joint marginal P_kj of
    (nav_k, b, nav_j): P(t) = L P_kj Lᵀ + Q_t − K A_{j,t} Q_t with L = [A_t − K A_j, G_t − K G_j, K]. It equals
    P_k at t_k and P_j at t_j.

    Coordinates: Φ = ∂nav_t/∂(nav_k, b) from ``predict`` is in the NavState tangent at t, so Q_t must be too:
    ``preintMeasCov`` is in the preintegration frame of keyframe k (:func:`preint_cov_to_tangent` maps it). Only
    then is u_j = A_{j,t} u_t + r_t consistent, i.e. Q_j − A_{j,t} Q_t A_{j,t}ᵀ ⪰ 0 (the noise added between t
    and t_j); with Q_t in the frame of keyframe k it is indefinite on a turn (tests/test_graph_bridge.py).

    Phi (n, 9, 15): :func:`integrate_interval`'s nodes (the last at t_j); Q (n, 9, 9) or (n, 15, 15) (upper-left
    9 x 9 used): the nodes' preintegration covariance in the NavState tangent at each node; P_kj (24, 24) in the
    order [nav_k, b, nav_j]. With ``return_gain`` also K (n - 1, 9, 9): the conditional mean's correction at the
    inner nodes is K times the end mismatch nav_j ⊖ (A_j nav_k + G_j b) (NavState tangents at t and at t_j).
    """
    A, G, Qn = Phi[:-1, :, :9], Phi[:-1, :, 9:], Q[:-1, :9, :9]
    A_j, G_j, Q_j = Phi[-1, :, :9], Phi[-1, :, 9:], Q[-1, :9, :9]
    A_jt = A_j @ np.linalg.inv(A)
    K = np.transpose(np.linalg.solve(Q_j, A_jt @ Qn), (0, 2, 1))          # Q_t A_jtᵀ Q_j⁻¹ (Q symmetric)
    L = np.concatenate([A - K @ A_j, G - K @ G_j, K], axis=2)
    P = L @ P_kj @ np.transpose(L, (0, 2, 1)) + Qn - K @ A_jt @ Qn
    P = 0.5 * (P + np.transpose(P, (0, 2, 1)))
    return (P, K) if return_gain else P
