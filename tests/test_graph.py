"""The factor-graph backends (isam2, batch) on exact simulated drives (:mod:`test_graph_sim`)."""

from __future__ import annotations

from dataclasses import replace

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from fgnav import schema as S
from fgnav.backends.graph import (GraphNavigator, GraphSolverError, _with_recovery, gnss_velocity_lever_factor,
                                  nhc_installation_factor, nhc_sqrt_information, run_batch, run_isam2)
from fgnav.backends import ONLINE_BACKENDS
from fgnav.config import Config, ConfigError, ImuNoiseConfig, config_from_dict
from fgnav.rotations import euler_to_R
from test_graph_sim import TACTICAL, simulate_drive, truth_errors, truth_initial_state

DEG = np.pi / 180
ATOL_POS_NOISE_FREE_M = 0.005      # 5 mm: noise-free IMU and GNSS, ~150 s with turns
ATOL_VEL_NOISE_FREE_MPS = 0.001
ATOL_ATT_NOISE_FREE_DEG = 0.002


def _cfg(**graph):
    cfg = Config(backend="isam2", imu=TACTICAL)
    return replace(cfg, graph=replace(cfg.graph, **graph)) if graph else cfg


def _with_constraints(cfg: Config, **kw) -> Config:
    return replace(cfg, aiding=replace(cfg.aiding, constraints=replace(cfg.aiding.constraints, **kw)))


def _with_gnss(cfg: Config, **kw) -> Config:
    return replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, **kw)))


def _with_policy(cfg: Config, **kw) -> Config:
    return replace(cfg, aiding=replace(cfg.aiding, policy=replace(cfg.aiding.policy, **kw)))


def _hmax_in(err, t, window):
    sel = (t >= window[0]) & (t < window[1])
    return float(np.max(np.hypot(err["pos_n"].to_numpy()[sel], err["pos_e"].to_numpy()[sel])))


@pytest.fixture(scope="module")
def noise_free():
    return simulate_drive(duration_s=150.0, seed=1, imu_errors=False, gnss_noise=False)


def test_noise_free_data_reproduce_the_truth(noise_free):
    """Error-free IMU and GNSS, started from the true state: filtered and smoothed solutions equal the truth."""
    sol = run_isam2(noise_free, _cfg(), progress=False, initial=truth_initial_state(noise_free, 1025.0))
    for traj in (sol.traj, sol.smoothed.traj):
        e = truth_errors(traj, noise_free.truth)
        assert np.max(np.abs(e[["pos_n", "pos_e", "pos_d"]].to_numpy())) < ATOL_POS_NOISE_FREE_M
        assert np.max(np.abs(e[["vel_n", "vel_e", "vel_u"]].to_numpy())) < ATOL_VEL_NOISE_FREE_MPS
        assert np.max(np.abs(e[["roll", "pitch", "heading"]].to_numpy())) < ATOL_ATT_NOISE_FREE_DEG
    assert sol.info["n_keyframes"] == len(sol.traj)
    assert sol.info["frame"].startswith("local-level NED")


def test_imu_rate_output_follows_the_truth(noise_free):
    sol = run_isam2(noise_free, _cfg(output="imu", smoothed_output=False), progress=False,
                    initial=truth_initial_state(noise_free, 1025.0))
    t = sol.traj[S.T].to_numpy()
    assert np.all(np.diff(t) > 0)
    assert np.median(np.diff(t)) == pytest.approx(0.01, abs=1e-9)           # every IMU sample
    e = truth_errors(sol.traj, noise_free.truth)
    assert np.max(np.abs(e[["pos_n", "pos_e", "pos_d"]].to_numpy())) < ATOL_POS_NOISE_FREE_M


def test_keyframes_are_inserted_where_epochs_are_sparse():
    """Inside a GNSS outage with NHC off there are no epochs for 20 s: keyframes still come at keyframe_rate_hz."""
    outage = (1060.0, 1080.0)
    data = simulate_drive(duration_s=100.0, seed=9, outages=[outage])
    cfg = _with_constraints(_cfg(keyframe_rate_hz=2.0, smoothed_output=False), nhc=False, zupt=False)
    sol = run_isam2(data, cfg, progress=False)
    t = sol.traj[S.T].to_numpy()
    assert np.max(np.diff(t)) <= 0.5 + 1e-6
    inside = (t > outage[0]) & (t < outage[1])
    assert inside.sum() >= 38


def test_earth_rate_is_worth_metres_in_a_60_s_outage():
    """60 s without GNSS, error-free IMU, 49° N, true initial state: with Earth rate and Coriolis in the
    preintegration the drift is cm, without it metres.

    Expected size without: the gyros sense Ω_ie (15 deg/h) that the IMU factor books as body rotation, plus the
    unmodelled Coriolis 2 Ω v ≈ 1.5 mm/s² at 10 m/s: 0.5 · 1.5e-3 · 60² ≈ 2.7 m from Coriolis alone.
    """
    outage = (1100.0, 1160.0)
    data = simulate_drive(duration_s=200.0, seed=2, imu_errors=False, gnss_noise=False, outages=[outage])
    cfg = _with_constraints(_cfg(smoothed_output=False), nhc=False, zupt=False)
    errs = {}
    for on in (True, False):
        sol = run_isam2(data, replace(cfg, graph=replace(cfg.graph, use_earth_rate=on)), progress=False,
                        initial=truth_initial_state(data, 1025.0))
        errs[on] = _hmax_in(truth_errors(sol.traj, data.truth), sol.traj[S.T].to_numpy(), outage)
    assert errs[True] < 0.05
    assert errs[False] > 1.0
    assert errs[False] > 20 * errs[True]


def test_nhc_bridges_an_outage():
    """A 60 s outage with a MEMS-like gyro: NHC (C++ between-factor) keeps the filtered drift smaller than without."""
    outage = (1100.0, 1160.0)
    mems = replace(TACTICAL, gyro_arw_deg_rthr=0.3, gyro_turn_on_sigma_deg_per_h=50.0, acc_turn_on_sigma_mg=3.0,
                   acc_vrw_mps_rthr=0.1, gyro_bias_sigma_deg_per_h=5.0, acc_bias_sigma_mg=0.2)
    data = simulate_drive(duration_s=200.0, seed=4, noise=mems, outages=[outage])
    base = replace(Config(backend="isam2", imu=mems), graph=replace(Config().graph, smoothed_output=False))
    out = {}
    for nhc in (True, False):
        cfg = _with_constraints(base, nhc=nhc, policy="thesis")
        sol = run_isam2(data, cfg, progress=False)
        out[nhc] = _hmax_in(truth_errors(sol.traj, data.truth), sol.traj[S.T].to_numpy(), outage)
        if nhc:
            assert sol.info["factor_counts"].get("nhc", 0) >= 55
    assert out[True] < out[False]


def test_height_constraint_holds_the_height_in_an_outage():
    """Thesis height constraint (inside outages, value and sigma of the last GNSS epoch) on a flat road: smaller
    vertical drift. (On a slope the constraint is wrong by the height change, as the thesis's rule assumes.)"""
    outage = (1100.0, 1160.0)
    mems = replace(TACTICAL, acc_vrw_mps_rthr=0.1, acc_turn_on_sigma_mg=3.0, acc_bias_sigma_mg=0.5)
    data = simulate_drive(duration_s=200.0, seed=12, noise=mems, outages=[outage], pitch_amp_rad=0.0)
    base = replace(Config(backend="isam2", imu=mems), graph=replace(Config().graph, smoothed_output=False))
    worst = {}
    for height in (True, False):
        sol = run_isam2(data, _with_constraints(base, height=height, policy="thesis"), progress=False)
        e = truth_errors(sol.traj, data.truth)
        t = sol.traj[S.T].to_numpy()
        worst[height] = float(np.max(np.abs(e["pos_d"].to_numpy()[(t >= outage[0]) & (t < outage[1])])))
        if height:
            assert sol.info["factor_counts"].get("height", 0) >= 55
    assert worst[True] < worst[False], worst


def test_external_heading_is_used():
    """Heading fixes (σ 0.05°) at every GNSS epoch: the filtered heading error stays within a few of their sigmas."""
    data = simulate_drive(duration_s=120.0, seed=13)
    rng = np.random.default_rng(13)
    t_g = data.gnss[S.T].to_numpy()
    hd = np.interp(t_g, data.truth[S.T].to_numpy(), np.unwrap(data.truth[S.ATT[2]].to_numpy() * DEG)) / DEG
    data.gnss["heading_deg"] = np.mod(hd + rng.standard_normal(t_g.size) * 0.05, 360.0)
    data.gnss["sigma_heading_deg"] = 0.05
    sol = run_isam2(data, _with_constraints(_cfg(smoothed_output=False), heading=True), progress=False)
    assert sol.info["factor_counts"].get("heading", 0) >= 90
    e = truth_errors(sol.traj, data.truth)["heading"].to_numpy()[10:]
    assert np.sqrt(np.mean(e**2)) < 0.1


def test_nhc_between_factor_measures_lateral_velocity_of_the_nhc_point():
    """Constant-twist motion: the whitened NHC error is (u_y, u_z) / σ of the NHC point's velocity, vehicle axes."""
    R_v_b = euler_to_R(0.01, 0.02, -0.036)           # mounting
    c_b = np.array([-1.9, 0.1, 0.4])                 # NHC point (rear axle)
    dt, sig_lat, sig_vert = 0.5, 0.1, 0.2
    omega_v = np.array([0.01, -0.02, 0.3])           # vehicle-frame twist (rad/s)
    u_v = np.array([12.0, 0.07, -0.03])              # NHC point velocity, vehicle axes (m/s)
    T = gtsam.Pose3(gtsam.Rot3(R_v_b.T), c_b)        # vehicle frame at the NHC point, in the body frame
    P_rel = gtsam.Pose3.Expmap(np.concatenate([omega_v, u_v]) * dt)
    A = T.compose(P_rel).compose(T.inverse())        # body relative motion X_i^-1 X_j
    X_i = gtsam.Pose3(gtsam.Rot3(euler_to_R(0.1, -0.05, 2.0)), np.array([10.0, -4.0, 1.0]))
    X_j = X_i.compose(A)
    model = gtsam.noiseModel.Gaussian.SqrtInformation(nhc_sqrt_information(R_v_b, c_b, sig_lat, sig_vert, dt), False)
    f = gtsam.BetweenFactorPose3(1, 2, gtsam.Pose3(), model)
    vals = gtsam.Values()
    vals.insert(1, X_i)
    vals.insert(2, X_j)
    w = model.whiten(f.unwhitenedError(vals))
    np.testing.assert_allclose(w[4:], [u_v[1] / sig_lat, u_v[2] / sig_vert], rtol=1e-9)
    assert np.max(np.abs(w[:4])) < 1e-6                 # rotation and forward motion are free


@pytest.fixture(scope="module")
def outlier_drive():
    """A drive with one GNSS fix moved 30 m north at t = 1080 s."""
    data = simulate_drive(duration_s=120.0, seed=5)
    i = int(np.flatnonzero(np.isclose(data.gnss[S.T].to_numpy(), 1080.0))[0])
    data.gnss.loc[i, S.LAT] += 30.0 / 6.37e6 / DEG
    return data


def _numeric_jacobians(factor, values, keys):
    """Central differences of the unwhitened error w.r.t. each key (retract perturbations), list of (m, d)."""
    eps = 1e-6
    out = []
    for key in keys:
        if values.exists(key) and isinstance(_value(values, key), gtsam.Pose3):
            d = 6
        else:
            d = 3
        J = np.zeros((factor.dim(), d))
        for i in range(d):
            cols = []
            for sgn in (1.0, -1.0):
                v2 = gtsam.Values(values)
                delta = np.zeros(d)
                delta[i] = sgn * eps
                x = _value(values, key)
                v2.update(key, x.retract(delta) if d == 6 else x + delta)
                cols.append(factor.unwhitenedError(v2))
            J[:, i] = (cols[0] - cols[1]) / (2 * eps)
        out.append(J)
    return out


def _value(values, key):
    try:
        return values.atPose3(key)
    except RuntimeError:
        return values.atVector(key)


@pytest.mark.parametrize("which", ["nhc_installation", "gnss_velocity_lever"])
def test_python_factor_jacobians_match_finite_differences(which):
    rng = np.random.default_rng(3)
    vals = gtsam.Values()
    xi, xj, m, v, lk = (gtsam.symbol("x", 1), gtsam.symbol("x", 2), gtsam.symbol("m", 0), gtsam.symbol("v", 2),
                        gtsam.symbol("l", 0))
    X_i = gtsam.Pose3(gtsam.Rot3(euler_to_R(0.1, -0.05, 2.0)), np.array([10.0, -4.0, 1.0]))
    vals.insert(xi, X_i)
    vals.insert(xj, X_i.compose(gtsam.Pose3.Expmap(np.array([0.02, -0.01, 0.3, 9.0, 0.4, -0.2]))))
    if which == "nhc_installation":
        vals.insert(m, gtsam.Pose3(gtsam.Rot3(euler_to_R(0.0, 0.01, 0.04)), np.array([-1.8, 0.1, 0.3])))
        f = nhc_installation_factor(xi, xj, m, 0.1, 0.2, 1.0)
        keys = [xi, xj, m]
    else:
        vals.insert(v, rng.standard_normal(3) * 5)
        vals.insert(lk, np.array([-1.4, 0.1, -1.0]))
        f = gnss_velocity_lever_factor(xj, v, lk, rng.standard_normal(3), np.array([0.05, -0.02, 0.3]),
                                       gtsam.noiseModel.Isotropic.Sigma(3, 1.0))
        keys = [xj, v, lk]
    lin = f.linearize(vals)
    A = lin.jacobian()[0]
    sig = np.array([0.1, 0.2]) if which == "nhc_installation" else np.ones(3)
    A_unwhitened = A * sig[:, None]
    numeric = np.hstack(_numeric_jacobians(f, vals, keys))
    np.testing.assert_allclose(A_unwhitened, numeric, atol=1e-5)


def test_robust_kernel_rejects_a_gnss_outlier(outlier_drive):
    """One fix 30 m off, no gating: with a Cauchy kernel the filtered error at that epoch stays sub-metre."""
    data, bad_t = outlier_drive, 1080.0
    errs = {}
    for kern in ("none", "cauchy"):
        cfg = _with_policy(_cfg(smoothed_output=False), robust_kernel=kern, robust_k=2.0, gate_probability=0.0)
        sol = run_isam2(data, cfg, progress=False)
        e = truth_errors(sol.traj, data.truth)
        j = int(np.flatnonzero(np.isclose(sol.traj[S.T].to_numpy(), bad_t))[0])
        errs[kern] = float(np.hypot(e["pos_n"][j], e["pos_e"][j]))
    # a Gaussian update moves the state by the gain P / (P + R) ≈ 0.15² / (0.15² + 0.5²) ≈ 0.08 of the 30 m
    assert errs["none"] > 1.5
    assert errs["cauchy"] < 0.5


def test_chi_square_gate_rejects_a_gnss_outlier(outlier_drive):
    """With the shared gate (aiding.policy.gate_probability) and no kernel the outlier is gated (one more rejected
    fix than on the clean drive) and the solution at that epoch is unaffected."""
    cfg = _with_policy(_cfg(smoothed_output=False), robust_kernel="none")
    clean = run_isam2(simulate_drive(duration_s=120.0, seed=5), cfg, progress=False)
    sol = run_isam2(outlier_drive, cfg, progress=False)
    n_clean = clean.info["aiding_counts"]["rejected"].get("gnss_pos", 0)
    assert sol.info["aiding_counts"]["rejected"].get("gnss_pos", 0) == n_clean + 1
    e = truth_errors(sol.traj, outlier_drive.truth)
    j = int(np.flatnonzero(np.isclose(sol.traj[S.T].to_numpy(), 1080.0))[0])
    assert np.hypot(e["pos_n"][j], e["pos_e"][j]) < 0.5
    # the innovations record it: the 30 m north residual, rejected, with a NIS past the gate
    inn = sol.innovations
    rows = inn[np.isclose(inn[S.T], 1080.0) & (inn["kind"] == "gnss_pos")]
    assert len(rows) == 3 and not rows["accepted"].any()
    assert rows["nis"].iloc[0] > chi2.ppf(cfg.aiding.policy.gate_probability, 3)
    assert np.linalg.norm(rows["innovation"].to_numpy()) == pytest.approx(30.0, abs=2.0)
    assert inn.loc[~np.isclose(inn[S.T], 1080.0), "accepted"].sum() > 0.95 * len(inn) - 3


def test_lever_arm_is_estimated():
    data = simulate_drive(duration_s=240.0, seed=6, sigma_pos_h_m=0.1, sigma_pos_v_m=0.15, sigma_vel_mps=0.02)
    cfg = _with_gnss(_cfg(), lever_arm_b_m=(0.0, 0.0, 0.0), estimate_lever_arm=True, lever_arm_sigma_m=1.0)
    sol = run_isam2(data, cfg, progress=False)
    # horizontal components are observable through the turns; the vertical one only through roll/pitch changes
    # (here < 1.2 deg), so it is shared with the IMU height and not checked
    np.testing.assert_allclose(sol.info["lever_arm_smoothed_b_m"][:2], data.lever_arm_b_m[:2], atol=0.1)


@pytest.mark.parametrize("runner", [run_isam2, run_batch])
def test_installation_estimate_without_nhc_factors(runner):
    """The car profile estimates the mounting, but with the NHC off (or a thesis policy without outages) no NHC
    factor ever refers to the installation variable: the whole-graph solves still find it (a KITTI run with
    ``aiding.constraints.nhc = false`` ended in "key m0 does not exist")."""
    data = simulate_drive(duration_s=60.0, seed=8)
    cfg = _with_constraints(_cfg(), nhc=False, estimate_mounting=True)
    sol = runner(data, cfg, progress=False)
    out = sol.smoothed if sol.smoothed is not None else sol
    assert len(out.traj) and np.isfinite(out.traj[S.LAT].to_numpy(float)).all()


def test_mounting_angles_are_estimated():
    """IMU mounted 1.5° pitched and −2.5° yawed in the car (unknown to the estimator): the graph's installation
    estimate (NHC with the installation variable) recovers pitch and yaw; roll is not observable from NHC."""
    mount = (0.0, 1.5, -2.5)
    data = simulate_drive(duration_s=240.0, seed=8, mount_rpy_deg=mount)
    cfg = _with_constraints(_cfg(), policy="always", estimate_mounting=True, mounting_sigma_deg=5.0)
    sol = run_isam2(data, cfg, progress=False)
    ATOL_MOUNT_DEG = 0.3
    for key in ("installation_causal", "installation_smoothed"):
        np.testing.assert_allclose(sol.info[key]["mounting_rpy_deg"][1:], mount[1:], atol=ATOL_MOUNT_DEG)
    # the same drive without estimating the mounting: NHC with the wrong axes biases the heading
    plain = run_isam2(data, _with_constraints(_cfg(), policy="always"), progress=False)
    err = [np.sqrt(np.mean(truth_errors(s.smoothed.traj, data.truth)["heading"].to_numpy()[30:] ** 2))
           for s in (sol, plain)]
    assert err[0] < err[1]
    # the NHC innovations show it: centred with the estimated installation, offset by the mounting error
    # (≈ 2.5° × 10 m/s lateral) without it
    ATOL_NHC_MEAN_MPS = 0.02
    mean = [abs(s.innovations.loc[s.innovations["kind"] == "nhc", "innovation"].mean()) for s in (sol, plain)]
    assert mean[0] < ATOL_NHC_MEAN_MPS and mean[1] > 5 * ATOL_NHC_MEAN_MPS, mean


def test_batch_has_marginal_covariances(noise_free):
    sol = run_batch(noise_free, _cfg(), progress=False)
    sig = sol.traj[S.POS_SIGMA + S.VEL_SIGMA + S.ATT_SIGMA].to_numpy()
    assert np.all(np.isfinite(sig)) and np.all(sig > 0)
    assert sol.info["batch_iterations"] >= 1


def test_indeterminate_system_names_the_variable_and_time(noise_free):
    """A GTSAM indeterminate-system error becomes a GraphSolverError naming the pose variable and its time."""
    nav = GraphNavigator(noise_free, _cfg(factorization="cholesky"))
    nav.res.t_key = [1000.0, 1001.0, 1002.5]
    g = gtsam.NonlinearFactorGraph()
    v = gtsam.Values()
    x = gtsam.symbol("x", 2)
    v.insert(x, gtsam.Pose3())
    R = np.zeros((6, 6))
    R[3:, 3:] = np.eye(3)                                   # translation only: rotation unconstrained
    g.add(gtsam.PriorFactorPose3(x, gtsam.Pose3(), gtsam.noiseModel.Gaussian.SqrtInformation(R, False)))
    isam = gtsam.ISAM2(nav._isam2_params())
    with pytest.raises(RuntimeError) as exc_info:
        isam.update(g, v)
    err = nav.solver_error(exc_info.value, "isam2 update")
    assert isinstance(err, GraphSolverError)
    assert "x2 (pose at t = 1002.500 s)" in str(err)
    with pytest.raises(GraphSolverError, match=r"x2 \(pose at t = 1002\.500 s\)"):
        nav._update(isam, g, gtsam.Values(), {}, False, 2)


def test_batch_recovers_by_adding_a_weak_prior(noise_free):
    nav = GraphNavigator(noise_free, _cfg(factorization="cholesky"))
    nav.res.t_key = [1000.0, 1001.0]
    x0, x1 = gtsam.symbol("x", 0), gtsam.symbol("x", 1)
    g = gtsam.NonlinearFactorGraph()
    g.add(gtsam.PriorFactorPose3(x0, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    R = np.zeros((6, 6))
    R[3:, 3:] = np.eye(3)
    g.add(gtsam.BetweenFactorPose3(x0, x1, gtsam.Pose3(), gtsam.noiseModel.Gaussian.SqrtInformation(R, False)))
    v = gtsam.Values()
    v.insert(x0, gtsam.Pose3())
    v.insert(x1, gtsam.Pose3())

    def solve(graph):
        isam = gtsam.ISAM2(nav._isam2_params())
        isam.update(graph, v)
        return isam.calculateEstimate()

    info: dict = {}
    out = _with_recovery(nav, g, v, solve, "test solve", info)
    assert out.exists(x1)
    assert "x1 (pose at t = 1001.000 s)" in info["recovered"][0]


def test_graph_config_errors_name_the_key():
    with pytest.raises(ConfigError, match="graph.lag_s"):
        config_from_dict({"graph": {"lag_s": 0.0}})
    with pytest.raises(ConfigError, match="graph.nhc_factor"):
        config_from_dict({"graph": {"nhc_factor": "python"}})
    with pytest.raises(ConfigError, match="aiding.policy.robust_kernel_nhc"):
        config_from_dict({"aiding": {"policy": {"robust_kernel_nhc": "tukey"}}})
    with pytest.raises(ConfigError, match="graph.scale_factors"):
        config_from_dict({"graph": {"scale_factors": "yes"}})


# --- scale factors ---------------------------------------------------------------------------------------------

#: a MEMS-like error model: tactical noise and biases, 2 % gyro / 1 % accelerometer scale-factor priors
SF_NOISE = replace(TACTICAL, gyro_sf_sigma_ppm=20000.0, acc_sf_sigma_ppm=10000.0, sf_tau_s=36000.0)
SF_GYRO = (0.004, -0.006, 0.015)
SF_ACC = (0.008, -0.005, 0.003)
#: the z-gyro scale factor is observable through the heading changes of the turns (±1.2 rad swings, GNSS velocity
#: 0.05 m/s at 10 m/s ≈ 0.3° per fix): 240 s must pin it to 2000 ppm (13 % of the simulated 1.5 %)
ATOL_SF_GYRO_Z_PPM = 2000.0


@pytest.fixture(scope="module")
def sf_runs():
    data = simulate_drive(duration_s=240.0, seed=11, noise=SF_NOISE, gyro_sf=SF_GYRO, acc_sf=SF_ACC,
                          turn_amp_rad=1.2)
    cfg = Config(backend="isam2", imu=SF_NOISE)
    out = {}
    for mode in ("off", "on"):
        out[mode] = run_isam2(data, replace(cfg, graph=replace(cfg.graph, scale_factors=mode)), progress=False)
    return data, out


def _heading_rms_deg(traj, data, t_from_s):
    e = truth_errors(traj, data.truth)
    sel = traj[S.T].to_numpy() > t_from_s
    return float(np.sqrt(np.mean(e["heading"].to_numpy()[sel] ** 2)))


def test_scale_factors_are_recovered(sf_runs):
    data, runs = sf_runs
    sol = runs["on"]
    assert sol.info["scale_factors"] is True and runs["off"].info["scale_factors"] is False
    for key in ("final_gyro_sf_ppm", "smoothed_gyro_sf_ppm"):
        assert abs(sol.info[key][2] - SF_GYRO[2] * 1e6) < ATOL_SF_GYRO_Z_PPM, key
    # the per-keyframe columns carry the same estimate
    assert sol.smoothed.traj["gyro_sf_z_ppm"].iloc[-1] == pytest.approx(sol.info["smoothed_gyro_sf_ppm"][2])


def test_scale_factor_estimation_improves_heading(sf_runs):
    """A 1.5 % z-gyro scale factor turns ±1.2 rad heading swings into ±1° errors that the GNSS velocity only
    partly corrects; with the scale-factor variables the heading error must at least halve (filter and smoother)."""
    data, runs = sf_runs
    t_from = data.imu[S.T].iloc[0] + 60.0
    for which in ("traj", "smoothed"):
        trajs = {m: (r.traj if which == "traj" else r.smoothed.traj) for m, r in runs.items()}
        rms = {m: _heading_rms_deg(tr, data, t_from) for m, tr in trajs.items()}
        assert rms["on"] < 0.5 * rms["off"], (which, rms)


def test_scale_factors_follow_the_ekf_state_count():
    cfg = config_from_dict({"ekf": {"n_states": 21}})
    data = simulate_drive(duration_s=30.0, seed=2)
    assert GraphNavigator(data, cfg).sf_on
    assert not GraphNavigator(data, config_from_dict({"ekf": {"n_states": 15}})).sf_on
    off = config_from_dict({"ekf": {"n_states": 21}, "graph": {"scale_factors": "off"}})
    assert not GraphNavigator(data, off).sf_on


# --- full GNSS covariance ----------------------------------------------------------------------------------------

def _with_correlated_fixes(data, sig_neu_m, rho_ne, rho_eu, rho_un, seed):
    """Replace the fixes' noise by noise of the RTKLIB-style full NEU covariance; add the sdne/sdeu/sdun columns
    (signed square roots of the covariances, :func:`fgnav.io.rtklib.covariance_neu`)."""
    from fgnav.frames import R_ecef_ned, ecef_to_lla, lla_to_ecef
    rng = np.random.default_rng(seed)
    g = data.gnss.copy()
    s = np.asarray(sig_neu_m, float)
    c_ne, c_eu, c_un = rho_ne * s[0] * s[1], rho_eu * s[1] * s[2], rho_un * s[2] * s[0]
    P = np.array([[s[0]**2, c_ne, c_un], [c_ne, s[1]**2, c_eu], [c_un, c_eu, s[2]**2]])
    d_neu = rng.standard_normal((len(g), 3)) @ np.linalg.cholesky(P).T
    lat, lon, h = g[S.LAT].to_numpy() * DEG, g[S.LON].to_numpy() * DEG, g[S.H].to_numpy()
    d_ned = d_neu * np.array([1.0, 1.0, -1.0])
    pos = lla_to_ecef(lat, lon, h) + np.einsum("nij,nj->ni", R_ecef_ned(lat, lon), d_ned)
    lat2, lon2, h2 = ecef_to_lla(pos)
    g[S.LAT], g[S.LON], g[S.H] = lat2 / DEG, lon2 / DEG, h2
    for c, v in zip(S.POS_SIGMA, s):
        g[c] = v
    for c, v in (("sdne_m", c_ne), ("sdeu_m", c_eu), ("sdun_m", c_un)):
        g[c] = np.sign(v) * np.sqrt(abs(v))
    return replace(data, gnss=g), P


def test_full_gnss_covariance_is_built_from_the_rtklib_columns():
    """The shared stream (aiding.gnss.full_covariance) carries the receiver's correlations with its own sigmas."""
    from fgnav.models.stream import gnss_table, iter_epochs
    data, P_neu = _with_correlated_fixes(simulate_drive(duration_s=30.0, seed=3, gnss_noise=False),
                                         (2.0, 3.0, 6.0), 0.6, -0.3, 0.2, seed=1)
    cfg = _with_gnss(Config(imu=TACTICAL), pos_sigma_floor_m=2.5, full_covariance=True)
    tab = gnss_table(data, cfg)
    F = np.diag([1.0, 1.0, -1.0])
    expected = F @ P_neu @ F
    # the north sigma is floored at 2.5 m (as without correlations) with RTKLIB's correlations kept
    expected[0, :] *= 2.5 / 2.0
    expected[:, 0] *= 2.5 / 2.0
    np.testing.assert_allclose(tab.cov_ned_m2[0], expected, rtol=1e-12)
    assert tab.cov_vel_ned_mps2 is None                  # no velocity correlation columns in this set
    meas = [m for ep in iter_epochs(data, cfg) for m in ep.measurements if m.kind == "gnss_pos"]
    np.testing.assert_allclose(meas[0].cov_ned_m2, expected, rtol=1e-12)
    assert gnss_table(data, _with_gnss(cfg, full_covariance=False)).cov_ned_m2 is None
    assert gnss_table(simulate_drive(duration_s=30.0, seed=3), cfg).cov_ned_m2 is None   # no RTKLIB columns


@pytest.mark.parametrize("backend", ONLINE_BACKENDS)
def test_full_gnss_covariance_improves_position_with_correlated_fixes(backend):
    """Fixes with strongly correlated north/east errors (ρ = 0.9, σ = 3 m): the error along the north-east
    anti-diagonal has σ √(1 − ρ) ≈ 0.95 m, which only the full covariance exploits — in both backends, through
    the shared measurement (aiding.gnss.full_covariance)."""
    from fgnav.backends import get_backend
    data, _ = _with_correlated_fixes(simulate_drive(duration_s=180.0, seed=4, gnss_noise=False),
                                     (3.0, 3.0, 5.0), 0.9, 0.0, 0.0, seed=2)
    cfg = _with_gnss(replace(_cfg(smoothed_output=False), backend=backend), use_velocity=False)
    rms = {}
    for mode in ("diagonal", "full"):
        sol = get_backend(backend)(data, _with_gnss(cfg, full_covariance=mode == "full"), False)
        if backend == "isam2":
            assert sol.info["gnss_covariance"] == mode
        e = truth_errors(sol.traj, data.truth)
        sel = sol.traj[S.T].to_numpy() > sol.alignment_time_s + 30.0
        rms[mode] = float(np.sqrt(np.mean(e["pos_n"][sel] ** 2 + e["pos_e"][sel] ** 2)))
    assert rms["full"] < 0.8 * rms["diagonal"], rms


#: a phone-grade IMU (hguide-motox [imu] noise, thesis Table 6-2) with small turn-on biases (the phone pipeline
#: removes the turn-on biases before the backends run)
PHONE_NOISE = ImuNoiseConfig(gyro_arw_deg_rthr=34.377, acc_vrw_mps_rthr=0.6, gyro_bias_sigma_deg_per_h=175.02,
                             acc_bias_sigma_mg=0.086526, bias_tau_s=14400.0, gyro_turn_on_sigma_deg_per_h=50.0,
                             acc_turn_on_sigma_mg=2.0, gyro_sf_sigma_ppm=30000.0, acc_sf_sigma_ppm=10000.0)
#: roll and pitch rates of the simulated car are within the noise of a 1-s mean (0.01 rad/s): their scale factors
#: carry no information and must stay near the prior's zero instead of being fitted to the noise
ATOL_SF_UNOBSERVABLE_PPM = 10000.0
#: the z-gyro scale factor through the turns, phone noise, 3 m / 0.3 m/s GNSS and NHC, 300 s
ATOL_SF_GYRO_Z_PHONE_PPM = 5000.0


def test_scale_factors_are_not_fitted_to_phone_noise():
    data = simulate_drive(duration_s=300.0, seed=11, noise=PHONE_NOISE, imu_rate_hz=25.0, gyro_sf=(0.02, -0.03, 0.025),
                          turn_amp_rad=1.2, sigma_pos_h_m=3.0, sigma_pos_v_m=5.0, sigma_vel_mps=0.3)
    init = truth_initial_state(data, data.imu[S.T].iloc[0] + 20.0, PHONE_NOISE)
    # NHC at every epoch (as the phone configs): with 0.3 m/s GNSS velocity alone the heading is too weak a
    # reference for the z-gyro scale factor
    cfg = _with_constraints(Config(backend="isam2", imu=PHONE_NOISE), policy="always")
    est = {}
    for kappa in (0.0, 3.0):
        c = replace(cfg, graph=replace(cfg.graph, scale_factors="on", sf_regressor_min_snr=kappa,
                                       smoothed_output=False))
        est[kappa] = np.asarray(run_isam2(data, c, progress=False, initial=init).info["final_gyro_sf_ppm"])
    # with the noise threshold (default) the x/y scale factors stay at the prior; z is recovered
    assert np.all(np.abs(est[3.0][:2]) < ATOL_SF_UNOBSERVABLE_PPM), est[3.0]
    assert abs(est[3.0][2] - 25000.0) < ATOL_SF_GYRO_Z_PHONE_PPM, est[3.0]
    # without it the fit explains noise by scale factor: both x and y pushed far positive (true +2 % / -3 %)
    assert np.all(est[0.0][:2] - np.array([20000.0, -30000.0]) > ATOL_SF_UNOBSERVABLE_PPM), est[0.0]


def test_shared_gnss_measurement_uses_its_full_covariance():
    from fgnav.frames import R_ecef_ned
    from fgnav.models.measurements import Calib, GnssPosMeas, GnssVelMeas, NavPoint
    from fgnav.models.world import ECEF
    lat, lon = 0.61, 2.39
    P = np.array([[4.0, 1.5, -0.8], [1.5, 9.0, 0.6], [-0.8, 0.6, 36.0]])
    nav = NavPoint(np.array([-3.7e6, 3.6e6, 3.6e6]), np.zeros(3), np.eye(3))
    R = R_ecef_ned(lat, lon)
    for m in (GnssPosMeas(1.0, lat, lon, 10.0, np.sqrt(np.diag(P)), cov_ned_m2=P),
              GnssVelMeas(1.0, lat, lon, np.zeros(3), np.sqrt(np.diag(P)), cov_ned_mps2=P)):
        np.testing.assert_allclose(m.linearize(nav, Calib(), ECEF).cov, R @ P @ R.T, rtol=1e-12)
    diag = GnssPosMeas(1.0, lat, lon, 10.0, np.sqrt(np.diag(P))).linearize(nav, Calib(), ECEF).cov
    np.testing.assert_allclose(diag, R @ np.diag(np.diag(P)) @ R.T, rtol=1e-12)


# --- graceful stop (fgnav.runctl) ------------------------------------------------------------------------------

#: the stop is requested when this epoch is handed to the causal pass
STOP_AT_EPOCH = 30
#: stop-poll interval of the driver for the test (the 150 s drive has ~125 epochs, fewer than the default 200)
STOP_CHECK_EPOCHS_TEST = 20


@pytest.fixture
def stop_after_epochs(monkeypatch):
    """Request a stop (as SIGINT under :func:`fgnav.runctl.install_stop_handlers` would) when epoch STOP_AT_EPOCH
    is handed to the causal pass; yields a list that receives the time of that epoch [s]; clears the stop after."""
    import fgnav.backends.graph.navigator as G
    from fgnav import runctl
    from fgnav.backends import api

    original_iter_epochs = G.iter_epochs
    t_request = []

    def iter_epochs_then_stop(*a, **kw):
        for i, ep in enumerate(original_iter_epochs(*a, **kw)):
            if i == STOP_AT_EPOCH:
                t_request.append(float(ep.t_s))
                runctl.request_stop()
            yield ep

    monkeypatch.setattr(G, "iter_epochs", iter_epochs_then_stop)
    monkeypatch.setattr(api, "STOP_CHECK_EPOCHS", STOP_CHECK_EPOCHS_TEST)
    runctl.clear_stop()
    yield t_request
    runctl.clear_stop()


@pytest.mark.parametrize("backend", ["isam2", "batch"])
def test_a_stopped_run_returns_the_filtered_solution_so_far(noise_free, stop_after_epochs, backend):
    """A stop request ends the causal pass within one poll interval: the solution is marked partial, holds every
    keyframe up to the stop and at most the poll interval beyond it, the final solve is skipped, and the rows are
    the (correct) filtered estimates with their covariances."""
    run = run_isam2 if backend == "isam2" else run_batch
    sol = run(noise_free, _cfg(), progress=False, initial=truth_initial_state(noise_free, 1025.0))
    assert sol.info["partial"] is True and "skipped" in sol.info["partial_output"]
    assert sol.smoothed is None and "batch_iterations" not in sol.info
    t = sol.traj[S.T].to_numpy()
    (t_request,) = stop_after_epochs
    n_before = int(np.sum(t < t_request))
    assert n_before >= STOP_AT_EPOCH          # nothing before the request is lost
    assert n_before < len(sol.traj) <= n_before + STOP_CHECK_EPOCHS_TEST
    assert t[-1] < float(noise_free.imu[S.T].iloc[-1]) - 1.0
    assert len(sol.traj) == sol.info["n_keyframes"] and np.all(np.diff(t) > 0)
    e = truth_errors(sol.traj, noise_free.truth)
    assert np.max(np.abs(e[["pos_n", "pos_e", "pos_d"]].to_numpy())) < ATOL_POS_NOISE_FREE_M
    assert np.max(np.abs(e[["vel_n", "vel_e", "vel_u"]].to_numpy())) < ATOL_VEL_NOISE_FREE_MPS
    sig = sol.traj[S.POS_SIGMA + S.VEL_SIGMA].to_numpy()
    assert np.all(np.isfinite(sig)) and np.all(sig > 0)


def _standstill_between_factors(zaru: bool):
    """The identity BetweenFactorPose3 of consecutive standstill keyframes of a 40 s stop, ``aiding.constraints.zaru``."""
    data = simulate_drive(duration_s=70.0, seed=2, t_static_s=50.0, imu_errors=False, gnss_noise=False)
    cfg = _with_constraints(_cfg(smoothed_output=False), zaru=zaru)
    nav = GraphNavigator(data, cfg, truth_initial_state(data, 1010.0))
    res = nav.run()
    g = res.graph
    return [g.at(i) for i in range(g.size()) if isinstance(g.at(i), gtsam.BetweenFactorPose3)], res


def test_the_standstill_rotation_factor_follows_the_shared_zaru_switch():
    """``aiding.constraints.zaru`` (the key the EKF uses) switches the rotation part of the standstill
    between-factor, sigma ``aiding.constraints.zaru_sigma_radps`` · Δt; the displacement part stays.
    ``graph.zaru_sigma_radps`` is gone (one key, in ``[aiding.constraints]``)."""
    ROT_RAD = 1e-3       # a relative rotation far outside the ZARU sigma (1e-4 rad/s · Δt)
    SHIFT_M = 1e-3       # a relative displacement of 1 mm
    cc = Config().aiding.constraints
    for zaru in (True, False):
        factors, res = _standstill_between_factors(zaru)
        assert len(factors) >= 10, "the stop must give standstill between-factors"
        f = factors[len(factors) // 2]
        k_i, k_j = (gtsam.Symbol(key).index() for key in f.keys())
        dt_s = res.t_key[k_j] - res.t_key[k_i]
        vals = gtsam.Values()
        vals.insert(f.keys()[0], gtsam.Pose3())
        vals.insert(f.keys()[1], gtsam.Pose3(gtsam.Rot3.Rz(ROT_RAD), np.zeros(3)))
        e_rot = f.error(vals)
        vals.update(f.keys()[1], gtsam.Pose3(gtsam.Rot3(), np.array([SHIFT_M, 0.0, 0.0])))
        e_shift = f.error(vals)
        expected_rot = 0.5 * (ROT_RAD / (cc.zaru_sigma_radps * dt_s)) ** 2
        if zaru:
            assert e_rot == pytest.approx(expected_rot, rel=1e-3)
        else:
            assert e_rot < 1e-6 * expected_rot
        assert e_shift == pytest.approx(0.5 * (SHIFT_M / (cc.zupt_sigma_mps * dt_s)) ** 2, rel=1e-3)
    with pytest.raises(ConfigError, match="zaru_sigma_radps"):
        config_from_dict({"graph": {"zaru_sigma_radps": 1e-4}})
