"""The one measurement registry (fgnav.models.registry): every registered kind's graph factor against its model.

For each kind the graph's factor builder (:mod:`fgnav.backends.graph.measurements`, driven through a minimal host
with the navigator's attributes) adds its factor at a random, non-trivial state (rotation, velocity, angular rate,
biases, lever arm, mounting, NHC point); the factor's whitened error and whitened Jacobian (gtsam
``whitenedError`` / ``linearize``) must equal the model's ``linearize`` whitened with its covariance and mapped to
the factor's tangent spaces (written out here, independently of ``fgnav.backends.graph.factors.model_jacobians``):
Pose3 right perturbation R Exp(δθ_b), p + R δp_b → [J_att R, J_pos R]; velocity in t → J_vel; bias [acc, gyro] →
[0, J_bg]; lever → J_lever; the apparent lever arm a of the correlated GNSS error (g = R (a − l)) →
J_att − J_g [g×] on the attitude, J_g R on a; installation T_b_v → [−J_mount, J_c R_b_v].

Where a C++ factor holds a model input fixed at the prediction (the gyro bias inside ω_eb of the GNSS-velocity
lever term and of the custom NHC factor: no bias key) only the factor's keys are compared. Documented
approximations of today's C++ factors are asserted to be exactly what they are (:data:`NATIVE_APPROXIMATIONS`).
The generic factor (``model_factor``, e.g. ``odometer``) is also checked against finite differences of its own
error over gtsam's retraction, for every kind it can carry.
"""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import B, G, L, M, V, X

from fgnav.backends.graph.factors import ModelKeys, ModelPoint, model_factor
from fgnav.backends.graph.frame import LocalFrame
from fgnav.backends.graph.measurements import MeasurementFactors, _Prediction
from fgnav.backends.graph.smoothing import SmoothingGraph
from fgnav.backends.graph.state import FREE_ROW_WEIGHT, _State
from fgnav.config import Config
from fgnav.constants import DEG
from fgnav.models.gnss_error import GnssErrorStep, gm_phi, gnss_gm_cov
from fgnav.models.measurements import (Calib, GnssPosMeas, GnssVelMeas, HeadingMeas, HeightMeas, NavPoint, NhcMeas,
                                       OdometerMeas, StepSpeedMeas, ZaruMeas, ZuptMeas)
from fgnav.models.registry import REGISTRY, UnregisteredMeasurementError, model_of
from fgnav.rotations import euler_to_R, skew

#: the graph factor equals the model to this (whitened units)
TOL = 1e-9
#: the free rows of a partial square-root information are this small relative to the informative ones
FREE_ROW_TOL = 1e-6
#: finite-difference step on the tangent spaces (large enough for the ~1e-9 m precision of ecef_to_lla heights)
#: and the agreement expected with the analytic Jacobian
FD_STEP, FD_TOL = 1e-4, 1e-5

K = 5                                   # keyframe index of the factors
LAT0, LON0, H0 = 35.1 * DEG, 136.9 * DEG, 50.0
LEVER_B = np.array([0.45, -0.2, -1.25])
NHC_POINT_B = np.array([-1.3, 0.1, 0.35])
R_V_B = euler_to_R(1.0 * DEG, -2.0 * DEG, 3.0 * DEG)

#: model blocks today's C++ factors do not carry, and why (they are asserted below to be the only difference)
NATIVE_APPROXIMATIONS = {
    # PriorFactorVector on v: the lever-arm velocity R (ω × l) is computed once at the prediction, so its
    # dependence on the attitude (J_att = −[R(ω×l)×]) is not in the factor
    "gnss_vel": "att",
    # PoseRotationPrior3D with information about the local down axis only: the model's heading also depends on
    # rotations about north/east when the body x axis is not level (∂ψ/∂δθ_n = [−c00 c02, −c10 c02, d] / d)
    "heading": "att about the horizontal axes",
}


def _random_state(seed: int = 3):
    rng = np.random.default_rng(seed)
    R = euler_to_R(0.12, -0.09, 2.1) @ euler_to_R(*(rng.normal(0, 0.02, 3)))
    pose = gtsam.Pose3(gtsam.Rot3(R), np.array([120.0, -40.0, -3.0]) + rng.normal(0, 1, 3))
    vel = np.array([11.0, 4.0, -0.4]) + rng.normal(0, 0.1, 3)
    bias = gtsam.imuBias.ConstantBias(rng.normal(0, 0.02, 3), rng.normal(0, 2e-3, 3))
    omega_ib_b = np.array([0.03, -0.05, 0.21]) + rng.normal(0, 0.01, 3)
    return _State(pose, vel, bias), omega_ib_b


class _Host(MeasurementFactors):
    """The navigator's attributes the measurement builders read, without a solver (no gating: no prediction
    covariance)."""

    nhc_between = SmoothingGraph.nhc_between

    def __init__(self, cfg: Config, lever_key=None, install_key=None):
        self.cfg, self.gc = cfg, cfg.graph
        self.frame = LocalFrame.at(LAT0, LON0, H0)
        self.res = SimpleNamespace(lever_key=lever_key, install_key=install_key, counts={}, innov=[],
                                   graph=gtsam.NonlinearFactorGraph(), vel_meta=[], nhc_meta=[], solver=_NoSolver())
        self._lever_hat = LEVER_B.copy()
        self._install_hat = None
        self.nhc_calib = SimpleNamespace(R_v_b=R_V_B, c=NHC_POINT_B)
        self.calib = SimpleNamespace(R_v_b=R_V_B, nhc_point_b_m=NHC_POINT_B)
        self.sf_on = False
        self._chi2 = {}
        self._last_zupt_k = None
        self._gm_last = None
        self._extra_values, self._extra_stamps, self._gm_keys = gtsam.Values(), {}, set()
        self._gate_run = {}


class _NoSolver:
    """A solver that has marginalised everything (the Gauss-Markov prediction falls back to φ ĝ)."""

    def calculateEstimatePoint3(self, key):
        raise RuntimeError("marginalized")


def _config(**graph) -> Config:
    cfg = Config()
    return replace(cfg, graph=replace(cfg.graph, **graph))


def _build(host: _Host, m, state: _State, omega_ib_b: np.ndarray) -> gtsam.NonlinearFactorGraph:
    graph = gtsam.NonlinearFactorGraph()
    host._t_now = m.t_s
    host._measurement_factors(_Prediction(K, m.t_s, state, omega_ib_b, 0.1), graph, [m])
    return graph


def _values(state: _State, extra: dict | None = None) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(X(K), state.pose)
    v.insert(V(K), state.vel)
    v.insert(B(K), state.bias)
    for key, val in (extra or {}).items():
        v.insert(key, val)
    return v


def _nav(host: _Host, state: _State, omega_ib_b: np.ndarray) -> NavPoint:
    R = state.pose.rotation().matrix()
    w = omega_ib_b - state.bias.gyroscope() - R.T @ host.frame.omega_ie_t
    return NavPoint(np.asarray(state.pose.translation()), np.asarray(state.vel), R, w)


def _whiten(cov: np.ndarray) -> np.ndarray:
    """gtsam's whitening of a Gaussian of covariance ``cov``: the upper-triangular W with Wᵀ W = cov⁻¹."""
    return np.linalg.cholesky(np.linalg.inv(cov)).T


def _factor_whitened(factor, values: gtsam.Values) -> tuple[np.ndarray, dict]:
    """(whitened error, {key: whitened Jacobian block}) of ``factor`` at ``values`` (gtsam ``linearize``)."""
    jf = factor.linearize(values)
    A, b = jf.jacobian()
    blocks, col = {}, 0
    for key in jf.keys():
        d = _dim(key)
        blocks[key] = A[:, col:col + d]
        col += d
    if hasattr(factor, "whitenedError"):
        np.testing.assert_allclose(factor.whitenedError(values), -b, atol=TOL, rtol=0)
    return -b, blocks


def _dim(key: int) -> int:
    sym = gtsam.Symbol(key).chr()
    return {ord("x"): 6, ord("v"): 3, ord("b"): 6, ord("l"): 3, ord("g"): 3, ord("m"): 6}[sym]


def _pose_jac(jac: dict, dim: int, R: np.ndarray) -> np.ndarray:
    z = np.zeros((dim, 3))
    return np.hstack([jac.get("att", z) @ R, jac.get("pos", z) @ R])


def _assert_same(e_f, H_f: dict, e_m, H_m: dict, what: str) -> None:
    np.testing.assert_allclose(e_f, e_m, atol=TOL, rtol=0, err_msg=f"{what}: whitened error")
    assert set(H_f) == set(H_m), (what, sorted(H_f), sorted(H_m))
    for key in H_m:
        np.testing.assert_allclose(H_f[key], H_m[key], atol=TOL, rtol=0,
                                   err_msg=f"{what}: whitened Jacobian on {gtsam.Symbol(key).string()}")


def _single(graph: gtsam.NonlinearFactorGraph, keys: set | None = None):
    fs = [graph.at(i) for i in range(graph.size())
          if keys is None or set(graph.at(i).keys()) == keys]
    assert len(fs) == 1, [list(graph.at(i).keys()) for i in range(graph.size())]
    return fs[0]


@pytest.fixture(scope="module")
def state():
    return _random_state()


# --- the registry itself ---------------------------------------------------------------------------------------

def test_every_kind_of_the_issue_is_registered_and_named_by_its_model():
    assert {"gnss_pos", "gnss_vel", "zupt", "zaru", "nhc", "height", "heading", "gnss_err", "odometer"} <= set(REGISTRY)
    for kind, cls in REGISTRY.items():
        assert model_of(kind) is cls and cls.kind == kind


def test_an_unregistered_kind_raises_in_the_graph(state):
    st, w = state

    class Wheel:
        kind, t_s = "wheel_ticks", 1.0

    host = _Host(_config())
    with pytest.raises(UnregisteredMeasurementError, match="wheel_ticks"):
        _build(host, Wheel(), st, w)
    assert not any(k.startswith("ignored") for k in host.res.counts)
    with pytest.raises(UnregisteredMeasurementError, match="wheel_ticks"):
        model_of("wheel_ticks")


def test_an_unregistered_kind_raises_in_the_ekf():
    from fgnav.backends.ekf.filter import _Filter  # noqa: PLC0415 (the EKF's update step, as test_ekf_constraints)
    from test_graph_sim import simulate_drive, truth_initial_state  # noqa: PLC0415

    class Wheel:
        kind, t_s = "wheel_ticks", 1020.0

    data = simulate_drive(duration_s=40.0, seed=1, t_static_s=30.0)
    f = _Filter(data, Config(), truth_initial_state(data, 1000.0), rts=False)
    with pytest.raises(UnregisteredMeasurementError, match="wheel_ticks"):
        f.update(1020.0, [Wheel()])


# --- C++ factors -----------------------------------------------------------------------------------------------

def _gnss_pos(host, st):
    lat, lon, h = host.frame.world.lla(np.asarray(st.pose.translation()) + np.array([1.2, -0.7, 0.4]))
    return GnssPosMeas(1.0, lat, lon, h, np.array([1.5, 1.1, 2.5]))


@pytest.mark.parametrize("lever_key", [None, L(0)])
def test_gnss_position_factor_equals_the_model(state, lever_key):
    st, w = state
    host = _Host(_config(), lever_key=lever_key)
    m = _gnss_pos(host, st)
    graph = _build(host, m, st, w)
    lever_val = LEVER_B + np.array([0.03, -0.02, 0.05])
    values = _values(st, {lever_key: lever_val} if lever_key is not None else None)
    e_f, H_f = _factor_whitened(_single(graph), values)
    nav = _nav(host, st, w)
    lin = m.linearize(nav, Calib(lever_val if lever_key is not None else LEVER_B), host.frame.world)
    W = _whiten(lin.cov)
    H_m = {X(K): W @ _pose_jac(lin.jac, 3, nav.R_w_b)}
    if lever_key is not None:
        H_m[lever_key] = W @ lin.jac["lever"]
    _assert_same(e_f, H_f, -W @ lin.residual, H_m, "gnss_pos")


def _gm_config(cfg: Config) -> Config:
    return replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, correlated_error=True)))


def test_gnss_position_with_correlated_error_and_its_gauss_markov_factors_equal_the_models(state):
    st, w = state
    cfg = _gm_config(_config())
    host = _Host(cfg)
    R = st.pose.rotation().matrix()
    R_prev = R @ gtsam.Rot3.Expmap(np.array([0.01, -0.02, 0.03])).matrix()
    g_prev = np.array([0.8, -0.5, 1.1])
    host._gm_last = (K - 3, 0.0, R_prev, g_prev)       # the previous fix's variable, 1 s earlier
    m = _gnss_pos(host, st)
    graph = _build(host, m, st, w)
    # a non-trivial estimate of both error variables: g = R (a − l)
    g_k, g_j = np.array([0.6, -0.3, 0.9]), np.array([0.7, -0.4, 1.0])
    a_k, a_j = LEVER_B + R.T @ g_k, LEVER_B + R_prev.T @ g_j
    values = _values(st, {G(K): a_k, G(K - 3): a_j})
    nav = _nav(host, st, w)
    # the fix: h = p + R l + g
    e_f, H_f = _factor_whitened(_single(graph, {X(K), G(K)}), values)
    lin = m.linearize(nav, Calib(LEVER_B, gnss_err_w_m=g_k), host.frame.world)
    W = _whiten(lin.cov)
    Jg = lin.jac["gnss_err"]
    J_att = lin.jac["att"] - Jg @ skew(g_k)                     # δg_w = R δa − [g×] δθ_w
    H_m = {X(K): W @ np.hstack([J_att @ R, lin.jac["pos"] @ R]), G(K): W @ Jg @ R}
    _assert_same(e_f, H_f, -W @ lin.residual, H_m, "gnss_pos with correlated error")
    # the transition g_k − φ g_j ~ N(0, (1 − φ²) Σ) (GnssErrorStep; the linear factor holds R̂ at the builds)
    phi = gm_phi(m.t_s - 0.0, cfg.aiding.gnss.correlated_tau_s)
    step = GnssErrorStep(m.t_s, phi, gnss_gm_cov(cfg.aiding.gnss, host._R_t_ned0()))
    r, jac, cov = step.linearize_pair(g_j, g_k)
    e_f, H_f = _factor_whitened(_single(graph, {G(K - 3), G(K)}), values)
    # the linear factor whitens with the inverse lower Cholesky factor: compare the Gaussian it defines
    # (information, information vector, squared error), which does not depend on the choice of whitening
    A_f = np.hstack([H_f[G(K - 3)], H_f[G(K)]])
    J_m = np.hstack([jac["gnss_err_prev"] @ R_prev, jac["gnss_err"] @ R])
    info = np.linalg.inv(cov)
    np.testing.assert_allclose(A_f.T @ A_f, J_m.T @ info @ J_m, rtol=TOL, atol=TOL * np.abs(info).max())
    np.testing.assert_allclose(A_f.T @ e_f, J_m.T @ info @ -r, rtol=TOL, atol=TOL * np.abs(info).max())
    np.testing.assert_allclose(e_f @ e_f, r @ info @ r, rtol=TOL)


def test_first_gauss_markov_variable_has_the_stationary_prior(state):
    st, w = state
    cfg = _gm_config(_config())
    host = _Host(cfg)
    graph = _build(host, _gnss_pos(host, st), st, w)
    R = st.pose.rotation().matrix()
    g_k = np.array([0.6, -0.3, 0.9])
    values = _values(st, {G(K): LEVER_B + R.T @ g_k})
    e_f, H_f = _factor_whitened(_single(graph, {G(K)}), values)
    # GnssErrorStep with φ = 0: g_k ~ N(0, Σ)
    r, jac, cov = GnssErrorStep(1.0, 0.0, gnss_gm_cov(cfg.aiding.gnss, host._R_t_ned0())).linearize_pair(
        np.zeros(3), g_k)
    info = np.linalg.inv(cov)
    A_f, J_m = H_f[G(K)], jac["gnss_err"] @ R
    np.testing.assert_allclose(A_f.T @ A_f, J_m.T @ info @ J_m, rtol=TOL)
    np.testing.assert_allclose(e_f @ e_f, r @ info @ r, rtol=TOL)


def _gnss_vel():
    return GnssVelMeas(1.0, LAT0, LON0, np.array([4.0, 10.5, 0.3]), np.array([0.1, 0.12, 0.2]))


def test_gnss_velocity_factor_equals_the_model_but_for_the_lever_arm_velocity_attitude_term(state):
    st, w = state
    host = _Host(_config())
    m = _gnss_vel()
    e_f, H_f = _factor_whitened(_single(_build(host, m, st, w)), _values(st))
    nav = _nav(host, st, w)
    lin = m.linearize(nav, Calib(LEVER_B), host.frame.world)
    W = _whiten(lin.cov)
    _assert_same(e_f, H_f, -W @ lin.residual, {V(K): W @ lin.jac["vel"]}, "gnss_vel")
    # NATIVE_APPROXIMATIONS["gnss_vel"]: the factor has no pose key; the model's attitude block it leaves out is
    # −[R (ω × l)×], not negligible at this state
    np.testing.assert_allclose(lin.jac["att"], -skew(nav.R_w_b @ np.cross(nav.omega_eb_b, LEVER_B)), atol=1e-15)
    assert np.abs(lin.jac["att"]).max() > 0.05


def test_gnss_velocity_factor_with_the_lever_arm_variable_equals_the_model(state):
    st, w = state
    host = _Host(_config(), lever_key=L(0))
    m = _gnss_vel()
    lever_val = LEVER_B + np.array([0.03, -0.02, 0.05])
    e_f, H_f = _factor_whitened(_single(_build(host, m, st, w)), _values(st, {L(0): lever_val}))
    nav = _nav(host, st, w)
    lin = m.linearize(nav, Calib(lever_val), host.frame.world)
    W = _whiten(lin.cov)
    H_m = {X(K): W @ _pose_jac(lin.jac, 3, nav.R_w_b), V(K): W @ lin.jac["vel"], L(0): W @ lin.jac["lever"]}
    _assert_same(e_f, H_f, -W @ lin.residual, H_m, "gnss_vel with lever arm")


def test_zupt_factor_equals_the_model(state):
    st, w = state
    host = _Host(_config())
    m = ZuptMeas(1.0, 0.02, "gnss_speed")
    e_f, H_f = _factor_whitened(_single(_build(host, m, st, w)), _values(st))
    lin = m.linearize(_nav(host, st, w), Calib(), host.frame.world)
    W = _whiten(lin.cov)
    _assert_same(e_f, H_f, -W @ lin.residual, {V(K): W @ lin.jac["vel"]}, "zupt")


def test_custom_nhc_factor_equals_the_model(state):
    st, w = state
    host = _Host(_config(nhc_factor="custom"))
    m = NhcMeas(1.0, 0.1, 0.15)
    e_f, H_f = _factor_whitened(_single(_build(host, m, st, w)), _values(st))
    nav = _nav(host, st, w)
    lin = m.linearize(nav, Calib(LEVER_B, R_V_B, NHC_POINT_B), host.frame.world)
    W = _whiten(lin.cov)
    H_m = {X(K): W @ _pose_jac(lin.jac, 2, nav.R_w_b), V(K): W @ lin.jac["vel"]}
    _assert_same(e_f, H_f, -W @ lin.residual, H_m, "nhc (custom)")


def test_nhc_between_factor_error_is_the_model_for_a_constant_twist(state):
    """The default NHC factor constrains the displacement between keyframes (module docstring of the graph): for a
    constant-twist motion ending in the state, its informative whitened rows are the model's whitened error."""
    st, w = state
    host = _Host(_config())
    m = NhcMeas(1.0, 0.1, 0.15)
    dt = 0.1
    graph = _build(host, m, st, w)
    nav = _nav(host, st, w)
    xi_b = np.concatenate([nav.omega_eb_b, nav.R_w_b.T @ nav.vel_w])      # body twist [ω_eb; v_b]
    values = _values(st, {X(K - 1): st.pose.compose(gtsam.Pose3.Expmap(-xi_b * dt))})
    e_f, _ = _factor_whitened(_single(graph), values)
    lin = m.linearize(nav, Calib(LEVER_B, R_V_B, NHC_POINT_B), host.frame.world)
    np.testing.assert_allclose(e_f[4:6], -_whiten(lin.cov) @ lin.residual, atol=TOL, rtol=0)
    assert np.abs(e_f[:4]).max() < FREE_ROW_TOL


def test_nhc_factor_with_the_installation_variable_is_the_model_for_a_constant_twist(state):
    """With the mounting / NHC point as a variable T_b_v (M0) the NHC between-factor's error is the model's at the
    installation T holds."""
    st, w = state
    host = _Host(_config(), install_key=M(0))
    m = NhcMeas(1.0, 0.1, 0.15)
    dt = 0.1
    graph = _build(host, m, st, w)
    nav = _nav(host, st, w)
    xi_b = np.concatenate([nav.omega_eb_b, nav.R_w_b.T @ nav.vel_w])
    R_v_b = R_V_B @ euler_to_R(0.5 * DEG, 1.0 * DEG, -1.5 * DEG)
    c_b = NHC_POINT_B + np.array([0.2, -0.05, 0.1])
    values = _values(st, {X(K - 1): st.pose.compose(gtsam.Pose3.Expmap(-xi_b * dt)),
                          M(0): gtsam.Pose3(gtsam.Rot3(R_v_b.T), c_b)})
    e_f, H_f = _factor_whitened(_single(graph), values)
    assert set(H_f) == {X(K - 1), X(K), M(0)}
    lin = m.linearize(nav, Calib(LEVER_B, R_v_b, c_b), host.frame.world)
    np.testing.assert_allclose(e_f, -_whiten(lin.cov) @ lin.residual, atol=TOL, rtol=0)


def test_height_factor_equals_the_model(state):
    st, w = state
    host = _Host(_config())
    host._last_gnss_height = (0.0, host.frame.world.lla(np.asarray(st.pose.translation()))[2] + 0.8, 0.4)
    m = HeightMeas(1.0)
    e_f, H_f = _factor_whitened(_single(_build(host, m, st, w)), _values(st))
    nav = _nav(host, st, w)
    sig = max(0.4, host.gc.height_sigma_floor_m)
    lin = HeightMeas(1.0, host._last_gnss_height[1], sig).linearize(nav, Calib(), host.frame.world)
    W = _whiten(lin.cov)
    np.testing.assert_allclose(e_f[0], (-W @ lin.residual)[0], atol=TOL, rtol=0)
    np.testing.assert_allclose(H_f[X(K)][0], (W @ _pose_jac(lin.jac, 1, nav.R_w_b))[0], atol=TOL, rtol=0)
    assert np.abs(H_f[X(K)][1:]).max() < FREE_ROW_TOL * np.abs(H_f[X(K)][0]).max()


def test_heading_factor_equals_the_model_about_the_down_axis(state):
    st, w = state
    host = _Host(_config())
    m = HeadingMeas(1.0, 2.05, 0.02)
    e_f, H_f = _factor_whitened(_single(_build(host, m, st, w)), _values(st))
    nav = _nav(host, st, w)
    lin = m.linearize(nav, Calib(), host.frame.world)
    W = _whiten(lin.cov)
    np.testing.assert_allclose(e_f[0], (-W @ lin.residual)[0], atol=TOL, rtol=0)
    # NATIVE_APPROXIMATIONS["heading"]: the factor's information acts about the local down axis d only; the
    # model's Jacobian on a rotation about d is the same
    lat, lon, _ = host.frame.world.lla(nav.pos_w)
    d_b = nav.R_w_b.T @ host.frame.R_t_ned(lat, lon)[:, 2]
    J_m = (W @ _pose_jac(lin.jac, 1, nav.R_w_b))[0]
    np.testing.assert_allclose(H_f[X(K)][0] @ np.concatenate([d_b, np.zeros(3)]),
                               J_m @ np.concatenate([d_b, np.zeros(3)]), atol=TOL, rtol=0)
    assert np.abs(H_f[X(K)][1:]).max() < FREE_ROW_TOL * np.abs(H_f[X(K)][0]).max()


# --- the generic factor of a model -----------------------------------------------------------------------------

def _generic_cases(host, st):
    lat, lon, _ = host.frame.world.lla(np.asarray(st.pose.translation()))
    h_ref = host.frame.world.lla(np.asarray(st.pose.translation()))[2] + 0.8
    return [OdometerMeas(1.0, 12.1, 0.05), ZaruMeas(1.0, np.array([0.02, -0.01, 0.05]), 1e-3),
            _gnss_pos(host, st), _gnss_vel(), ZuptMeas(1.0, 0.02), NhcMeas(1.0, 0.1, 0.15),
            HeightMeas(1.0, h_ref, 0.4), HeadingMeas(1.0, 2.05, 0.02), StepSpeedMeas(1.0, 1.3, 0.15)]


@pytest.mark.parametrize("with_keys", [False, True])
def test_generic_model_factor_equals_the_model_and_its_finite_differences(state, with_keys):
    st, w = state
    host = _Host(_config())
    nav = _nav(host, st, w)
    lever_val = LEVER_B + np.array([0.03, -0.02, 0.05])
    T_val = gtsam.Pose3(gtsam.Rot3(R_V_B.T), NHC_POINT_B + np.array([0.05, 0.02, -0.03]))
    keys = ModelKeys(X(K), V(K), B(K), L(0), M(0)) if with_keys else ModelKeys(X(K), V(K))
    values = _values(st, {L(0): lever_val, M(0): T_val} if with_keys else None)
    calib = Calib(LEVER_B, R_V_B, NHC_POINT_B)
    omega_nb = w - nav.R_w_b.T @ host.frame.omega_ie_t
    fixed = ModelPoint(host.frame.world, omega_nb, st.bias.gyroscope(), calib)
    for m in _generic_cases(host, st):
        at = Calib(lever_val, T_val.rotation().matrix().T, np.asarray(T_val.translation())) if with_keys else calib
        lin = m.linearize(nav, at, host.frame.world)
        f = model_factor(m, keys, fixed, gtsam.noiseModel.Gaussian.Covariance(lin.cov))
        e_f, H_f = _factor_whitened(f, values)
        W = _whiten(lin.cov)
        z = np.zeros((lin.dim, 3))
        H_m = {X(K): W @ _pose_jac(lin.jac, lin.dim, nav.R_w_b), V(K): W @ lin.jac.get("vel", z)}
        if with_keys:
            H_m[B(K)] = W @ np.hstack([z, lin.jac.get("bg", z)])
            H_m[L(0)] = W @ lin.jac.get("lever", z)
            H_m[M(0)] = W @ np.hstack([-lin.jac.get("mount", z), lin.jac.get("nhc_point", z) @ R_V_B.T])
        _assert_same(e_f, H_f, -W @ lin.residual, H_m, f"generic {m.kind}")
        _assert_finite_differences(f, values, H_f, m.kind)


def _assert_finite_differences(f, values: gtsam.Values, H_f: dict, what: str) -> None:
    """Central differences of the whitened error over each key's tangent space (gtsam ``retract``)."""
    for key, H in H_f.items():
        for i in range(H.shape[1]):
            d = np.zeros(H.shape[1])
            d[i] = FD_STEP
            vp, vm = gtsam.Values(values), gtsam.Values(values)
            vp.update(key, _retract(values, key, d))
            vm.update(key, _retract(values, key, -d))
            num = (f.whitenedError(vp) - f.whitenedError(vm)) / (2 * FD_STEP)
            np.testing.assert_allclose(H[:, i], num, atol=FD_TOL * max(1.0, np.abs(H).max()), rtol=0,
                                       err_msg=f"{what}: column {i} of {gtsam.Symbol(key).string()}")


def _retract(values: gtsam.Values, key: int, d: np.ndarray):
    c = gtsam.Symbol(key).chr()
    if c in (ord("x"), ord("m")):
        return values.atPose3(key).retract(d)
    if c == ord("b"):
        return values.atConstantBias(key).retract(d)
    return np.asarray(values.atVector(key), float) + d


def test_odometer_reaches_the_graph_as_the_generic_factor(state):
    st, w = state
    host = _Host(_config())
    graph = _build(host, OdometerMeas(1.0, 12.1, 0.05), st, w)
    f = _single(graph)
    assert isinstance(f, gtsam.CustomFactor)
    assert set(f.keys()) == {X(K), V(K), B(K)}          # ω_eb × c depends on the gyro bias
    assert host.res.counts == {"odometer": 1}
