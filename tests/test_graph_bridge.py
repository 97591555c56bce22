"""The smoothed IMU-row covariance between two keyframes (graph.bridge_cov) on a turning GTSAM interval.

``preintMeasCov`` is in the preintegration frame of the first keyframe, the prediction's Jacobians in the NavState
tangent at each node; the bridge needs both in one tangent (graph.preint_cov_to_tangent). Then the remaining
noise from a node t to the interval's end, Q_j − A_jt Q_t A_jtᵀ, is a covariance whose smallest eigenvalue is the
gyro noise added over (t, t_j] — on a turn the frame mismatch leaks position/velocity variance into it.
"""

from __future__ import annotations

import gtsam
import numpy as np

from fgnav.backends.graph import bridge_cov, integrate_interval, preint_cov_to_tangent

#: gyro and accelerometer white-noise densities [rad/s/√Hz], [m/s²/√Hz]; integration noise negligible
GYRO_N, ACC_N, INT_SIGMA = 1e-3, 0.1, 1e-7
#: the interval: 1 s at 100 Hz turning at 0.5 rad/s at 10 m/s, a node every 0.1 s
DT_S, N_STEPS, NODE_EVERY, YAW_RATE_RADPS, SPEED_MPS = 0.01, 100, 10, 0.5, 10.0
#: smallest eigenvalue of the remaining noise over the last node step vs σ_g² Δt: equal up to the second-order
#: coupling of the rotation noise into velocity over that step (measured 4.5e-5 relative; 3e-3 over 0.9 s); the
#: frame mismatch (without the mapping) is 2.3 % [-]
RTOL_EIG = 1e-3
#: round-off of the 9 x 9 bridge algebra relative to the largest eigenvalue [-]
RTOL_PSD = 1e-12


def _interval():
    p = gtsam.PreintegrationCombinedParams(np.array([0.0, 0.0, 9.81]))
    p.setGyroscopeCovariance(np.eye(3) * GYRO_N**2)
    p.setAccelerometerCovariance(np.eye(3) * ACC_N**2)
    p.setIntegrationCovariance(np.eye(3) * INT_SIGMA**2)
    p.setBiasOmegaCovariance(np.eye(3) * 1e-14)
    p.setBiasAccCovariance(np.eye(3) * 1e-12)
    bias = gtsam.imuBias.ConstantBias()
    pim = gtsam.PreintegratedCombinedMeasurements(p, bias)
    dts = np.full(N_STEPS, DT_S)
    w = np.tile([0.0, 0.0, YAW_RATE_RADPS], (N_STEPS, 1))
    f = np.tile([0.0, YAW_RATE_RADPS * SPEED_MPS, -9.81], (N_STEPS, 1))      # centripetal, body FRD
    nav0 = gtsam.NavState(gtsam.Pose3(), np.array([SPEED_MPS, 0.0, 0.0]))
    _, nodes = integrate_interval(pim, nav0, bias, f, w, dts, np.cumsum(dts), NODE_EVERY)
    t = np.asarray(nodes[0])
    return t, nodes[4], preint_cov_to_tangent(nodes[5], np.eye(3), np.asarray(nodes[1])), nodes[5][:, :9, :9]


def _remaining_min_eig(Phi, Q):
    A = Phi[:, :, :9]
    out = []
    for i in range(A.shape[0] - 1):
        A_jt = A[-1] @ np.linalg.inv(A[i])
        out.append(np.linalg.eigvalsh(Q[-1] - A_jt @ Q[i] @ A_jt.T).min())
    return np.array(out)


def test_remaining_noise_is_the_gyro_noise_in_one_tangent():
    t, Phi, Q_tan, Q_raw = _interval()
    # at the last inner node: one node step remains, where the coupling into velocity is second order
    expected = GYRO_N**2 * (t[-1] - t[:-1])
    np.testing.assert_allclose(_remaining_min_eig(Phi, Q_tan)[-1], expected[-1], rtol=RTOL_EIG)
    # the preintegration frame mixed with the tangent is off at the last node (a turn of 0.45 rad since t_k)
    assert abs(_remaining_min_eig(Phi, Q_raw)[-1] / expected[-1] - 1.0) > 10 * RTOL_EIG


def test_bridge_is_psd_with_known_keyframes_and_the_prediction_without_information():
    t, Phi, Q_tan, _ = _interval()
    # exactly known keyframes: the bridge is the conditional covariance alone
    P0 = bridge_cov(Phi, Q_tan, np.zeros((24, 24)))
    for P in P0:
        lam = np.linalg.eigvalsh(P)
        assert lam.min() > -RTOL_PSD * lam.max(), lam
    # the joint of (nav_k, b, nav_j) predicted without a measurement at j: the bridge is the forward prediction
    rng = np.random.default_rng(0)
    L = rng.standard_normal((15, 15)) * 1e-2
    P15 = L @ L.T
    A_j = Phi[-1]
    P_kj = np.zeros((24, 24))
    P_kj[:15, :15] = P15
    P_kj[15:, :15] = A_j @ P15
    P_kj[:15, 15:] = P_kj[15:, :15].T
    P_kj[15:, 15:] = A_j @ P15 @ A_j.T + Q_tan[-1]
    Pb = bridge_cov(Phi, Q_tan, P_kj)
    fwd = Phi[:-1] @ P15 @ np.transpose(Phi[:-1], (0, 2, 1)) + Q_tan[:-1]
    np.testing.assert_allclose(Pb, fwd, rtol=1e-9, atol=1e-12 * np.abs(fwd).max())
