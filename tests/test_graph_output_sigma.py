"""Sigmas on every IMU-rate output row of the graph backends (``graph.output = "imu"``; issue 5).

The rows between keyframes are integrated from the preceding keyframe; their sigmas propagate the keyframe's joint
marginal with the preintegration (filtered) or combine the neighbouring smoothed marginals (smoothed, batch)
(:mod:`fgnav.backends.graph`, *IMU-rate output*). Simulated drives of :mod:`test_graph_sim` (tactical IMU, 100 Hz,
1 Hz GNSS, one 30 s outage), as in :mod:`test_backends_consistency`.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends import get_backend
from fgnav.backends.ekf import run as run_ekf
from fgnav.backends.graph import run_batch, run_isam2
from fgnav.config import Config
from test_graph_sim import TACTICAL, simulate_drive, truth_errors

SEEDS = (0, 1, 2, 3, 4)
OUTAGE = (1100.0, 1130.0)
DURATION_S = 180.0
IMU_DT_S = 0.01
#: errors are scored from this long after the alignment (initial heading convergence excluded) [s]
SCORE_AFTER_ALIGN_S = 30.0
SIGMAS = S.POS_SIGMA + S.VEL_SIGMA + S.ATT_SIGMA
COMPONENTS = ["pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_u", "roll", "pitch", "heading"]
#: keyframe rows of the IMU-rate output are the keyframe output's rows (same run, same numbers) [-]
RTOL_SAME = 1e-12
#: a sigma may fall by this much from one row to the next inside an outage interval (round-off only) [m]
ATOL_MONOTONE_M = 1e-9
#: graph vs EKF position/velocity/attitude sigma in the outage. Both start from marginals of the same data and propagate the
#: same IMU noise densities, but the EKF models the bias as Gauss-Markov and discretises F at ekf.cov_interval_s,
#: the graph uses a bias random walk of the same driving density and GTSAM's preintegration covariance; over 30 s
#: (τ_bias ≫ 30 s) these differ by a few per cent (measured: ratio 0.995-1.031 at the rows, within-interval
#: growth 1.012 on seed 0), the tolerance leaves room for that
RTOL_EKF_SIGMA = 0.10
#: the row one IMU step before a measurement-free keyframe vs that keyframe's marginal: the remaining 10 ms of
#: growth is ≲ σ_v·Δt/σ_p ≈ 0.1 % (measured ≤ 0.10 %); leaving out preintMeasCov is off by 0.3-0.7 %, leaving
#: out the keyframe's cross-covariances by 9 % (measured on seed 0)
RTOL_CONTINUITY = 0.002


def _cfg(backend: str = "isam2", output: str = "imu", **aiding_constraints) -> Config:
    cfg = Config(backend=backend, imu=TACTICAL)
    cfg = replace(cfg, graph=replace(cfg.graph, output=output))
    if output == "imu":
        cfg = replace(cfg, ekf=replace(cfg.ekf, output="imu"))
    if aiding_constraints:
        cfg = replace(cfg, aiding=replace(cfg.aiding, constraints=replace(cfg.aiding.constraints,
                                                                          **aiding_constraints)))
    return cfg


def _run(fn, data, cfg):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return fn(data, cfg, progress=False)


@pytest.fixture(scope="module")
def runs():
    """Per seed: the drive, the isam2 solution (filtered + smoothed) and the batch solution, IMU-rate output."""
    out = []
    for seed in SEEDS:
        data = simulate_drive(duration_s=DURATION_S, seed=seed, outages=[OUTAGE])
        out.append((data, _run(run_isam2, data, _cfg()), _run(run_batch, data, _cfg("batch"))))
    return out


def _traj(run, which: str):
    _, sol, bat = run
    return {"filtered": sol.traj, "smoothed": sol.smoothed.traj, "batch": bat.traj}[which]


def _keyframe_times(traj) -> np.ndarray:
    return traj[S.T].to_numpy()[traj["keyframe"].to_numpy(bool)]


@pytest.mark.parametrize("which", ["filtered", "smoothed", "batch"])
def test_every_row_has_finite_positive_sigmas(runs, which):
    for run in runs:
        traj = _traj(run, which)
        t = traj[S.T].to_numpy()
        assert np.all(np.diff(t) > 0)
        assert np.median(np.diff(t)) == pytest.approx(IMU_DT_S, abs=1e-9)          # every IMU sample
        sig = traj[SIGMAS].to_numpy()
        assert np.all(np.isfinite(sig)) and np.all(sig > 0), f"{which}: rows without a positive sigma"


@pytest.fixture(scope="module")
def keyframe_runs(runs):
    """Seed 0 with keyframe output: the reference marginals."""
    data = runs[0][0]
    return _run(run_isam2, data, _cfg(output="keyframe")), _run(run_batch, data, _cfg("batch", output="keyframe"))


@pytest.mark.parametrize("which", ["filtered", "smoothed", "batch"])
def test_keyframe_rows_equal_the_marginals(runs, keyframe_runs, which):
    """At the keyframe times the IMU-rate output has the keyframe output's rows: estimates and marginal sigmas."""
    sol_k, bat_k = keyframe_runs
    ref = {"filtered": sol_k.traj, "smoothed": sol_k.smoothed.traj, "batch": bat_k.traj}[which]
    traj = _traj(runs[0], which)
    rows = traj.loc[traj["keyframe"].to_numpy(bool)].reset_index(drop=True)
    assert len(rows) == len(ref) == runs[0][1].info["n_keyframes"]
    cols = [S.T, S.LAT, S.LON, S.H, *S.VEL, *S.ATT, *SIGMAS]
    np.testing.assert_allclose(rows[cols].to_numpy(), ref[cols].to_numpy(), rtol=RTOL_SAME, atol=0)


def test_position_sigma_grows_between_keyframes_in_the_outage(runs):
    """Filtered rows between two keyframes in the outage: the prediction's position sigma never falls, and over
    the outage it grows."""
    data, sol, _ = runs[0]
    traj = sol.traj
    t = traj[S.T].to_numpy()
    t_key = _keyframe_times(traj)
    k_out = t_key[(t_key >= OUTAGE[0]) & (t_key <= OUTAGE[1])]
    sig = traj[S.POS_SIGMA].to_numpy()
    n_checked = 0
    for ta, tb in zip(k_out[:-1], k_out[1:]):
        sel = (t >= ta - 1e-9) & (t < tb - 1e-9)          # the keyframe row and the rows integrated from it
        assert sel.sum() > 10
        assert np.all(np.diff(sig[sel], axis=0) >= -ATOL_MONOTONE_M), f"position sigma falls in ({ta}, {tb})"
        n_checked += 1
    assert n_checked >= 25
    h = np.hypot(sig[:, 0], sig[:, 1])
    inside = (t > OUTAGE[0]) & (t < OUTAGE[1])
    assert h[inside][-1] > 2.0 * h[inside][0]


@pytest.fixture(scope="module")
def ekf_run(runs):
    data = runs[0][0]
    return _run(run_ekf, data, _cfg("ekf"))        # the estimator's own sigmas (no consider term)


def test_sigma_growth_matches_the_ekf_in_the_outage(runs, ekf_run):
    """At every IMU row of the outage the filtered position, velocity and attitude sigmas equal the EKF's (same
    noise configuration, same data) within RTOL_EKF_SIGMA, and so does the position sigma's growth within the
    keyframe intervals."""
    data, sol, _ = runs[0]
    g, e = sol.traj, ekf_run.traj
    common, ig, ie = np.intersect1d(np.round(g[S.T].to_numpy(), 6), np.round(e[S.T].to_numpy(), 6),
                                    return_indices=True)
    sel = (common > OUTAGE[0]) & (common < OUTAGE[1])
    assert sel.sum() > 0.9 * (OUTAGE[1] - OUTAGE[0]) / IMU_DT_S
    for cols in (S.POS_SIGMA, S.VEL_SIGMA, S.ATT_SIGMA):           # same columns, frames and Euler convention
        sg, se = g[cols].to_numpy()[ig][sel], e[cols].to_numpy()[ie][sel]
        ratio = sg / se
        assert np.all(np.abs(ratio - 1.0) <= RTOL_EKF_SIGMA), f"{cols}: graph/EKF sigma {ratio.min():.3f}..{ratio.max():.3f}"
    # growth inside the intervals: from each keyframe row to the row before the next one, summed over the outage
    t = common[sel]
    t_key = _keyframe_times(g)
    k_out = t_key[(t_key > OUTAGE[0]) & (t_key < OUTAGE[1])]
    hg = np.hypot(*g[S.POS_SIGMA[:2]].to_numpy()[ig][sel].T)
    he = np.hypot(*e[S.POS_SIGMA[:2]].to_numpy()[ie][sel].T)
    grow_g = grow_e = 0.0
    for ta, tb in zip(k_out[:-1], k_out[1:]):
        i = np.flatnonzero((t >= ta - 1e-9) & (t < tb - 1e-9))
        grow_g += hg[i[-1]] - hg[i[0]]
        grow_e += he[i[-1]] - he[i[0]]
    assert grow_e > 0
    assert grow_g / grow_e == pytest.approx(1.0, abs=RTOL_EKF_SIGMA)


def test_row_before_a_measurement_free_keyframe_carries_its_marginal(runs):
    """Without NHC/ZUPT a keyframe in the outage has no measurement: its marginal is the IMU factor's prediction,
    and the propagated sigma of the row one IMU step earlier must arrive there (the same covariance model)."""
    data = runs[0][0]
    sol = _run(run_isam2, data, replace(_cfg(nhc=False, zupt=False), graph=replace(_cfg().graph,
                                                                                  smoothed_output=False)))
    traj = sol.traj
    t = traj[S.T].to_numpy()
    t_key = _keyframe_times(traj)
    k_out = t_key[(t_key > OUTAGE[0] + 1.5) & (t_key < OUTAGE[1])]
    assert k_out.size >= 20
    i_key = np.searchsorted(t, k_out)
    for cols in (S.POS_SIGMA, S.VEL_SIGMA, S.ATT_SIGMA):
        before, at = traj[cols].to_numpy()[i_key - 1], traj[cols].to_numpy()[i_key]
        np.testing.assert_allclose(before, at, rtol=RTOL_CONTINUITY, err_msg=str(cols))


@pytest.mark.parametrize("which", ["filtered", "smoothed", "batch"])
def test_normalised_error_rms_of_the_imu_rows_is_between_half_and_two(runs, which):
    """rms(error / sigma) per component over the rows between keyframes, pooled over seeds, in [0.5, 2]."""
    z = []
    for run in runs:
        data, sol, _ = run
        traj = _traj(run, which)
        t = traj[S.T].to_numpy()
        keep = (t >= sol.alignment_time_s + SCORE_AFTER_ALIGN_S) & ~traj["keyframe"].to_numpy(bool)
        e = truth_errors(traj, data.truth).loc[keep]
        z.append(e[COMPONENTS].to_numpy() / e[["sigma_" + c for c in COMPONENTS]].to_numpy())
    rms = np.sqrt(np.mean(np.vstack(z) ** 2, axis=0))
    bad = {c: round(float(r), 2) for c, r in zip(COMPONENTS, rms) if not 0.5 <= r <= 2.0}
    assert not bad, f"{which}: rms(error/sigma) of the IMU rows outside [0.5, 2]: {bad}"


#: the Brownian-bridge variance is reproduced to round-off [-]
RTOL_BRIDGE = 1e-9


def test_smoothed_interval_covariance_is_the_brownian_bridge_for_a_random_walk():
    """bridge_cov on a pure random walk (A = I, no bias coupling, Q(t) = q t I) with both keyframes known exactly
    gives the Brownian-bridge variance q t (T − t) / T; with independent uncertain keyframes (P_k, P_j) it adds
    P_k (1 − t/T)² + P_j (t/T)²."""
    from fgnav.backends.graph import bridge_cov
    T_s, q = 1.0, 0.04
    t = np.linspace(0.1, 1.0, 10)                       # nodes, the last at the end keyframe
    Phi = np.zeros((t.size, 9, 15))
    Phi[:, :, :9] = np.eye(9)
    Q = np.zeros((t.size, 15, 15))
    Q[:, :9, :9] = q * t[:, None, None] * np.eye(9)
    P = bridge_cov(Phi, Q, np.zeros((24, 24)))
    ti = t[:-1]
    np.testing.assert_allclose(np.diagonal(P, axis1=1, axis2=2), np.repeat((q * ti * (T_s - ti) / T_s)[:, None], 9, 1),
                               rtol=RTOL_BRIDGE)
    # independent keyframe uncertainties P_k = a I, P_j = c I and the same random walk: the conditional mean
    # weights them by (1 − t/T) and t/T, plus the bridge variance
    a, c = 0.3, 0.7
    P_kj = np.zeros((24, 24))
    P_kj[:9, :9] = a * np.eye(9)
    P_kj[15:, 15:] = c * np.eye(9)
    P = bridge_cov(Phi, Q, P_kj)
    u = ti / T_s
    want = (1 - u) ** 2 * a + u**2 * c + q * ti * (T_s - ti) / T_s
    np.testing.assert_allclose(np.diagonal(P, axis1=1, axis2=2), np.repeat(want[:, None], 9, 1), rtol=RTOL_BRIDGE)


def _assert_rows_have_sigmas(traj, n_keyframes: int) -> None:
    assert np.all(np.diff(traj[S.T].to_numpy()) > 0)
    sig = traj[SIGMAS].to_numpy()
    assert np.all(np.isfinite(sig)) and np.all(sig > 0)
    assert int(traj["keyframe"].sum()) == n_keyframes


def test_scale_factor_variables_and_the_full_smoother_give_sigmas_on_every_row():
    """With per-keyframe scale factors (effective-bias variables e_k) and one full iSAM2 instead of the fixed lag,
    every filtered, smoothed and batch row has its sigmas."""
    data = simulate_drive(duration_s=90.0, seed=3, outages=[(1050.0, 1070.0)], gyro_sf=(3e-4, -2e-4, 1e-4))
    cfg = _cfg()
    cfg = replace(cfg, graph=replace(cfg.graph, scale_factors="on", smoother="full"))
    sol = _run(run_isam2, data, cfg)
    bat = _run(run_batch, data, replace(cfg, backend="batch"))
    n = sol.info["n_keyframes"]
    for traj in (sol.traj, sol.smoothed.traj, bat.traj):
        _assert_rows_have_sigmas(traj, n)
        n_imu_after_alignment = (data.imu[S.T].iloc[-1] - sol.alignment_time_s) / IMU_DT_S
        assert len(traj) >= 0.99 * n_imu_after_alignment                   # every IMU sample


def test_a_reinitialised_run_gives_sigmas_on_every_row():
    """An IMU gap too long to bridge starts a new chain (fgnav.backends.graph, *Divergence*): the rows of both
    chains carry sigmas, and there is no row between the gap and the new alignment."""
    from fgnav.sim import faults as F
    data, fault = F.imu_dropout(simulate_drive(duration_s=120.0, seed=11), 1060.0, duration_s=3.0)
    sol = _run(run_isam2, data, _cfg())
    assert sol.info["reinitialisations"] == 1
    t_new = sol.info["divergences"][0]["t_realigned_s"]
    n = sol.info["n_keyframes"]
    for traj in (sol.traj, sol.smoothed.traj):
        _assert_rows_have_sigmas(traj, n)
        t = traj[S.T].to_numpy()
        assert not np.any((t > fault.t_end_s + 1e-6) & (t < t_new - 1e-6))
