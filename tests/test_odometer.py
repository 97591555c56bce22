"""Odometer (wheel speed) end to end: one model (OdometerMeas) and one registry entry, from the simulator's
wheel-speed stream (load_sim ``odometer_sigma_mps``) through ``[aiding.odometer]`` and the epoch stream to the EKF
(its generic update) and the graph (the generic model factor)."""

from __future__ import annotations

import warnings
from dataclasses import asdict, replace

import numpy as np
import pandas as pd
import pytest

from fgnav.backends.ekf import run as run_ekf
from fgnav.backends.graph.estimator import run_isam2
from fgnav.config import ConfigError, config_from_dict
from fgnav.datasets import load_dataset
from fgnav.evaluation.errors import compute_errors
from fgnav.evaluation.metrics import outage_metrics
from fgnav.models.measurements import OdometerMeas
from fgnav.models.stream import iter_epochs
from fgnav.schema import InputError
from fgnav.sim.imu import grade

#: the odometer must at least halve the mean over outages of the maximum horizontal error
DRIFT_RATIO_MAX = 0.5
#: normalised odometer innovations (accepted) have an RMS in this range (consistent S)
NIS_RMS_RANGE = (0.7, 1.3)
ODO_SIGMA_MPS = 0.05


def _config(use: bool, imu_grade: str = "motox", **odo):
    imu = asdict(grade(imu_grade).to_noise_config())
    imu["rate_hz"] = 100.0
    return config_from_dict({
        "backend": "ekf",
        "dataset": {"name": "odo-sim", "kind": "sim",
                    "options": {"duration_s": 330.0, "imu_grade": imu_grade, "imu_rate_hz": 100.0,
                                "gnss_model": "spp", "seed": 1, "odometer_sigma_mps": ODO_SIGMA_MPS},
                    # two 45 s GNSS outages (a phone-grade INS drifts tens of metres in them)
                    "outages": {"start_after_first_fix_s": 120.0, "duration_s": 45.0, "period_s": 120.0}},
        "imu": imu,
        "aiding": {"odometer": {"use": use, "sigma_mps": ODO_SIGMA_MPS, **odo}}})


@pytest.fixture(scope="module")
def drive():
    return load_dataset(_config(False).dataset)


@pytest.fixture(scope="module")
def tactical_drive():
    return load_dataset(_config(False, "hg4930").dataset)


def test_sim_odometer_is_the_forward_speed_of_the_truth(drive):
    odo = drive.odometer
    assert list(odo.columns) == ["t_s", "speed_mps"] and len(odo) > 3000
    tr = drive.truth
    v_t = np.interp(odo["t_s"], tr["t_s"], np.hypot(tr["vel_north_mps"], tr["vel_east_mps"])) \
        if "vel_north_mps" in tr else None
    if v_t is not None:
        moving = v_t > 2.0
        # the sim car drives along its x axis at the IMU point: speed ≈ horizontal speed, noise σ
        d = odo["speed_mps"].to_numpy()[moving] - v_t[moving]
        assert abs(np.std(d) - ODO_SIGMA_MPS) < 0.5 * ODO_SIGMA_MPS + 0.05


def test_stream_emits_odometer_at_constraint_epochs_only_when_configured(drive):
    off = [m for ep in iter_epochs(drive, _config(False)) for m in ep.measurements if m.kind == "odometer"]
    assert off == []
    cfg = _config(True)
    odo = [(ep.t_s, m) for ep in iter_epochs(drive, cfg) for m in ep.measurements if m.kind == "odometer"]
    rate = cfg.aiding.constraints.rate_hz
    assert len(odo) == pytest.approx(drive.duration_s * rate, rel=0.02)
    t, v = drive.odometer["t_s"].to_numpy(), drive.odometer["speed_mps"].to_numpy()
    for t_e, m in odo[::50]:
        assert isinstance(m, OdometerMeas) and m.t_s == t_e and m.sigma_mps == ODO_SIGMA_MPS
        assert m.speed_mps == pytest.approx(np.interp(t_e, t, v), abs=1e-12)


def test_odometer_config_is_checked():
    with pytest.raises(ConfigError, match="aiding.odometer.sigma_mps"):
        _config(True, sigma_mps=0.0)
    with pytest.raises(ConfigError, match="aiding.odometer.scale"):
        _config(True, scale=3.0)


def test_bad_odometer_data_names_column_and_row(drive):
    bad = replace(drive, odometer=pd.DataFrame({"t_s": [1.0, 2.0, 2.0], "speed_mps": [1.0, 1.0, 1.0]}))
    with pytest.raises(InputError, match="t_s"):
        next(iter_epochs(bad, _config(True)))
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        next(iter_epochs(replace(drive, odometer=None), _config(True)))
    assert any("aiding.odometer.use" in str(x.message) for x in w)


def _outage_drift_and_nis(ds, sol):
    om = outage_metrics(compute_errors(sol, ds.truth), ds.outages)
    inn = sol.innovations
    rows = inn[inn["kind"] == "odometer"]
    sel = rows[rows["accepted"].astype(bool)]
    z = sel["normalized"].to_numpy(float)
    return (om["mean_max_horizontal_m"], (float(np.sqrt(np.mean(z**2))) if z.size else None),
            (len(sel), len(rows)))


@pytest.mark.parametrize("backend", ["ekf", "isam2"])
def test_odometer_reduces_outage_drift(drive, backend):
    """Phone-grade IMU, 45 s outages: without the odometer the along-track error grows freely (NHC holds only the
    lateral and vertical velocity)."""
    run = run_ekf if backend == "ekf" else run_isam2
    assert len(drive.outages) == 2
    drift_off, _, _ = _outage_drift_and_nis(drive, run(drive, _config(False), progress=False))
    drift_on, nis_rms, n = _outage_drift_and_nis(drive, run(drive, _config(True), progress=False))
    print(f"{backend} motox: mean per-outage max horizontal {drift_off:.2f} m -> {drift_on:.2f} m with the "
          f"odometer ({n[0]} of {n[1]} odometer updates accepted, normalised innovation RMS {nis_rms:.3f})")
    assert drift_on < DRIFT_RATIO_MAX * drift_off, (drift_off, drift_on)
    n_acc, n_all = n
    assert n_all > 100 and n_acc >= 0.95 * n_all, n


@pytest.mark.parametrize("backend", ["ekf", "isam2"])
def test_odometer_innovations_are_consistent(tactical_drive, backend):
    """With an IMU the 15-state filter models fully (tactical grade; the sim's phone-grade IMU is itself not
    consistent with it: the odometer's normalised innovation RMS there is 1.2-1.4 with GNSS, 4.5 with perfect
    fixes, i.e. the predicted velocity covariance is too small, not the odometer's), the odometer innovations
    are normalised by their predicted S."""
    run = run_ekf if backend == "ekf" else run_isam2
    _, nis_rms, (n_acc, n_all) = _outage_drift_and_nis(tactical_drive, run(tactical_drive, _config(True, "hg4930"),
                                                                             progress=False))
    print(f"{backend} hg4930: odometer normalised innovation RMS {nis_rms:.3f} ({n_acc} of {n_all} accepted)")
    assert n_all > 100 and n_acc >= 0.95 * n_all
    assert NIS_RMS_RANGE[0] <= nis_rms <= NIS_RMS_RANGE[1], nis_rms
