"""EKF gyro scale-factor states on a simulated phone drive (errors-in-variables regressor, ``ekf.sf_regressor``).

The mechanized rate error is δb + ω δs + w: the scale-factor column of F must be the true rate. With the measured
rate ω + w as regressor (``sf_regressor = "sample"``) the filter explains the noise w, which also drives the
attitude error, by scale factor, and the x/y estimates drift far beyond their prior on a phone whose x/y rates
in a car are below the per-sample noise. The ``previous`` regressor (the thresholded mean of the last completed
window) must keep the unobservable x/y estimates at their prior mean and the yaw estimate near the simulated scale
factor, and all of them near zero on a drive without scale-factor errors.
"""

from __future__ import annotations

import tomllib
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import fgnav.sim.imu as simimu
from fgnav.config import config_from_dict
from fgnav.pipeline import run

from phone_synth import phone_sim

PHONE_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "hguide-motox.toml"
#: yaw gyro (z): estimate − simulated scale factor, observable in the turns [-] (prior sigma 3 %,
#: imu.gyro_sf_sigma_ppm)
ATOL_SF_Z = 0.02
#: x/y gyros: a car's roll/pitch rates stay below the noise of a phone, so the data hold no x/y scale-factor
#: information: the estimates must stay at the prior mean (0) within this [-]; the measured-rate regressor
#: drifts them to 13-18 % on this drive
ATOL_SF_XY = 0.01
#: seed of the sim drive (the errors of MOTOX drawn with it)
SEED = 3


def _cfg(regressor: str):
    data = tomllib.loads(PHONE_CONFIG.read_text())
    data["backend"] = "ekf"
    data["ekf"]["sf_regressor"] = regressor
    data["evaluation"] = {"figures": False}
    return config_from_dict(data, str(PHONE_CONFIG))


def _run(cfg, data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(cfg, out_dir=None, progress=False, data=data)
    sf_est = np.asarray(res.solution.info["final_gyro_sf_ppm"]) * 1e-6
    sf_true = np.diag(np.asarray(res.dataset.meta["imu_errors"]["gyro_error_matrix"])) - 1.0
    return sf_est, sf_true


@pytest.fixture(scope="module")
def drive_with_sf():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return phone_sim(seed=SEED)


@pytest.fixture(scope="module")
def drive_without_sf():
    model = replace(simimu.MOTOX, gyro_sf_sigma=0.0, acc_sf_sigma=0.0)
    mp = pytest.MonkeyPatch()
    mp.setitem(simimu.GRADES, "motox", model)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return phone_sim(seed=SEED)
    finally:
        mp.undo()


def test_gyro_scale_factors_follow_the_truth(drive_with_sf):
    sf_est, sf_true = _run(_cfg("previous"), drive_with_sf)
    assert abs(sf_true[2]) > ATOL_SF_Z, "the drive must carry a yaw scale-factor error larger than the tolerance"
    assert abs(sf_est[2] - sf_true[2]) <= ATOL_SF_Z
    np.testing.assert_allclose(sf_est[:2], 0.0, atol=ATOL_SF_XY)


def test_gyro_scale_factors_do_not_drift_without_errors(drive_without_sf):
    sf_est, sf_true = _run(_cfg("previous"), drive_without_sf)
    np.testing.assert_allclose(sf_true, 0.0, atol=1e-12)
    np.testing.assert_allclose(sf_est[:2], 0.0, atol=ATOL_SF_XY)
    assert abs(sf_est[2]) <= ATOL_SF_Z


def test_measured_rate_regressor_drifts(drive_without_sf):
    """The errors-in-variables bias the ``previous`` regressor removes is real on this drive: with the measured
    rate the x/y estimates leave the tolerance."""
    sf_est, _ = _run(_cfg("sample"), drive_without_sf)
    assert np.max(np.abs(sf_est[:2])) > 5 * ATOL_SF_XY
