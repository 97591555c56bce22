"""Robust GNSS updates of the ekf backend (``aiding.policy.robust_kernel``): M-estimator weights, heavy-tailed fixes."""

from __future__ import annotations

from dataclasses import replace as replace_dc

import numpy as np
import pytest
from scipy.stats import chi2

from fgnav.backends.ekf import robust_weight, run
from fgnav.sim.faults import displace_fixes

from test_ekf import MATCHED_IMU, WHITE_GNSS, _cfg, _errors
from test_ekf_support import make_dataset, short_drive

OUTLIER_FRACTION = 0.2             # brief: 20 % of the fixes
OUTLIER_RANGE_M = (5.0, 30.0)      # brief: 5–30 m errors
ROBUST_GAIN = 0.3                  # robust horizontal RMS ≤ 30 % of the plain one with outliers
ATOL_CLEAN_POS_M = 0.01            # 1 cm: robust = plain on clean fixes (Huber weight 1 inside k)
CONVERGE_S = 60.0
# Huber width for the clean case: the 99.9 % quantile of the 3-dof normalised innovation norm, so that clean
# fixes lie inside k (weight 1) but for about 1 in 1000
K_HUBER_CLEAN = float(np.sqrt(chi2.ppf(0.999, 3)))


def test_kernel_weights():
    k = 2.0
    assert robust_weight("none", 50.0, k) == 1.0
    assert robust_weight("huber", 1.9, k) == 1.0
    assert robust_weight("huber", 8.0, k) == pytest.approx(0.25)      # k / r
    assert robust_weight("cauchy", 0.0, k) == 1.0
    assert robust_weight("cauchy", 2.0, k) == pytest.approx(0.5)      # 1 / (1 + (r/k)²)
    assert robust_weight("cauchy", 6.0, k) == pytest.approx(0.1)


@pytest.fixture(scope="module")
def drive():
    traj = short_drive(240.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=31)
    return traj, ds


def _h_rms(sol, traj):
    _, ep, *_ = _errors(sol, traj, sol.alignment_time_s + CONVERGE_S)
    return float(np.sqrt(np.mean(np.sum(ep[:, :2] ** 2, axis=1))))


def _run(ds, **policy):
    cfg = _cfg(MATCHED_IMU.to_noise_config(), constraints=dict(policy="off"), policy=policy)
    return run(ds, cfg, progress=False)


@pytest.mark.parametrize("kernel,k", [("huber", 1.345), ("cauchy", 2.385)])
def test_robust_kernel_beats_plain_with_heavy_tailed_fixes(drive, kernel, k):
    traj, ds = drive
    rng = np.random.default_rng(7)
    n = len(ds.gnss)
    rows = np.sort(rng.choice(np.arange(n), size=int(round(OUTLIER_FRACTION * n)), replace=False))
    d = rng.normal(size=(rows.size, 3))
    d *= (rng.uniform(*OUTLIER_RANGE_M, size=rows.size) / np.linalg.norm(d, axis=1))[:, None]
    bad = replace_dc(ds, gnss=displace_fixes(ds.gnss, rows, d))
    # the gate is off in both runs so that every outlier reaches the update (the 0.3 m fixes would gate them)
    plain = _run(bad, gate_probability=0.0)
    robust = _run(bad, gate_probability=0.0, robust_kernel=kernel, robust_k=k)
    rms_plain, rms_robust = _h_rms(plain, traj), _h_rms(robust, traj)
    assert rms_robust <= ROBUST_GAIN * rms_plain, (rms_plain, rms_robust)
    assert robust.info["downweighted_counts"]["gnss_pos"] >= rows.size // 2
    assert "gnss_pos" not in plain.info["downweighted_counts"]


def test_huber_equals_plain_without_outliers(drive):
    traj, ds = drive
    plain = _run(ds)
    robust = _run(ds, robust_kernel="huber", robust_k=K_HUBER_CLEAN)
    n_pos = robust.info["update_counts"]["gnss_pos_accepted"]
    assert robust.info["downweighted_counts"].get("gnss_pos", 0) <= max(3, n_pos // 100)
    _, e_plain, *_ = _errors(plain, traj, plain.alignment_time_s + CONVERGE_S)
    _, e_robust, *_ = _errors(robust, traj, robust.alignment_time_s + CONVERGE_S)
    assert np.abs(e_robust - e_plain).max() < ATOL_CLEAN_POS_M
