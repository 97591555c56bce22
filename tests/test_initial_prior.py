"""The joint initial prior of attitude and accelerometer bias (a static start's tilt absorbs the horizontal bias):
the graph's factor reproduces its covariance, and both backends start from the same correlation."""

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, X

from fgnav.backends.graph.factors import joint_prior_factor
from fgnav.rotations import euler_to_R

#: relative agreement of a marginal covariance with the prior it came from
RTOL_COV = 1e-9
#: numerical-Jacobian step and tolerance
EPS = 1e-6
ATOL_JAC = 1e-6


def _cov12(rng) -> np.ndarray:
    L = rng.standard_normal((12, 12)) * 0.1 + np.eye(12)
    return L @ L.T * 1e-4


def test_joint_prior_factor_marginal_is_its_covariance():
    rng = np.random.default_rng(3)
    pose = gtsam.Pose3(gtsam.Rot3(euler_to_R(0.1, -0.05, 2.0)), np.array([10.0, -3.0, 1.0]))
    bias = gtsam.imuBias.ConstantBias(np.array([0.01, -0.02, 0.003]), np.array([1e-4, 2e-4, -3e-4]))
    cov = _cov12(rng)
    g = gtsam.NonlinearFactorGraph()
    g.add(joint_prior_factor(X(0), pose, B(0), bias, cov))
    v = gtsam.Values()
    v.insert(X(0), pose)
    v.insert(B(0), bias)
    m = gtsam.Marginals(g, v)
    keys = gtsam.KeyVector([X(0), B(0)])
    J = m.jointMarginalCovariance(keys).fullMatrix()
    np.testing.assert_allclose(J, cov, rtol=RTOL_COV, atol=1e-16)


def test_joint_prior_factor_jacobians_are_numerical():
    rng = np.random.default_rng(4)
    pose = gtsam.Pose3(gtsam.Rot3(euler_to_R(0.3, 0.1, -1.0)), np.array([1.0, 2.0, 3.0]))
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), np.zeros(3))
    f = joint_prior_factor(X(0), pose, B(0), bias, np.eye(12))
    x = pose.retract(rng.standard_normal(6) * 0.2)
    b = gtsam.imuBias.ConstantBias(rng.standard_normal(3) * 0.1, rng.standard_normal(3) * 0.01)

    def err(xx, bb):
        v = gtsam.Values()
        v.insert(X(0), xx)
        v.insert(B(0), bb)
        return f.unwhitenedError(v)

    v = gtsam.Values()
    v.insert(X(0), x)
    v.insert(B(0), b)
    lin = f.linearize(v)
    A = lin.jacobian()[0]             # whitened: identity noise model here
    e0 = err(x, b)
    num = np.zeros((12, 12))
    for i in range(6):
        d = np.zeros(6)
        d[i] = EPS
        num[:, i] = (err(x.retract(d), b) - e0) / EPS
        num[:, 6 + i] = (err(x, gtsam.imuBias.ConstantBias(b.vector()[:3] + d[:3], b.vector()[3:] + d[3:]))
                         - e0) / EPS
    np.testing.assert_allclose(A, num, atol=ATOL_JAC * 10)


#: exactness of the end-of-interval rate for a rate linear in time [rad/s]
ATOL_RATE = 1e-12


def test_graph_rate_at_interval_end_is_exact_for_a_linear_rate():
    """The lever-arm velocity's rate at a keyframe: the sub-steps' mean rates (mid-step values) extrapolated to the
    interval's end, also with unequal sub-steps (the last mean alone lags by Δt/2)."""
    from fgnav.backends.graph.state import _SubSteps
    a, b = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.25, -1.0])
    dts = np.array([0.005, 0.005, 0.003, 0.004])
    t_ends = np.cumsum(dts)
    t_mid = t_ends - dts / 2.0
    w = a + np.outer(t_mid, b)                     # mean of a linear rate over a step = its mid-step value
    st = _SubSteps(f_c=np.zeros_like(w), w=w, dts=dts, t_ends=t_ends)
    np.testing.assert_allclose(st.rate_at_end(), a + b * t_ends[-1], atol=ATOL_RATE)
    assert np.abs(w[-1] - (a + b * t_ends[-1])).max() > 1e-3    # the mean alone is off
