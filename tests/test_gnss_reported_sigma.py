"""``aiding.gnss.correlated_error = "reported"``: the fixes' reported covariance R_k is the TOTAL error covariance,
split per fix into a first-order Gauss-Markov part Σ_k = f R_k and a white part (1 − f) R_k
(:mod:`fgnav.models.gnss_error`).

Physics checked: the prior-variance track is the exact Gauss-Markov discretisation for a constant Σ (and composes
over sub-steps), follows a rise of Σ at once and lets a drop decay with τ/2, and its driving covariances are PSD;
the measurement's white and Gauss-Markov parts add up to the reported covariance. On simulated drives whose fixes
carry a known Gauss-Markov error with a reported (total) sigma that triples in a 70-s "canyon", the position
errors are inside the estimators' own 3σ and their normalised RMS is near 1 with mode "reported", and the
white-noise model (mode "off") is over-confident on the same data; the EKF and the isam2 filtered output, and the
EKF-RTS and the batch smoother, agree.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends import get_backend
from fgnav.config import Config, ConfigError
from fgnav.config.base import from_dict
from fgnav.config.sensors import GnssAidingConfig
from fgnav.constants import DEG
from fgnav.frames import R_ecef_ned, ecef_to_lla, lla_to_ecef
from fgnav.models.gnss_error import GmVarianceTrack, gm_phi, psd_part
from fgnav.models.measurements import Calib, GnssPosMeas, NavPoint
from fgnav.models.world import ECEF
from test_graph_sim import TACTICAL, simulate_drive, truth_errors

#: simulated fix error: Gauss-Markov share of the reported variance, correlation time [s], reported horizontal
#: sigma outside / inside the canyon [m] (vertical 1.5x), the canyon's span after the first fix [s]
FRACTION, TAU_S = 0.8, 60.0
SIGMA_OPEN_M, SIGMA_CANYON_M, V_OVER_H = 1.0, 3.0, 1.5
CANYON_S = (100.0, 170.0)
DURATION_S = 240.0
SCORE_AFTER_ALIGN_S = 30.0
SEEDS = (0, 1, 2, 3)
BACKENDS = ("ekf", "ekf-rts", "isam2", "batch")
#: algebra of the track [m²]
ATOL_M2 = 1e-12
#: a consistent estimator has ~99.7 % of its errors inside 3σ; a drive's ~180 scored seconds hold only ~3
#: correlation times of the error, so one drive's share scatters: every drive and axis at least this [-]
#: (measured, seeds 0-3: 1.0 on every drive and axis, all four backends)
MIN_INSIDE_3SIGMA = 0.90
#: pooled normalised RMS of the position error (error / own σ, all drives and axes) of a consistent estimator is 1;
#: with ~12 independent error samples per drive and axis the pooled value scatters by ~±0.1: this band [-]
#: (measured: ekf 1.037, isam2 1.039, ekf-rts 1.050, batch 1.052)
NRMS_BAND = (0.75, 1.3)
#: the white-noise model on the same data averages the correlated error down: pooled normalised RMS above this
#: (measured: ekf / isam2 6.1, ekf-rts / batch 8.9; inside 3σ down to 0-38 % per drive) [-]
NRMS_OVERCONFIDENT = 2.0
#: EKF vs isam2 filtered, EKF-RTS vs batch, same models: horizontal RMS within this [m] and pooled normalised RMS
#: within this fraction [-] (measured: horizontal RMS within 0.013 m, normalised RMS within 0.2 %)
ATOL_BACKENDS_M = 0.10
RTOL_NRMS_BACKENDS = 0.10


# --- the prior-variance track -----------------------------------------------------------------------------------

def test_constant_sigma_is_the_exact_discretisation_and_composes():
    Sig = np.diag([1.0, 2.0, 4.0])
    tr = GmVarianceTrack(TAU_S)
    np.testing.assert_allclose(tr.at_fix(Sig), Sig, atol=ATOL_M2)          # first fix: the marginal
    tr.take()
    for dt in (0.3, 2.0, 7.7):
        phi, Q = tr.relax(dt)
        np.testing.assert_allclose(Q, (1.0 - phi**2) * Sig, atol=ATOL_M2)
        np.testing.assert_allclose(tr.at_fix(Sig), 0.0, atol=ATOL_M2)       # no rise
        np.testing.assert_allclose(tr.M, Sig, atol=ATOL_M2)                 # stationary
    phi_tot = gm_phi(0.3 + 2.0 + 7.7, TAU_S)
    np.testing.assert_allclose(tr.take(), (1.0 - phi_tot**2) * Sig, atol=ATOL_M2)   # = one step over 10 s


def test_a_rise_takes_effect_at_once_and_a_drop_decays_with_half_tau():
    lo, hi = np.eye(3), 9.0 * np.eye(3)
    tr = GmVarianceTrack(TAU_S)
    tr.at_fix(lo)
    tr.relax(1.0)
    np.testing.assert_allclose(tr.at_fix(hi), hi - lo, atol=ATOL_M2)        # Q⁺ = Σ_k − M
    np.testing.assert_allclose(tr.M, hi, atol=ATOL_M2)
    tr.relax(1.0)
    np.testing.assert_allclose(tr.at_fix(lo), 0.0, atol=ATOL_M2)            # a drop adds nothing ...
    dt = 20.0
    tr.relax(dt)
    phi = gm_phi(dt, TAU_S)
    np.testing.assert_allclose(tr.M, lo + phi**2 * (hi - lo), atol=ATOL_M2)  # ... and decays with exp(−2Δt/τ)


def test_driving_covariances_are_psd_and_compose_to_the_prior_difference():
    """Random full Σ_k: every Q is PSD, M_k ⪰ Σ_k, and the accumulated Q between two takes is M_k − φ² M_j."""
    rng = np.random.default_rng(7)
    tr = GmVarianceTrack(TAU_S)
    M_j, t = None, 0.0
    for k in range(200):
        A = rng.standard_normal((3, 3)) * rng.uniform(0.1, 3.0)
        Sig = A @ A.T + 1e-3 * np.eye(3)
        dt = rng.uniform(0.1, 5.0)
        if tr.started:
            _, Q = tr.relax(dt)
            t += dt
            assert np.linalg.eigvalsh(Q).min() > -ATOL_M2
        Qp = tr.at_fix(Sig)
        assert np.linalg.eigvalsh(Qp).min() > -ATOL_M2
        assert np.linalg.eigvalsh(tr.M - Sig).min() > -1e-9
        if k % 10 == 0:
            Q_jk = tr.take()
            if M_j is not None:
                np.testing.assert_allclose(Q_jk, tr.M - gm_phi(t - t_j, TAU_S) ** 2 * M_j, atol=1e-9)
            M_j, t_j = tr.M.copy(), t
    np.testing.assert_allclose(psd_part(-np.eye(3)), 0.0, atol=ATOL_M2)


# --- config and measurement ---------------------------------------------------------------------------------------

def test_config_modes():
    assert GnssAidingConfig(correlated_error=True).correlated_error == "fixed"
    assert GnssAidingConfig(correlated_error=False).correlated_error == "off"
    assert GnssAidingConfig().correlated_error == "off"
    cfg = from_dict(Config, {"aiding": {"gnss": {"correlated_error": "reported", "correlated_fraction": 0.7}}})
    assert cfg.aiding.gnss.correlated_error == "reported" and cfg.aiding.gnss.correlated_fraction == 0.7
    assert from_dict(Config, {"aiding": {"gnss": {"correlated_error": True}}}).aiding.gnss.correlated_error == "fixed"
    with pytest.raises(ConfigError, match="correlated_error"):
        from_dict(Config, {"aiding": {"gnss": {"correlated_error": "sometimes"}}})
    for f in (0.0, 1.0):
        with pytest.raises(ConfigError, match="correlated_fraction"):
            GnssAidingConfig(correlated_fraction=f)


def test_white_and_gauss_markov_parts_add_up_to_the_reported_covariance():
    lat, lon = 35.0 * DEG, 137.0 * DEG
    cov_ned = np.array([[4.0, 0.5, 0.1], [0.5, 2.0, 0.2], [0.1, 0.2, 9.0]])
    m = GnssPosMeas(0.0, lat, lon, 10.0, np.sqrt(np.diag(cov_ned)), cov_ned_m2=cov_ned, gm_fraction=FRACTION)
    nav = NavPoint(m.pos_ecef, np.zeros(3), np.eye(3))
    white = m.linearize(nav, Calib(), ECEF).cov
    R = R_ecef_ned(lat, lon)
    np.testing.assert_allclose(white + m.gm_cov_w(ECEF), R @ cov_ned @ R.T, atol=ATOL_M2)
    np.testing.assert_allclose(m.gm_cov_w(ECEF), FRACTION * R @ cov_ned @ R.T, atol=ATOL_M2)
    assert np.allclose(replace(m, gm_fraction=0.0).gm_cov_w(ECEF), 0.0)


# --- simulated drives ---------------------------------------------------------------------------------------------

def _reported_sigma(t: np.ndarray) -> np.ndarray:
    """(n, 3) reported (total) sigma north, east, down [m]: SIGMA_OPEN_M, tripled inside CANYON_S."""
    dt = t - t[0]
    h = np.where((dt > CANYON_S[0]) & (dt < CANYON_S[1]), SIGMA_CANYON_M, SIGMA_OPEN_M)
    return np.stack([h, h, V_OVER_H * h], axis=1)


def _with_reported_errors(data, seed: int):
    """``data``'s error-free fixes plus a Gauss-Markov error drawn from the model's own process (NED,
    :class:`GmVarianceTrack` with Σ_k = f diag(σ_k²)) and a white error (1 − f) σ_k²; reported sigma = σ_k."""
    rng = np.random.default_rng(seed)
    g = data.gnss.copy()
    t = g[S.T].to_numpy(float)
    sig = _reported_sigma(t)
    tr, gm = GmVarianceTrack(TAU_S), np.zeros((len(t), 3))
    for k in range(len(t)):
        phi, Q = tr.relax(t[k] - t[k - 1]) if k else (0.0, np.zeros((3, 3)))
        Q = Q + tr.at_fix(np.diag(FRACTION * sig[k] ** 2))
        gm[k] = (phi * gm[k - 1] if k else 0.0) + rng.multivariate_normal(np.zeros(3), Q)
    err_ned = gm + rng.standard_normal(gm.shape) * np.sqrt(1.0 - FRACTION) * sig
    lat, lon = g[S.LAT].to_numpy() * DEG, g[S.LON].to_numpy() * DEG
    p = lla_to_ecef(lat, lon, g[S.H].to_numpy()) + np.einsum("nij,nj->ni", R_ecef_ned(lat, lon), err_ned)
    la, lo, h = ecef_to_lla(p)
    g[S.LAT], g[S.LON], g[S.H] = la / DEG, lo / DEG, h
    for i, c in enumerate(S.POS_SIGMA):
        g[c] = sig[:, i]
    return replace(data, gnss=g)


def _cfg(backend: str, mode: str) -> Config:
    """``mode``: a ``correlated_error`` mode, "off" with the estimator's own sigmas, or "consider" ("off" with the
    position sigmas' consider term, fgnav.backends.consider)."""
    cfg = Config(backend=backend, imu=TACTICAL)
    gc = replace(cfg.aiding.gnss, correlated_error="off" if mode == "consider" else mode,
                 consider_correlated=mode == "consider", correlated_fraction=FRACTION, correlated_tau_s=TAU_S,
                 smoother_correlated_error="same")        # "off" / "consider": the smoothers white as well
    cfg = replace(cfg, aiding=replace(cfg.aiding, gnss=gc))
    if backend == "isam2":
        cfg = replace(cfg, graph=replace(cfg.graph, smoothed_output=False))   # the causal (filtered) output
    return cfg


@pytest.fixture(scope="module")
def results():
    """(mode, backend) -> list per seed of (horizontal RMS [m], (n, 3) error / own σ north, east, down)."""
    out = {}
    for seed in SEEDS:
        drive = _with_reported_errors(simulate_drive(duration_s=DURATION_S, seed=seed, sigma_pos_h_m=0.0,
                                                     sigma_pos_v_m=0.0), seed=200 + seed)
        for mode in ("off", "consider", "reported"):
            for be in BACKENDS:
                sol = get_backend(be)(drive, _cfg(be, mode), False)
                e = truth_errors(sol.traj, drive.truth)
                e = e.loc[sol.traj[S.T].to_numpy() >= sol.alignment_time_s + SCORE_AFTER_ALIGN_S]
                z = np.stack([e[a] / e["sigma_" + a] for a in ("pos_n", "pos_e", "pos_d")], axis=1)
                out.setdefault((mode, be), []).append((float(np.sqrt(np.mean(e.pos_n**2 + e.pos_e**2))), z))
    return out


def _pooled_nrms(runs) -> float:
    return float(np.sqrt(np.mean(np.concatenate([z for _, z in runs]) ** 2)))


@pytest.mark.parametrize("backend", BACKENDS)
def test_reported_mode_is_consistent(results, backend):
    runs = results["reported", backend]
    inside = np.array([np.mean(np.abs(z) <= 3.0, axis=0) for _, z in runs])      # (seeds, 3)
    assert inside.min() >= MIN_INSIDE_3SIGMA, inside
    assert NRMS_BAND[0] < _pooled_nrms(runs) < NRMS_BAND[1], _pooled_nrms(runs)


@pytest.mark.parametrize("backend", BACKENDS)
def test_consider_term_covers_the_correlated_error_of_the_white_model(results, backend):
    """The white-noise model's estimate with the consider term in its position sigmas: inside 3σ as the
    reported mode, and not over-confident (a consider bound may be conservative, not below the band)."""
    runs = results["consider", backend]
    inside = np.array([np.mean(np.abs(z) <= 3.0, axis=0) for _, z in runs])      # (seeds, 3)
    assert inside.min() >= MIN_INSIDE_3SIGMA, inside
    assert _pooled_nrms(runs) < NRMS_BAND[1], _pooled_nrms(runs)
    print(backend, _pooled_nrms(runs), inside.min())


@pytest.mark.parametrize("backend", BACKENDS)
def test_white_noise_model_is_over_confident_on_the_same_data(results, backend):
    assert _pooled_nrms(results["off", backend]) > NRMS_OVERCONFIDENT, _pooled_nrms(results["off", backend])


@pytest.mark.parametrize("pair", (("ekf", "isam2"), ("ekf-rts", "batch")))
def test_ekf_and_graph_agree_in_reported_mode(results, pair):
    a, b = (results["reported", be] for be in pair)
    d = np.abs(np.array([r for r, _ in a]) - np.array([r for r, _ in b]))
    assert np.all(d < ATOL_BACKENDS_M), d
    np.testing.assert_allclose(_pooled_nrms(a), _pooled_nrms(b), rtol=RTOL_NRMS_BACKENDS)


def test_ekf_error_block_starts_at_the_first_fix_and_rises_with_the_reported_sigma():
    """The EKF's Gauss-Markov block: Σ_1 = f R_1 at the first fix (no cross-covariance, no smoothing back through
    it), then + [Σ_k − M]₊ at a fix whose reported sigma rose, before the update."""
    from fgnav.backends.ekf.filter import _Filter
    from test_graph_sim import truth_initial_state
    data = simulate_drive(duration_s=30.0, seed=1)
    f = _Filter(data, _cfg("ekf", "reported"), truth_initial_state(data, 1000.0), rts=True)
    sl = f.layout.gnss_err
    lat, lon = 35.0 * DEG, 137.0 * DEG
    R = R_ecef_ned(lat, lon)

    def fix(sig_h):
        return GnssPosMeas(1.0, lat, lon, 10.0, np.array([sig_h, sig_h, V_OVER_H * sig_h]), gm_fraction=FRACTION)

    f.P[sl, 0:3] = f.P[0:3, sl] = 0.1 * np.eye(3)            # placeholder cross-terms: dropped at the start
    Phi = f.gnss_err_at_fix([fix(SIGMA_OPEN_M)], None)
    Sig1 = FRACTION * (R * (SIGMA_OPEN_M * np.array([1.0, 1.0, V_OVER_H])) ** 2) @ R.T
    np.testing.assert_allclose(f.P[sl, sl], Sig1, atol=ATOL_M2)
    np.testing.assert_allclose(f.P[sl, 0:3], 0.0, atol=ATOL_M2)
    np.testing.assert_allclose(Phi[sl, sl], 0.0, atol=ATOL_M2)
    f.propagate_gnss_err(1.0, np.eye(f.layout.n))
    before = f.P[sl, sl].copy()
    f.gnss_err_at_fix([fix(SIGMA_CANYON_M)], None)
    Sig2 = (SIGMA_CANYON_M / SIGMA_OPEN_M) ** 2 * Sig1
    np.testing.assert_allclose(f.gm_track.M, Sig2, atol=1e-9)                      # a rise: M = Σ_k at once
    np.testing.assert_allclose(f.P[sl, sl] - before, Sig2 - Sig1, atol=1e-9)        # Q⁺ = Σ_k − M (M was Σ_1)
