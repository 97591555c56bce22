"""Tuning without truth (issue 16): the innovation likelihood of :func:`fgnav.campaigns.tune.innovation_nll`,
the outage windows of the tuning drives, and the likelihood's minimum at the simulator's IMU white noise on the
phone-class tuning drive of :mod:`fgnav.campaigns.tune_drive` and a small seeded tune on it (a short drive, seed 5:
neither the seed the drives were designed on, 1, nor the benchmark's, 2 and 3)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest
from scipy.stats import norm

from fgnav.campaigns.engine import EngineOptions


def _table(nu, sigma) -> pd.DataFrame:
    n = len(nu)
    return pd.DataFrame({"t_s": np.arange(n, dtype=float), "kind": "gnss_pos", "component": np.arange(n) % 3,
                         "innovation": nu, "sigma": sigma, "normalized": np.asarray(nu) / np.asarray(sigma),
                         "accepted": [True] * n, "nis": 1.0})


def test_innovation_nll_is_the_mean_negative_gaussian_log_density():
    from fgnav.campaigns.tune import innovation_nll

    nu, sigma = np.array([0.1, -0.5, 2.0, 0.3]), np.array([0.2, 1.0, 1.5, np.nan])
    nll, n = innovation_nll(_table(nu, sigma))
    assert n == 3  # the row without a finite sigma is left out
    assert nll == pytest.approx(-np.mean(norm.logpdf(nu[:3], scale=sigma[:3])), rel=1e-12)
    assert innovation_nll(_table([], [])) == (None, 0)
    assert innovation_nll(None) == (None, 0)


def test_innovation_nll_expected_minimum_is_at_the_true_sigma():
    from fgnav.campaigns.tune import innovation_nll

    nu = np.random.default_rng(0).standard_normal(20000) * 0.7
    scales = np.exp(np.linspace(-1.0, 1.0, 41))
    values = [innovation_nll(_table(nu, np.full(nu.size, 0.7 * k)))[0] for k in scales]
    best = scales[int(np.argmin(values))]
    assert abs(math.log(best)) <= 0.05  # within one grid step of the sample's scale (20000 draws: ±0.5 %)


def test_outage_windows_cycle_lengths_with_gaps_and_stop_before_the_end():
    from fgnav.campaigns.tune_drive import outage_windows, tuning_drive

    w = outage_windows(100.0, 500.0, [20.0, 40.0], gap_s=30.0, first_s=50.0)
    assert w == [(150.0, 170.0), (200.0, 240.0), (270.0, 290.0), (320.0, 360.0), (390.0, 410.0), (440.0, 480.0)]
    assert outage_windows(0.0, 100.0, [], 10.0, 10.0) == []
    with pytest.raises(ValueError, match="> 0 s"):
        outage_windows(0.0, 100.0, [0.0], 10.0, 10.0)
    with pytest.raises(ValueError, match="no tuning drive"):
        tuning_drive("perfect")


def test_matched_drive_fix_options(tmp_path):
    from fgnav import schema as S
    from fgnav.campaigns.montecarlo import matched_config_text, matched_dataset
    from fgnav.config import config_from_dict, read_toml
    from fgnav.datasets.synthetic import SIM_T0_S
    from fgnav.util import atomic_write_text

    path = atomic_write_text(tmp_path / "m.toml", matched_config_text(120.0, seed=5))
    data = read_toml(path)
    data["dataset"]["options"].update({"gnss_rate_hz": 5.0, "outages_s": [10.0], "outage_gap_s": 20.0,
                                       "outage_first_s": 30.0, "gnss_sigma_m": [0.02, 0.04]})
    ds = matched_dataset(config_from_dict(data))
    t = ds.gnss[S.T].to_numpy() - SIM_T0_S
    assert np.allclose(np.diff(t[t < 30.0]), 0.2)  # 5 Hz
    windows = [(30.0, 40.0), (60.0, 70.0), (90.0, 100.0)]
    assert not any(((t > a) & (t < b)).any() for a, b in windows)
    assert all(((t > b) & (t < b + 20.0)).sum() >= 90 for _, b in windows)
    assert np.allclose(ds.lever_arm_b_m, (0.5, 0.0, -1.2))  # the matched set's default arm


@pytest.mark.parametrize("key", ["imu.gyro_arw_deg_rthr", "imu.acc_vrw_mps_rthr"])
def test_likelihood_minimum_at_the_true_white_noise(tmp_path, key):
    """The innovation likelihood over true / 2, true, true × 2 of one density (the other at the truth) on the
    phone-class tuning drive, 240 s; the minimum of the parabola in ln q through the three values must lie within
    ``rel_tol`` of the truth. With the matched set's 1.3 m lever arm (the unmodelled lever-arm gyro noise) or
    without the ln s² term (minimum at the largest noise) it does not."""
    from fgnav.campaigns.montecarlo import _matched_models
    from fgnav.campaigns.tune import likelihood_scan
    from fgnav.campaigns.tune_drive import tuning_drive

    true = _matched_models("motox")[0].to_noise_config()
    value = {"imu.gyro_arw_deg_rthr": true.gyro_arw_deg_rthr, "imu.acc_vrw_mps_rthr": true.acc_vrw_mps_rthr}[key]
    drive = {**tuning_drive("motox"), "seed": 5, "duration_s": 240.0}
    overrides = {f"dataset.options.{k}": v for k, v in drive.items()}
    factors = np.array([0.5, 1.0, 2.0])
    nll = likelihood_scan("sim-matched-motox", key, value * factors, tmp_path, overrides)
    assert all(v is not None for v in nll), nll
    a, b, _ = np.polyfit(np.log(factors), np.array(nll, float), 2)
    assert a > 0, nll  # a minimum, not a maximum
    rel_tol = 0.30  # the target for the tuned densities
    assert abs(math.exp(-b / (2 * a)) - 1.0) <= rel_tol, (nll, math.exp(-b / (2 * a)))


def test_default_ranges_stop_at_the_physical_bound():
    from fgnav.campaigns.tune import parse_params
    from fgnav.config import ConfigError

    gyro, acc = parse_params("sim-matched-motox", "imu.gyro_arw_deg_rthr,imu.acc_vrw_mps_rthr")
    assert gyro.high == 100.0 and gyro.low == pytest.approx(3.4377, rel=1e-4)  # 34.38 deg/√h / 10, cut at 100
    assert (acc.low, acc.high) == pytest.approx((0.06, 6.0))  # 0.6 m/s/√h / 10 .. × 10
    with pytest.raises(ConfigError, match="must be <= 100"):
        parse_params("sim-matched-motox", "imu.gyro_arw_deg_rthr=1:300")


def test_seeded_tune_recovers_the_phone_white_noise(tmp_path):
    """``fgnav tune`` (TPE, objective ``nll``, no truth) on the phone tuning drive, 240 s, seed 5, over truth / 3
    .. × 3 of both densities: the best trial within ``rel_tol`` of the simulator's values. One worker, so that
    the ask/tell order, and with it the result, is reproducible (with two, the completion order changes what
    the sampler has seen: two runs gave VRW errors below 30 % and of +38 %)."""
    from fgnav.campaigns.montecarlo import _matched_models
    from fgnav.campaigns.tune import Param, TuneSpec, run_tune
    from fgnav.campaigns.tune_drive import tuning_drive

    true = _matched_models("motox")[0].to_noise_config()
    values = {"imu.gyro_arw_deg_rthr": true.gyro_arw_deg_rthr, "imu.acc_vrw_mps_rthr": true.acc_vrw_mps_rthr}
    drive = {**tuning_drive("motox"), "seed": 5, "duration_s": 240.0}
    spec = TuneSpec("sim-matched-motox", tuple(Param(k, v / 3.0, v * 3.0) for k, v in values.items()),
                    n_trials=20, overrides={f"dataset.options.{k}": v for k, v in drive.items()})
    res = run_tune(spec, tmp_path / "tune", EngineOptions(workers=1, progress=False))
    assert sum(r["status"] == "ok" for r in res.rows) == 20
    # 20 trials resolve the flat VRW direction only so far (measured: ARW -15 %, VRW +38 %; the 30 % of the
    # likelihood itself is checked by test_likelihood_minimum_at_the_true_white_noise); with the matched set's
    # 1.3 m lever arm the same tune gives +151 % / +192 %
    rel_tol = 0.50
    for key, value in values.items():
        assert abs(res.best_params[key] / value - 1.0) <= rel_tol, (key, res.best_params)
