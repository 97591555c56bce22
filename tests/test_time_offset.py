"""The GNSS time-stamp offset found from the data (fgnav.backends.time_offset, ``aiding.gnss.time_offset``).

The drives are fgnav's own scenario drives (a city car, industrial IMU, open sky) with only a time offset
injected (fixes stamped late: t_stamp = t_true + offset). The physics: a stamp δt late puts the antenna speed × δt
behind; re-stamping t − δt removes that bias, so the estimate must land on the injected offset and cut the error.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends.time_offset import (OffsetCalibration, TimeOffsetWarning, calibrate_time_offset,
                                        leading_window, restamped, sandwich_sigma_s, search_max)
from fgnav.pipeline import run
from fgnav.sim.scenarios import GnssFaults, build, draw_spec, scenario_config

#: scenario seed of the drive: a city car, industrial IMU, open sky (its drawn faults are replaced)
SEED = 30
#: drive length [s]
DURATION_S = 240.0
#: injected offset [s] (inside the campaign's ±0.05-0.25 s)
OFFSET_S = 0.15
#: the estimate must be this close to the injected offset [s] (5 % of a 1-Hz fix interval)
TOL_OFFSET_S = 0.02
#: the sandwich sigma must match the estimate's true spread to this share (Bartlett weights bias it a little low)
SANDWICH_REL_TOL = 0.15
#: with the offset corrected, the horizontal RMS must match the same drive's without an offset to this share
#: (the estimate's error × the drive's 8-15 m/s is a few decimetres at most along the track)
ERROR_MATCH_REL = 0.1


def _drive(offset_s: float):
    spec = replace(draw_spec(SEED), duration_s=DURATION_S, gnss_condition="open-sky",
                   faults=GnssFaults(time_offset_s=offset_s))
    return build(spec), spec


def _run(data, spec, mode):
    cfg = scenario_config(spec, "ekf")
    cfg = replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, time_offset=mode)))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = run(cfg, None, progress=False, figures=False, data=data)
    return r, [w for w in caught if issubclass(w.category, TimeOffsetWarning)]


def _hrms(r) -> float:
    return float(r.metrics["errors"]["converged"]["horizontal_m"]["rms"])


@pytest.fixture(scope="module")
def late():
    data, spec = _drive(OFFSET_S)
    clean, clean_spec = _drive(0.0)
    return data, spec, _run(data, spec, "auto"), _run(clean, clean_spec, "off")


def test_parabola_search_finds_vertex_and_sigma():
    x0, sig = 0.137, 0.02
    r = search_max(lambda x: -0.5 * ((x - x0) / sig) ** 2)
    assert r.estimate_s == pytest.approx(x0, abs=1e-9)      # a parabola's vertex is exact
    assert r.sigma_s == pytest.approx(sig, rel=1e-9)
    assert r.bracket_s == pytest.approx((0.0, 0.1, 0.2))
    r = search_max(lambda x: -0.5 * ((x + 0.04) / sig) ** 2)
    assert r.estimate_s == pytest.approx(-0.04, abs=1e-9) and r.bracket_s == pytest.approx((-0.1, 0.0, 0.1))
    r = search_max(lambda x: x, max_abs_s=0.5)              # rising to the edge: no bracket, no sigma
    assert r.estimate_s == pytest.approx(0.5) and r.sigma_s is None and r.bracket_s is None


def _per_fix_terms(e: np.ndarray, a: float, x0: float, step: float):
    """Per-fix ln L terms −a/2 (x − x0 − e_i)² at the bracket (−step, 0, step): the ML estimate is x0 + mean(e)."""
    return tuple(-0.5 * a * (x - x0 - e) ** 2 for x in (-step, 0.0, step))


@pytest.mark.parametrize("rho", [0.0, 0.8])
def test_sandwich_sigma_is_the_spread_of_the_estimate(rho):
    """The sandwich sigma of the per-fix terms equals the true standard deviation of the ML estimate (the mean
    of the e_i): σ_e / √n for independent errors, × √((1 + ρ) / (1 − ρ)) for AR(1) errors, which the curvature
    alone (σ_e / √n whatever ρ) misses."""
    n, sig_e, a = 5000, 0.05, 400.0
    rng = np.random.default_rng(7)
    w = rng.normal(0.0, sig_e * np.sqrt(1 - rho ** 2), n)
    e = np.empty(n)
    e[0] = rng.normal(0.0, sig_e)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + w[i]
    truth = sig_e / np.sqrt(n) * np.sqrt((1 + rho) / (1 - rho))
    got = sandwich_sigma_s(_per_fix_terms(e, a, 0.01, 0.1), 0.1, lag=60)
    assert got == pytest.approx(truth, rel=SANDWICH_REL_TOL)


def test_restamp_sign_undoes_a_late_stamp():
    data, _ = _drive(0.0)
    late = restamped(data, -OFFSET_S)                 # stamped OFFSET_S late
    back = restamped(late, OFFSET_S)
    np.testing.assert_allclose(back.gnss[S.T].to_numpy(), data.gnss[S.T].to_numpy(), rtol=0, atol=1e-9)
    assert restamped(data, 0.0) is data
    w = leading_window(data, 60.0)
    t = w.gnss[S.T].to_numpy()
    assert t[-1] - t[0] <= 60.0 and w.imu[S.T].iloc[-1] <= t[-1] + 1.0 + 1e-9 and w.truth is None


def test_late_stamps_are_found_corrected_and_reported(late):
    _, _, (r_auto, warned), (r_clean, _) = late
    o = r_auto.solution.run_info.gnss_time_offset
    assert o.source == "estimated"
    assert o.offset_s == pytest.approx(OFFSET_S, abs=TOL_OFFSET_S)
    assert o.sigma_s is not None and 0 < o.sigma_s < TOL_OFFSET_S
    assert len(warned) == 1 and "ms late" in str(warned[0].message)
    assert r_clean.solution.run_info.gnss_time_offset.source == "off"
    # re-stamped, the late fixes are the clean drive's fixes: the same error, whatever the fixes' own error is
    assert _hrms(r_auto) == pytest.approx(_hrms(r_clean), rel=ERROR_MATCH_REL)


def test_no_offset_is_not_applied():
    data, spec = _drive(0.0)
    r, warned = _run(data, spec, "auto")
    o = r.solution.run_info.gnss_time_offset
    assert o.source == "estimated" and o.runs >= 3
    assert o.offset_s == 0.0 and not warned
    assert abs(o.estimate_s) < TOL_OFFSET_S


def test_stated_offset_and_shared_clock_skip_the_search(late):
    data, spec, _, _ = late
    cfg = scenario_config(spec, "ekf")
    stated = replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, time_offset=OFFSET_S)))
    shifted, cal = calibrate_time_offset(data, stated, "ekf")
    assert cal.source == "stated" and cal.offset_s == OFFSET_S and not cal.evaluated
    np.testing.assert_allclose(shifted.gnss[S.T].to_numpy(), data.gnss[S.T].to_numpy() - OFFSET_S, atol=1e-9)
    shared = replace(data, meta={**data.meta, S.GNSS_IMU_CLOCK_KEY: S.CLOCK_SHARED})
    same, cal = calibrate_time_offset(shared, cfg, "ekf")
    assert cal.source == "shared-clock" and same is shared
    same, cal = calibrate_time_offset(data, cfg, "gnss")     # the raw fixes keep the receiver's stamps
    assert cal.source == "off" and same is data


def test_calibration_record_round_trips_to_info():
    cal = OffsetCalibration("estimated", 0.1, 0.1, 0.01, 12.0, [(0.0, -5.0), (0.1, 7.0)], 300.0, "applied")
    d = cal.as_info()
    assert d["evaluated"] == [[0.0, -5.0], [0.1, 7.0]] and d["offset_s"] == 0.1


def test_early_stamps_are_found():
    data, spec = _drive(-0.1)
    r, warned = _run(data, spec, "auto")
    o = r.solution.run_info.gnss_time_offset
    assert o.offset_s == pytest.approx(-0.1, abs=TOL_OFFSET_S) and len(warned) == 1
