"""The consider term in the position sigmas (:mod:`fgnav.backends.consider`,
:func:`fgnav.models.gnss_error.consider_gm_var`): its equation against a simulated low-pass of a Gauss-Markov
error, the white-noise estimate from fix residuals, and a run whose fixes carry a slowly varying error."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends.consider import (MAD_VAR_REL_SE, MIN_PAIRS, WHITE_SE_MARGIN, WINDOW_PAIRS, step_residuals,
                                     white_var_trailing)
from fgnav.config import config_from_dict
from fgnav.datasets import load_dataset
from fgnav.evaluation import solution_errors
from fgnav.models.gnss_error import consider_gm_var, gm_var_bound
from fgnav.pipeline import run

#: relative tolerance of a Monte-Carlo variance from ≈ 4 000 independent samples (σ of a variance estimate:
#: √(2/n) ≈ 2 %; 4 standard errors, plus the discretisation of the continuous formula)
MC_VAR_RTOL = 0.12
#: the white sigma recovered from fix residuals: within this share of the simulated one (the MAD's sampling
#: error over 3 000 differences ≈ 2 %, and 4 % of the differences hit by an outlier raise it ≈ 5 %)
WHITE_SIGMA_RTOL = 0.15
#: share of converged epochs inside 3σ per axis that the campaign asks for (issue 13)
INSIDE_3SIGMA_SHARE = 0.95


def test_consider_term_is_the_gauss_markov_variance_an_exponential_average_leaves():
    """An exponential average of memory T of white fixes (variance r², Δt apart) reports s² = r² Δt / (2T); the
    same average of a Gauss-Markov error g (τ) keeps g² τ / (τ + T): simulated, for T below, at and above τ."""
    rng = np.random.default_rng(7)
    dt, tau, g2, r2 = 1.0, 60.0, 4.0, 1.0
    n = 400_000
    phi = np.exp(-dt / tau)
    w = rng.normal(0.0, np.sqrt(g2 * (1 - phi**2)), n)
    g = np.empty(n)
    g[0] = rng.normal(0.0, np.sqrt(g2))
    for k in range(1, n):
        g[k] = phi * g[k - 1] + w[k]
    white = rng.normal(0.0, np.sqrt(r2), n)
    for T in (15.0, 60.0, 240.0):
        a = 1.0 - np.exp(-dt / T)              # y_k = y_{k-1} + a (x_k - y_{k-1}): memory T
        yg = np.empty(n)
        yw = np.empty(n)
        yg[0] = yw[0] = 0.0
        for k in range(1, n):
            yg[k] = yg[k - 1] + a * (g[k] - yg[k - 1])
            yw[k] = yw[k - 1] + a * (white[k] - yw[k - 1])
        keep = slice(int(20 * T), None, int(4 * max(T, tau)))      # past the start, ~independent samples
        s2 = float(np.var(yw[int(20 * T):]))
        assert s2 == pytest.approx(r2 * dt / (2 * T), rel=MC_VAR_RTOL)   # s² = r² Δt / (2T): the memory from N
        got = float(np.mean(yg[keep] ** 2))
        want = float(consider_gm_var(np.array([s2]), np.array([r2]), np.array([g2]), dt, tau)[0])
        assert got == pytest.approx(want, rel=2 * MC_VAR_RTOL), T


def test_consider_term_limits_and_bound():
    """No averaging (s ≫ r): the whole g²; long averaging: 2 g² τ s² / (r² Δt); the bound f/(1−f) w² caps g²."""
    g2 = np.array([1.0, 1.0, 4.0])
    big = consider_gm_var(np.full(3, 1e6), np.ones(3), g2, 1.0, 60.0)
    np.testing.assert_allclose(big, g2, rtol=1e-4)
    s2 = np.full(3, 1e-6)
    small = consider_gm_var(s2, np.ones(3), g2, 1.0, 60.0)
    np.testing.assert_allclose(small, 2 * g2 * 60.0 * s2, rtol=1e-2)
    r2 = np.array([[4.0, 4.0, 9.0]])
    np.testing.assert_allclose(gm_var_bound(r2, None, 0.8), 0.8 * r2)
    # f r², r² − w² (fixes as white as reported: nothing), f/(1 − f) w² (sigmas far above the white part seen)
    np.testing.assert_allclose(gm_var_bound(r2, np.array([1.0, 4.0, 0.25]), 0.8), [[3.0, 0.0, 1.0]])
    np.testing.assert_allclose(gm_var_bound(r2, np.array([0.1, np.nan, 5.0]), 0.8), [[0.4, 3.2, 4.0]])


def _steps(t, e, dt):
    """Differences of consecutive values, NaN first and across a gap (the shape step_residuals gives)."""
    d = np.full(e.shape, np.nan)
    d[1:] = np.diff(e, axis=0)
    d[1:][np.diff(t) > 1.5 * dt] = np.nan
    return d


def test_white_variance_from_residuals_ignores_the_slow_error_and_outliers():
    rng = np.random.default_rng(3)
    n, dt, tau, sw, sg = 3000, 1.0, 60.0, 0.4, 1.5
    phi = np.exp(-dt / tau)
    slow = np.zeros((n, 3))
    for k in range(1, n):
        slow[k] = phi * slow[k - 1] + rng.normal(0.0, sg * np.sqrt(1 - phi**2), 3)
    e = slow + rng.normal(0.0, sw, (n, 3))
    e[rng.choice(n, n // 50, replace=False)] += 30.0          # 2 % outliers
    t = np.arange(n) * dt
    t[1500:] += 100.0                                           # an outage: no difference across it
    d = _steps(t, e, dt)
    w2 = white_var_trailing(d)
    assert np.isnan(w2[:MIN_PAIRS]).all() and np.isfinite(w2[MIN_PAIRS + 1:]).all()
    w = np.sqrt(np.median(w2[WINDOW_PAIRS:], axis=0))
    # the slow error's own change over one interval adds g² (1 − φ), and the estimate is taken WHITE_SE_MARGIN
    # standard errors high (white_var_trailing's docstring)
    margin = 1.0 + WHITE_SE_MARGIN * MAD_VAR_REL_SE / np.sqrt(WINDOW_PAIRS)
    np.testing.assert_allclose(w, np.sqrt((sw**2 + sg**2 * (1 - phi)) * margin), rtol=WHITE_SIGMA_RTOL)
    assert (np.sqrt(w2[WINDOW_PAIRS:]) < 0.5 * sg).all()      # far below the slow error, in every window
    # trailing: the estimate at a fix uses no later residual
    e2 = e.copy()
    e2[2000:] += rng.normal(0.0, 5.0, (n - 2000, 3))
    np.testing.assert_array_equal(white_var_trailing(_steps(t, e2, dt))[:2000], w2[:2000])


def _sim_cfg(consider: bool):
    return config_from_dict({
        "backend": "ekf", "profile": {"platform": "car"},
        "dataset": {"name": "sim-car", "kind": "sim",
                    "options": {"seed": 41, "duration_s": 400.0, "imu_grade": "hg4930", "gnss_model": "spp"}},
        "imu": {"grade": "industrial"}, "aiding": {"gnss": {"consider_correlated": consider}}})


def test_sigmas_cover_the_fixes_slow_error_and_the_estimate_is_unchanged():
    """The simulated SPP receiver's error is mostly a 120-s Gauss-Markov process: the white-model EKF's own
    sigmas leave most converged epochs outside 3σ on some axis; with the consider term every axis is inside at
    the campaign's share, the positions are identical and the run records the term."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = load_dataset(_sim_cfg(True).dataset)
        res = {c: run(_sim_cfg(c), None, progress=False, figures=False, data=data) for c in (False, True)}
    shares = {}
    for c, r in res.items():
        sec = r.metrics["sections"]["converged"]
        err = solution_errors(r.solution, r.dataset, r.config.evaluation)
        t = err[S.T].to_numpy(float)
        sel = (t >= sec["t_start_s"]) & (t <= sec["t_end_s"])
        shares[c] = [float(np.mean(np.abs(err[a].to_numpy(float)[sel]) <= 3 * err[f"sigma_{a}"].to_numpy(float)[sel]))
                     for a in ("north_m", "east_m", "up_m")]
    assert min(shares[False]) < INSIDE_3SIGMA_SHARE      # the estimator's own sigmas: over-confident
    assert min(shares[True]) >= INSIDE_3SIGMA_SHARE, shares
    a, b = res[False].solution.traj, res[True].solution.traj
    np.testing.assert_array_equal(a[[S.LAT, S.LON, S.H]].to_numpy(), b[[S.LAT, S.LON, S.H]].to_numpy())
    assert (b[S.POS_SIGMA].to_numpy() >= a[S.POS_SIGMA].to_numpy()).all()
    info = res[True].solution.run_info.consider_sigma
    assert info is not None and info.fraction == 0.8 and info.white_sigma_ned_m is not None
    assert res[False].solution.run_info.consider_sigma is None


def test_estimated_correlated_error_gets_no_consider_term():
    cfg = _sim_cfg(True)
    cfg = replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, correlated_error="fixed")))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = run(cfg, None, progress=False, figures=False)
    assert r.solution.run_info.consider_sigma is None


def test_velocity_integral_in_chunks_equals_the_whole_trapezoid(monkeypatch):
    """The solution's displacement between fixes, integrated CHUNK_ROWS rows at a time: the same as one
    trapezoid sum over the whole track (a 200 Hz velocity, fixes at 1 Hz and between rows)."""
    from fgnav.backends import consider

    t = np.arange(0.0, 60.0, 0.005)
    y = np.sin(0.3 * t) * 12.0 + 0.01 * t**2
    t_at = np.concatenate([np.arange(0.0, 59.0, 1.0), [12.3456, 59.99]])
    whole = np.interp(t_at, t, np.concatenate([[0.0], np.cumsum(0.5 * (y[1:] + y[:-1]) * np.diff(t))]))
    monkeypatch.setattr(consider, "CHUNK_ROWS", 777)
    np.testing.assert_allclose(consider._integral_at(t, y, t_at), whole, rtol=0, atol=1e-9)
    exact = 40.0 * (1.0 - np.cos(0.3 * t_at)) + 0.01 * t_at**3 / 3.0        # ∫ y dt: the trapezoids converge
    np.testing.assert_allclose(consider._integral_at(t, y, t_at), exact, rtol=0, atol=1e-4)
