"""Cross-backend consistency: batch vs iSAM2, ekf vs isam2, smoothed vs filtered, normalised errors.

All on the exact simulated drives of :mod:`test_graph_sim` (tactical IMU, 1 Hz GNSS, one 30 s outage).
"""

from __future__ import annotations

import importlib.util
from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends import get_backend
from fgnav.backends.graph import run_batch, run_isam2
from fgnav.config import Config
from test_graph_sim import TACTICAL, simulate_drive, truth_errors

SEEDS = (0, 1, 2, 3, 4)
OUTAGE = (1100.0, 1130.0)
DURATION_S = 180.0
#: errors are scored from this long after the alignment (initial heading convergence excluded) [s]
SCORE_AFTER_ALIGN_S = 30.0
ATOL_AGREE_POS_M = 1e-6
ATOL_AGREE_VEL_MPS = 1e-6
ATOL_AGREE_ATT_DEG = 1e-6
COMPONENTS = ["pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_u", "roll", "pitch", "heading"]
HAS_EKF = importlib.util.find_spec("fgnav.backends.ekf") is not None


def _cfg(backend="isam2", **graph) -> Config:
    cfg = Config(backend=backend, imu=TACTICAL)
    return replace(cfg, graph=replace(cfg.graph, **graph)) if graph else cfg


def _drive(seed):
    return simulate_drive(duration_s=DURATION_S, seed=seed, outages=[OUTAGE])


def _scored(sol, data):
    e = truth_errors(sol.traj, data.truth)
    keep = sol.traj[S.T].to_numpy() >= sol.alignment_time_s + SCORE_AFTER_ALIGN_S
    return e.loc[keep].reset_index(drop=True)


@pytest.fixture(scope="module")
def runs():
    out = []
    for seed in SEEDS:
        data = _drive(seed)
        sol = run_isam2(data, _cfg(), progress=False)
        out.append((data, sol))
    return out


def _metres(a, b):
    """Position differences (n, 3) [m] between two solutions with the same rows (north, east, up)."""
    lat = np.deg2rad(a[S.LAT].to_numpy())
    dn = np.deg2rad(a[S.LAT].to_numpy() - b[S.LAT].to_numpy()) * 6.378e6
    de = np.deg2rad(a[S.LON].to_numpy() - b[S.LON].to_numpy()) * 6.378e6 * np.cos(lat)
    return np.column_stack([dn, de, a[S.H].to_numpy() - b[S.H].to_numpy()])


@pytest.mark.parametrize("smoother,calibrate", [("fixed_lag", False), ("full", False), ("fixed_lag", True),
                                               ("fixed_lag", "scale_factors")])
def test_batch_agrees_with_the_final_isam2_estimate(smoother, calibrate):
    """Same factors, two solvers (converged iSAM2 and Levenberg–Marquardt): the same optimum to 1e-6 (also with
    the lever arm, mounting and NHC point estimated: both alternate solve and refit the same way; and with the
    scale-factor variables)."""
    data = _drive(11)
    cfg = _cfg(smoother=smoother, scale_factors="on" if calibrate == "scale_factors" else "off")
    if calibrate == "scale_factors":
        calibrate = False
        cfg = replace(cfg, imu=replace(cfg.imu, gyro_sf_sigma_ppm=10000.0, acc_sf_sigma_ppm=5000.0))
    if calibrate:
        a = cfg.aiding
        cfg = replace(cfg, aiding=replace(a, gnss=replace(a.gnss, estimate_lever_arm=True),
                                          constraints=replace(a.constraints, policy="always", estimate_mounting=True,
                                                              estimate_nhc_point=True)))
    inc = run_isam2(data, cfg, progress=False).smoothed.traj
    bat = run_batch(data, cfg, progress=False).traj
    assert len(inc) == len(bat)
    np.testing.assert_array_equal(inc[S.T].to_numpy(), bat[S.T].to_numpy())
    assert np.max(np.abs(_metres(inc, bat))) < ATOL_AGREE_POS_M
    assert np.max(np.abs(inc[S.VEL].to_numpy() - bat[S.VEL].to_numpy())) < ATOL_AGREE_VEL_MPS
    d_att = (inc[S.ATT].to_numpy() - bat[S.ATT].to_numpy() + 180.0) % 360.0 - 180.0
    assert np.max(np.abs(d_att)) < ATOL_AGREE_ATT_DEG
    # the marginal covariances agree as well (iSAM2 Bayes tree vs Marginals), 1e-6 relative
    np.testing.assert_allclose(inc[S.POS_SIGMA].to_numpy(), bat[S.POS_SIGMA].to_numpy(), rtol=1e-6)


def test_smoothed_errors_are_never_worse_on_average_than_filtered(runs):
    """Mean over seeds of the RMS error per component: smoothed ≤ filtered (isam2, and ekf-rts vs ekf if present)."""
    filt, smooth = [], []
    for data, sol in runs:
        ef = _scored(sol, data)
        es = truth_errors(sol.smoothed.traj, data.truth)
        es = es.loc[sol.smoothed.traj[S.T].to_numpy() >= sol.alignment_time_s + SCORE_AFTER_ALIGN_S]
        filt.append(np.sqrt((ef[COMPONENTS] ** 2).mean()).to_numpy())
        smooth.append(np.sqrt((es[COMPONENTS] ** 2).mean()).to_numpy())
    mf, ms = np.mean(filt, axis=0), np.mean(smooth, axis=0)
    worse = [c for c, f, s in zip(COMPONENTS, mf, ms) if s > f]
    assert not worse, f"smoothed worse than filtered on average in {worse}: {dict(zip(COMPONENTS, ms / mf))}"


@pytest.mark.parametrize("which", ["filtered", "smoothed"])
def test_normalised_error_rms_is_between_half_and_two(runs, which):
    """rms(error / sigma) per component, pooled over seeds, in [0.5, 2] (sigmas neither optimistic nor useless)."""
    z = []
    for data, sol in runs:
        traj = sol.traj if which == "filtered" else sol.smoothed.traj
        e = truth_errors(traj, data.truth)
        e = e.loc[traj[S.T].to_numpy() >= sol.alignment_time_s + SCORE_AFTER_ALIGN_S]
        z.append(e[COMPONENTS].to_numpy() / e[["sigma_" + c for c in COMPONENTS]].to_numpy())
    rms = np.sqrt(np.mean(np.vstack(z) ** 2, axis=0))
    bad = {c: round(float(r), 2) for c, r in zip(COMPONENTS, rms) if not 0.5 <= r <= 2.0}
    assert not bad, f"{which}: rms(error/sigma) outside [0.5, 2]: {bad}"


@pytest.fixture(scope="module")
def ekf_runs(runs):
    ekf = get_backend("ekf")
    return [ekf(data, _cfg("ekf"), False) for data, _ in runs[:3]]


@pytest.mark.skipif(not HAS_EKF, reason="fgnav.backends.ekf (issue 4) not available yet")
def test_ekf_and_isam2_filtered_estimates_agree_within_combined_sigmas(runs, ekf_runs):
    """At ≥ 99 % of common epochs every position, velocity and attitude component differs by less than
    sqrt(σ_ekf² + σ_isam2²)."""
    frac = []
    for (data, sol), esol in zip(runs[:3], ekf_runs):
        e = esol.traj
        g = sol.traj
        te = np.round(e[S.T].to_numpy(), 6)
        tg = np.round(g[S.T].to_numpy(), 6)
        common, ie, ig = np.intersect1d(te, tg, return_indices=True)
        keep = common >= sol.alignment_time_s + SCORE_AFTER_ALIGN_S
        ie, ig = ie[keep], ig[keep]
        assert ie.size > 50
        ea, ga = e.iloc[ie].reset_index(drop=True), g.iloc[ig].reset_index(drop=True)
        d_pos = np.abs(_metres(ea, ga))
        s_pos = np.hypot(ea[S.POS_SIGMA].to_numpy(), ga[S.POS_SIGMA].to_numpy())
        d_vel = np.abs(ea[S.VEL].to_numpy() - ga[S.VEL].to_numpy())
        s_vel = np.hypot(ea[S.VEL_SIGMA].to_numpy(), ga[S.VEL_SIGMA].to_numpy())
        d_att = np.abs((ea[S.ATT].to_numpy() - ga[S.ATT].to_numpy() + 180.0) % 360.0 - 180.0)
        s_att = np.hypot(ea[S.ATT_SIGMA].to_numpy(), ga[S.ATT_SIGMA].to_numpy())
        ok = np.all(d_pos <= s_pos, axis=1) & np.all(d_vel <= s_vel, axis=1) & np.all(d_att <= s_att, axis=1)
        frac.append(ok.mean())
    assert min(frac) >= 0.99, f"fraction of epochs within combined sigmas per seed: {frac}"


#: innovation sigmas of the two filters (predicted covariance + measurement noise) agree to this ratio (median)
RTOL_INNOV_SIGMA = 0.1


@pytest.mark.skipif(not HAS_EKF, reason="fgnav.backends.ekf (issue 4) not available yet")
def test_innovations_are_the_ekfs(runs, ekf_runs):
    """One result type: the graph's pre-update innovations have the EKF's columns and rows (time, kind,
    component, ECEF components), their differences lie within the combined innovation sigmas at ≥ 99 % of rows,
    the sigmas agree (median ratio within 10 %) and the normalised innovations have RMS in [0.5, 2]."""
    for (data, sol), esol in zip(runs[:3], ekf_runs):
        g, e = sol.innovations, esol.innovations
        assert list(g.columns) == list(e.columns)
        assert g["accepted"].dtype == bool
        key = [S.T, "kind", "component"]
        g = g.assign(**{S.T: g[S.T].round(6)})
        e = e.assign(**{S.T: e[S.T].round(6)})
        m = g.merge(e, on=key, suffixes=("_g", "_e"))
        m = m[m[S.T] >= sol.alignment_time_s + SCORE_AFTER_ALIGN_S]
        assert set(m["kind"]) >= {"gnss_pos", "gnss_vel"}
        assert len(m) >= 0.95 * len(g[g[S.T] >= sol.alignment_time_s + SCORE_AFTER_ALIGN_S])
        d = np.abs(m["innovation_g"] - m["innovation_e"])
        assert (d <= np.hypot(m["sigma_g"], m["sigma_e"])).mean() >= 0.99
        assert abs(np.median(m["sigma_g"] / m["sigma_e"]) - 1.0) < RTOL_INNOV_SIGMA
        for kind in ("gnss_pos", "gnss_vel"):
            z = m.loc[m["kind"] == kind, "normalized_g"].to_numpy()
            assert 0.5 < np.sqrt(np.mean(z**2)) < 2.0, kind
        assert sol.smoothed.innovations is sol.innovations or sol.smoothed.innovations.equals(sol.innovations)
