"""The smoothers' second pass (:mod:`fgnav.backends.second_pass`): when it runs, which fixes it leaves out, the
noise it uses, and that it repairs a smoother whose first pass learnt the IMU noise too late."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.backends.second_pass import fixes_off_smoothed, second_pass_config, second_pass_reasons
from fgnav.config import config_from_dict
from fgnav.datasets import load_dataset
from fgnav.evaluation.errors import POS_ERR, compute_errors
from fgnav.frames import ecef_to_lla, lla_to_ecef, R_ecef_ned
from fgnav.types import Solution

#: an 8-sigma fix outlier; every other fix left out must be one of the simulated receiver's own outliers, i.e.
#: off the truth by more than this many (fix and smoothed) sigmas on some axis (the χ²(3, 0.9999) gate is 4.8 σ
#: for a single-axis error; random good fixes beyond it have p = 1e-4)
OUTLIER_SIGMAS = 8.0
OWN_OUTLIER_MIN_SIGMAS = 3.0


def _sim_cfg(backend: str = "ekf-rts", **policy):
    return config_from_dict({
        "backend": backend, "profile": {"platform": "car"},
        "dataset": {"name": "sim-car", "kind": "sim",
                    "options": {"seed": 31, "duration_s": 240.0, "imu_grade": "hg4930", "gnss_model": "spp"}},
        "imu": {"grade": "industrial"}, "aiding": {"policy": policy}})


def _truth_solution(data) -> Solution:
    """The truth as a 'smoothed' solution with 0.1 m position sigmas."""
    tr = data.truth.copy()
    for c in S.POS_SIGMA:
        tr[c] = 0.1
    return Solution("ekf-rts", tr)


def _shift_north(row: pd.Series, d_m: float) -> pd.Series:
    p = lla_to_ecef(np.radians(row[S.LAT]), np.radians(row[S.LON]), row[S.H])
    p = np.asarray(p, float) + R_ecef_ned(np.radians(row[S.LAT]), np.radians(row[S.LON])) @ np.array([d_m, 0, 0])
    lat, lon, h = ecef_to_lla(p)
    out = row.copy()
    out[S.LAT], out[S.LON], out[S.H] = np.degrees(lat), np.degrees(lon), float(h)
    return out


def test_an_outlier_fix_is_left_out_and_the_good_ones_kept():
    cfg = _sim_cfg()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = load_dataset(cfg.dataset)
    k = len(data.gnss) // 2
    g = data.gnss.copy()
    sig = float(np.hypot(g[S.POS_SIGMA[0]].iloc[k], 0.1))
    g.iloc[k] = _shift_north(g.iloc[k], OUTLIER_SIGMAS * sig)
    bad = fixes_off_smoothed(replace(data, gnss=g), cfg, _truth_solution(data))
    assert bad[k]
    fixes = data.gnss.assign(**{c: np.nan for c in S.SOLUTION_COLUMNS if c not in data.gnss.columns})
    err = compute_errors(fixes[S.SOLUTION_COLUMNS], data.truth, point="antenna",
                         antenna_lever_arm_b_m=data.lever_arm_b_m)
    rows = np.searchsorted(data.gnss[S.T].to_numpy(float), err[S.T].to_numpy(float))
    z = np.abs(err[POS_ERR].to_numpy(float)) / np.hypot(data.gnss[S.POS_SIGMA].to_numpy(float)[rows], 0.1)
    own = np.zeros(len(g), bool)
    own[rows] = np.nanmax(z, axis=1) > OWN_OUTLIER_MIN_SIGMAS
    others = np.flatnonzero(bad & (np.arange(len(g)) != k))
    assert own[others].all(), (others, own.sum())


def test_no_gate_no_screening():
    cfg = _sim_cfg(gate_probability=0.0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = load_dataset(cfg.dataset)
    assert not fixes_off_smoothed(data, cfg, _truth_solution(data)).any()


def test_the_second_pass_config_carries_the_learnt_noise_and_no_gate():
    cfg = _sim_cfg()
    c2 = second_pass_config(cfg, 400.0)
    assert c2.imu.noise_inflation == pytest.approx(20.0 * cfg.imu.noise_inflation)
    assert c2.imu.gyro_bias_sigma_deg_per_h == pytest.approx(20.0 * cfg.imu.gyro_bias_sigma_deg_per_h)
    assert c2.imu.acc_bias_sigma_mg == pytest.approx(20.0 * cfg.imu.acc_bias_sigma_mg)
    assert c2.imu.gyro_turn_on_sigma_deg_per_h == cfg.imu.gyro_turn_on_sigma_deg_per_h   # initial uncertainty kept
    assert c2.aiding.policy.gate_probability == 0.0
    assert second_pass_config(cfg, 0.5).imu.noise_inflation == cfg.imu.noise_inflation   # never below stated


def test_reasons():
    quiet = Solution("ekf-rts", pd.DataFrame(columns=S.SOLUTION_COLUMNS), info={"imu_noise_scale": {"max": 1.0}})
    assert second_pass_reasons(quiet) == []
    noisy = Solution("ekf-rts", pd.DataFrame(columns=S.SOLUTION_COLUMNS), info={"imu_noise_scale": {"max": 40.0}})
    assert second_pass_reasons(noisy) and "40" in second_pass_reasons(noisy)[0]
    cut = Solution("ekf-rts", pd.DataFrame(columns=S.SOLUTION_COLUMNS),
                   info={"imu_noise_scale": {"max": 40.0}, "reinitialisations": 1})
    assert second_pass_reasons(cut) == []       # a re-initialised first pass keeps its cut and invalid rows


#: a phone IMU (the simulator's MOTOX) declared with the consumer grade on a 300-s car drive with single-point fixes
#: (seed 21, as tests/test_noise_scale.py): the first pass learns a 10x noise late, no re-initialisation; the second
#: pass must beat the one-pass smoother by this factor (converged horizontal RMS; measured 6.65 m -> 1.52 m). (The
#: same IMU declared industrial re-initialises twice: its first pass is final.)
SECOND_PASS_GAIN_MIN = 2.0


def _wrong_grade_rts(second_pass: bool):
    from fgnav.pipeline import run

    cfg = config_from_dict({
        "backend": "ekf-rts", "profile": {"platform": "car"},
        "dataset": {"name": "sim-phone", "kind": "sim",
                    "options": {"seed": 21, "duration_s": 300.0, "imu_grade": "motox", "gnss_model": "spp"}},
        "imu": {"grade": "consumer"}, "aiding": {"policy": {"smoother_second_pass": second_pass}}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run(cfg, None, progress=False, figures=False)


def test_the_second_pass_repairs_a_smoother_that_learnt_its_imu_noise_late():
    on, off = _wrong_grade_rts(True), _wrong_grade_rts(False)
    rms = {k: r.metrics["errors"]["converged"]["horizontal_m"]["rms"] for k, r in (("on", on), ("off", off))}
    sp = on.solution.info["second_pass"]
    assert "second_pass" not in off.solution.info
    # the likelihood search moved the scale above the first pass's largest adaptive one, and it peaked there
    first_max = sp["first_pass_imu_noise_scale"]["max"]
    assert sp["imu_noise_scale"] >= first_max
    lik = dict((s, l) for s, l in sp["likelihood_scales"])
    assert lik[sp["imu_noise_scale"]] == max(lik.values())
    assert rms["on"] * SECOND_PASS_GAIN_MIN <= rms["off"], (rms, sp["imu_noise_scale"], first_max)
    # the typed record in metrics.json
    rec = on.metrics["run"]["second_pass"]
    assert rec["imu_noise_scale"] == sp["imu_noise_scale"] and rec["solves"] >= 1 and rec["reasons"]
    assert off.metrics["run"]["second_pass"] is None


def test_isam2_second_solve_changes_only_its_end_of_run_smoothing():
    """isam2 is causal: its filtered rows are the first pass's whatever the second solve does; the end-of-run
    smoothing (``smoothed``) is the second solve's, as batch's (rtklib-car: one GNSS re-admission triggers it)."""
    from fgnav.backends import get_backend
    from fgnav.pipeline import get_config
    from fgnav.preprocess.apply import prepare

    cfg = get_config("rtklib-car", "isam2")
    off_cfg = replace(cfg, aiding=replace(cfg.aiding, policy=replace(cfg.aiding.policy, smoother_second_pass=False)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data, _ = prepare(load_dataset(cfg.dataset), cfg)
        on, off = get_backend("isam2")(data, cfg, False), get_backend("isam2")(data, off_cfg, False)
    pd.testing.assert_frame_equal(on.traj, off.traj)
    assert "second_pass" in on.smoothed.info and "second_pass" not in off.smoothed.info
    moved_deg = np.abs(on.smoothed.traj[S.LAT].to_numpy(float) - off.smoothed.traj[S.LAT].to_numpy(float)).max()
    assert moved_deg > 1e-7                                # the second solve moved the smoothing (> 1 cm)


def test_a_failed_end_of_run_smoothing_keeps_the_isam2_filter_output(monkeypatch):
    """A final iSAM2 smoothing that GTSAM cannot solve ("indeterminate near x182", as on the campaign's phone seed
    3006 and a consumer-grade simulated drive) leaves the causal rows — the isam2 backend's product — with a
    warning, instead of failing the run."""
    from fgnav.backends import get_backend
    from fgnav.backends.graph import estimator as graph_estimator
    from fgnav.backends.graph.state import GraphSolverError

    def fail(*_a, **_k):
        raise GraphSolverError("final iSAM2 smoothing: the linear system is indeterminate near x182")

    monkeypatch.setattr(graph_estimator, "_smooth", fail)
    cfg = _sim_cfg("isam2")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        data = load_dataset(cfg.dataset)
        sol = get_backend("isam2")(data, cfg, False)
    assert sol.smoothed is None and "indeterminate" in sol.info["smoothing_failed"]
    assert any("without its end-of-run smoothing" in str(w.message) for w in caught)
    assert len(sol.traj) > 100 and np.isfinite(sol.traj[S.LAT].to_numpy(float)).all()
