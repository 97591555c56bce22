"""Time-correlated (first-order Gauss-Markov) GNSS position error: ``aiding.gnss.correlated_error``.

Physics checked: the exact discrete Gauss-Markov propagation keeps the error block stationary; on a simulated drive
whose fixes carry a known Gauss-Markov error, modelling it (EKF states / graph variables) lowers the smoothed error
against white-noise modelling with the same total variance; the EKF-RTS and the batch smoother agree, and so do the
EKF and the isam2 filtered output; the graph's GNSS innovations include the predicted correlated error (its mean,
covariance and cross-covariance with the position), so that their normalised RMS is near 1 and equals the EKF's.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.signal import lfilter

from fgnav import schema as S
from fgnav.backends import SMOOTHER_BACKENDS, get_backend
from fgnav.backends.ekf import filter_and_smoother
from fgnav.config import Config, ConfigError
from fgnav.constants import DEG
from fgnav.frames import R_ecef_ned, ecef_to_lla, lla_to_ecef
from test_graph_sim import TACTICAL, simulate_drive, truth_errors

#: the simulated fix error: Gauss-Markov part (per horizontal axis, vertical, correlation time) and white part
GM_SIGMA_H_M, GM_SIGMA_V_M, GM_TAU_S = 1.5, 2.0, 30.0
WHITE_SIGMA_H_M, WHITE_SIGMA_V_M = 0.3, 0.5
DURATION_S = 240.0
SCORE_AFTER_ALIGN_S = 30.0
#: drives (one realisation of a 30-s Gauss-Markov error over 240 s holds few independent samples, so the claim is
#: about the mean over drives: in a single drive white-noise modelling can win by chance)
SEEDS = tuple(range(8))
#: With the error modelled, the linear-Gaussian smoother is the minimum-mean-square-error estimator, so its EXPECTED
#: squared error is below the mismatched (white-noise) one's: the mean over drives of the per-drive difference
#: d = MSE_white − MSE_correlated [m²] is tested positive with Student's t over the drives' own spread (one-sided,
#: this confidence): mean d > t_{p, n−1} · std(d) / √n. Measured (seeds 0-7, ekf-rts): horizontal RMS white /
#: correlated 1.54/1.42, 1.65/0.65, 1.92/1.46, 1.19/0.85, 1.38/0.96, 0.48/0.74, 0.83/0.70, 1.29/1.09 m: mean
#: d = 0.78 m², t = 2.66 against t_{0.95, 7} = 1.89 (batch alike). (A per-drive ratio test is weaker: seed 5's
#: small white-model error makes its ratio −0.54.)
GAIN_CONFIDENCE = 0.95
#: EKF-RTS and batch smoother, same models: horizontal RMS within this of each other [m]
ATOL_BACKENDS_M = 0.10
#: EKF and isam2 filtered output, same models (forward filters): horizontal RMS within this of each other [m]
ATOL_FILTERS_M = 0.10
#: normalised GNSS-position innovations of a consistent filter have unit RMS; per drive ~215 fixes × 3 components of
#: unit normals give a sample RMS with a standard deviation of 1/√(2 · 645) = 0.028, and consecutive innovations are
#: correlated (Gauss-Markov error), which widens it: allow 0.1 [-]
ATOL_NORM_RMS = 0.10
#: isam2 and EKF normalised-innovation RMS within this fraction of each other [-] (before the fix: isam2 1.97 /
#: 1.43 against EKF 1.01 / 0.99 on seeds 1, 3 — the S without the predicted error's covariance)
RTOL_NORM_RMS_BACKENDS = 0.05
#: stationarity of the exact Gauss-Markov propagation [m²]
ATOL_COV_M2 = 1e-12


def _with_gm_errors(data, seed: int):
    """``data`` with a Gauss-Markov + white NED error added to its (error-free) fixes; reported sigmas = white."""
    rng = np.random.default_rng(seed)
    g = data.gnss.copy()
    n = len(g)
    phi = np.exp(-1.0 / GM_TAU_S)                      # 1 Hz fixes
    drive = rng.standard_normal((n, 3)) * np.sqrt(1.0 - phi**2)
    drive[0] = rng.standard_normal(3)                  # stationary start
    gm = lfilter([1.0], [1.0, -phi], drive, axis=0) * np.array([GM_SIGMA_H_M, GM_SIGMA_H_M, GM_SIGMA_V_M])
    err_ned = gm + rng.standard_normal((n, 3)) * np.array([WHITE_SIGMA_H_M, WHITE_SIGMA_H_M, WHITE_SIGMA_V_M])
    lat, lon = g[S.LAT].to_numpy() * DEG, g[S.LON].to_numpy() * DEG
    p = lla_to_ecef(lat, lon, g[S.H].to_numpy()) + np.einsum("nij,nj->ni", R_ecef_ned(lat, lon), err_ned)
    la, lo, h = ecef_to_lla(p)
    g[S.LAT], g[S.LON], g[S.H] = la / DEG, lo / DEG, h
    for c, s in zip(S.POS_SIGMA, (WHITE_SIGMA_H_M, WHITE_SIGMA_H_M, WHITE_SIGMA_V_M)):
        g[c] = s
    return replace(data, gnss=g)


def _cfg(backend: str, correlated: bool) -> Config:
    cfg = Config(backend=backend, imu=TACTICAL)
    gc = cfg.aiding.gnss
    if correlated:
        gc = replace(gc, correlated_error=True, correlated_sigma_h_m=GM_SIGMA_H_M,
                     correlated_sigma_v_m=GM_SIGMA_V_M, correlated_tau_s=GM_TAU_S)
    else:
        # white-noise modelling with the true total sigma (horizontal; the vertical scale follows), the smoothers too
        gc = replace(gc, pos_sigma_scale=float(np.hypot(WHITE_SIGMA_H_M, GM_SIGMA_H_M) / WHITE_SIGMA_H_M),
                     smoother_correlated_error="same")
    return replace(cfg, aiding=replace(cfg.aiding, gnss=gc))


def _norm_rms(sol) -> float:
    """RMS of the normalised GNSS-position innovations (all components, every fix) [-]."""
    inn = sol.innovations
    return float(np.sqrt(np.mean(inn.loc[inn["kind"] == "gnss_pos", "normalized"].to_numpy() ** 2)))


def _h_rms(sol, data) -> float:
    e = truth_errors(sol.traj, data.truth)
    keep = sol.traj[S.T].to_numpy() >= sol.alignment_time_s + SCORE_AFTER_ALIGN_S
    e = e.loc[keep]
    return float(np.sqrt(np.mean(e.pos_n**2 + e.pos_e**2)))


@pytest.fixture(scope="module")
def results():
    """Horizontal RMS [m] per (backend, correlated model on/off), one value per seed (ekf-rts, batch: smoothed;
    ekf, isam2: filtered, correlated model only), and the normalised GNSS-position innovation RMS per
    ("norm", backend) with the correlated model (ekf: the forward EKF's innovations; isam2: the causal pass's)."""
    out = {}
    for seed in SEEDS:
        drive = _with_gm_errors(simulate_drive(duration_s=DURATION_S, seed=seed, sigma_pos_h_m=0.0,
                                               sigma_pos_v_m=0.0), seed=100 + seed)
        for be in ("ekf-rts", "batch"):
            for corr in (False, True):
                if be == "ekf-rts" and corr:
                    fwd, sol = filter_and_smoother(drive, _cfg(be, corr), False)
                    out.setdefault(("ekf", True), []).append(_h_rms(fwd, drive))
                    out.setdefault(("norm", "ekf"), []).append(_norm_rms(fwd))
                else:
                    sol = get_backend(be)(drive, _cfg(be, corr), False)
                out.setdefault((be, corr), []).append(_h_rms(sol, drive))
        cfg = _cfg("isam2", True)
        sol = get_backend("isam2")(drive, replace(cfg, graph=replace(cfg.graph, smoothed_output=False)), False)
        out.setdefault(("isam2", True), []).append(_h_rms(sol, drive))
        out.setdefault(("norm", "isam2"), []).append(_norm_rms(sol))
    return {k: np.array(v) for k, v in out.items()}


def test_gauss_markov_propagation_is_exact_and_stationary():
    """From the steady state, the error block stays at Σ over any step, and its cross-covariances decay by φ."""
    from fgnav.backends.ekf.filter import _Filter
    from test_graph_sim import truth_initial_state
    data = simulate_drive(duration_s=30.0, seed=1)
    cfg = _cfg("ekf", True)
    f = _Filter(data, cfg, truth_initial_state(data, 1000.0), rts=True)
    sl = f.layout.gnss_err
    assert sl is not None and f.layout.n == 18
    np.testing.assert_allclose(f.P[sl, sl], f.gm_cov, atol=ATOL_COV_M2)
    f.P[sl, 0:3] = f.P[0:3, sl] = 0.1 * np.eye(3)
    Phi = np.eye(f.layout.n)
    dt = 7.0
    f.propagate_gnss_err(dt, Phi)
    phi = np.exp(-dt / GM_TAU_S)
    np.testing.assert_allclose(f.P[sl, sl], f.gm_cov, atol=ATOL_COV_M2)
    np.testing.assert_allclose(f.P[sl, 0:3], 0.1 * phi * np.eye(3), atol=ATOL_COV_M2)
    np.testing.assert_allclose(Phi[sl, sl], phi * np.eye(3), atol=1e-15)


@pytest.mark.parametrize("backend", SMOOTHER_BACKENDS)
def test_modelling_the_correlated_error_lowers_the_smoothed_error(results, backend):
    from scipy.stats import t as student_t
    d = results[backend, False] ** 2 - results[backend, True] ** 2          # per-drive MSE difference [m²]
    n = d.size
    bound = student_t.ppf(GAIN_CONFIDENCE, n - 1) * d.std(ddof=1) / np.sqrt(n)
    assert d.mean() > bound, (backend, d, bound)


def test_ekf_rts_and_batch_agree_with_the_correlated_model(results):
    d = np.abs(results["ekf-rts", True] - results["batch", True])
    assert np.all(d < ATOL_BACKENDS_M), results


def test_ekf_and_isam2_filtered_agree_with_the_correlated_model(results):
    d = np.abs(results["ekf", True] - results["isam2", True])
    assert np.all(d < ATOL_FILTERS_M), results


def test_gnss_innovations_include_the_correlated_error(results):
    """The recorded innovations are the ones the gate used: z − (p + R l + φ ĝ) with S including the predicted
    error's covariance and its cross-covariance with the position; then isam2's equal the EKF's and both are
    consistent (unit normalised RMS)."""
    ekf, isam2 = results["norm", "ekf"], results["norm", "isam2"]
    np.testing.assert_allclose(ekf, 1.0, atol=ATOL_NORM_RMS)
    np.testing.assert_allclose(isam2, 1.0, atol=ATOL_NORM_RMS)
    np.testing.assert_allclose(isam2, ekf, rtol=RTOL_NORM_RMS_BACKENDS)


def test_graph_rejects_correlated_error_with_lever_arm_estimation():
    from fgnav.backends.graph import GraphNavigator
    data = simulate_drive(duration_s=30.0, seed=1)
    cfg = _cfg("batch", True)
    cfg = replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, estimate_lever_arm=True)))
    with pytest.raises(ConfigError, match="correlated_error with estimate_lever_arm"):
        GraphNavigator(data, cfg)


def test_config_rejects_non_positive_correlation_time():
    from fgnav.config.sensors import GnssAidingConfig
    with pytest.raises(ConfigError, match="correlated_tau_s"):
        GnssAidingConfig(correlated_tau_s=0.0)
