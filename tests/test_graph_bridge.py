"""The smoothed IMU-row covariance between two keyframes (graph.bridge_cov) on a turning GTSAM interval.

``preintMeasCov`` is in the preintegration frame of the first keyframe, the prediction's Jacobians in the NavState
tangent at each node; the bridge needs both in one tangent (graph.preint_cov_to_tangent). Then the remaining
noise from a node t to the interval's end, Q_j − A_jt Q_t A_jtᵀ, is a covariance (where the accelerometer noise
dominates the position/velocity blocks its smallest eigenvalue is the gyro noise added over (t, t_j]); on a turn
the frame mismatch leaks position/velocity variance into it and the bridge loses positive definiteness.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from fgnav.backends.graph import bridge_cov, integrate_interval, preint_cov_to_tangent

#: gyro and accelerometer white-noise densities [rad/s/√Hz], [m/s²/√Hz]: accelerometer noise dominating the
#: position/velocity blocks (the remaining noise's smallest eigenvalue is then the gyro's) ...
GYRO_N, ACC_N = 1e-3, 0.1
#: ... and a consumer gyro, whose tilt noise times gravity makes the position/velocity blocks anisotropic, so that
#: mixing frames shows: before the mapping the bridge with exactly known keyframes had a smallest eigenvalue of
#: −1.8e-5 m² (largest 5.4e-4) at this setting
GYRO_N_CONSUMER, ACC_N_CONSUMER = 3e-3, 0.01
#: integration noise: negligible [-]
INT_SIGMA = 1e-7
#: the interval: 1 s at 100 Hz turning at 0.5 rad/s at 10 m/s, a node every 0.1 s
DT_S, N_STEPS, NODE_EVERY, YAW_RATE_RADPS, SPEED_MPS = 0.01, 100, 10, 0.5, 10.0
#: smallest eigenvalue of the remaining noise over the last node step vs σ_g² Δt: equal up to the second-order
#: coupling of the rotation noise into velocity over that step (measured 4.5e-5 relative; 3e-3 over 0.9 s); the
#: frame mismatch (without the mapping) is 2.3 % [-]
RTOL_EIG = 1e-3
#: round-off of the 9 x 9 bridge algebra relative to the largest eigenvalue [-]
RTOL_PSD = 1e-12


def _pim(gyro_n: float, acc_n: float):
    """Zero-bias combined preintegration with white gyro / accelerometer noise densities [rad/s/√Hz], [m/s²/√Hz]
    and (nearly) constant biases; returns (pim, bias)."""
    p = gtsam.PreintegrationCombinedParams(np.array([0.0, 0.0, 9.81]))
    p.setGyroscopeCovariance(np.eye(3) * gyro_n**2)
    p.setAccelerometerCovariance(np.eye(3) * acc_n**2)
    p.setIntegrationCovariance(np.eye(3) * INT_SIGMA**2)
    p.setBiasOmegaCovariance(np.eye(3) * 1e-14)
    p.setBiasAccCovariance(np.eye(3) * 1e-12)
    bias = gtsam.imuBias.ConstantBias()
    return gtsam.PreintegratedCombinedMeasurements(p, bias), bias


def _interval(gyro_n=GYRO_N, acc_n=ACC_N):
    pim, bias = _pim(gyro_n, acc_n)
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


@pytest.mark.parametrize("gyro_n, acc_n", [(GYRO_N, ACC_N), (GYRO_N_CONSUMER, ACC_N_CONSUMER)])
def test_bridge_is_psd_with_known_keyframes_and_the_prediction_without_information(gyro_n, acc_n):
    t, Phi, Q_tan, _ = _interval(gyro_n, acc_n)
    # exactly known keyframes: the bridge is the conditional covariance alone, a covariance at every node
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


#: the double integrator: accelerometer noise only (gyro and integration noise negligible), level, not turning
ACC_N_DI, GYRO_N_DI = 0.1, 1e-9
#: GTSAM integrates piecewise-constant samples (10 ms) where the closed form assumes white noise: the conditional
#: means may differ by O(Δt/T) = 1 % of the end mismatch (measured 7.5e-5) [-]
ATOL_GAIN = 0.01


def test_bridge_gain_is_the_conditional_mean_of_the_double_integrator():
    """A velocity mismatch δv at t_j with no position mismatch: for white acceleration noise (integrated Brownian
    motion) E[p(t)] = t²(t − T)/T³ · T δv and E[v(t)] = (3t²/T² − 2t/T) δv. A linear share of the mismatch gives
    p = 0 and v = (t/T) δv instead (at T/2: −T δv/8 and −δv/4 against 0 and δv/2)."""
    pim, bias = _pim(GYRO_N_DI, ACC_N_DI)
    dts = np.full(N_STEPS, DT_S)
    f = np.tile([0.0, 0.0, -9.81], (N_STEPS, 1))
    nav0 = gtsam.NavState(gtsam.Pose3(), np.array([SPEED_MPS, 0.0, 0.0]))
    _, nodes = integrate_interval(pim, nav0, bias, f, np.zeros((N_STEPS, 3)), dts, np.cumsum(dts), NODE_EVERY)
    t = np.asarray(nodes[0])
    Q_tan = preint_cov_to_tangent(nodes[5], np.eye(3), np.asarray(nodes[1]))
    _, K = bridge_cov(nodes[4], Q_tan, np.zeros((24, 24)), return_gain=True)
    T = t[-1]
    u = t[:-1] / T
    dv = 1.0
    delta_j = np.r_[np.zeros(6), dv, 0.0, 0.0]                 # along-track velocity mismatch [m/s]
    corr = K @ delta_j
    np.testing.assert_allclose(corr[:, 3] / (T * dv), u**2 * (u - 1.0), atol=ATOL_GAIN)
    np.testing.assert_allclose(corr[:, 6] / dv, 3 * u**2 - 2 * u, atol=ATOL_GAIN)
    np.testing.assert_allclose(corr[:, [4, 5, 7, 8]], 0.0, atol=ATOL_GAIN * dv)
