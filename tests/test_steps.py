"""A walker's step speed (issue 13, :mod:`fgnav.models.steps`): the cadence of a simulated walker is its step
frequency and a car has none; the stride reference is the samples' median and spread; the sigma grows with the
updates of an outage; in a GNSS outage the step speed bounds a walker's drift, honestly."""

from dataclasses import replace

import numpy as np
import pytest

from fgnav import pipeline
from fgnav.config import replace as cfg_replace
from fgnav.evaluation import solution_errors
from fgnav.frames import R_ecef_ned, ecef_to_lla, lla_to_ecef
from fgnav.models import steps as st
from fgnav.models.stream import gnss_table, imu_arrays
from fgnav.sim.scenarios import build, draw_spec, scenario_config, trajectory

#: seeds searched for a scenario of a platform (drawing is cheap, nothing is built)
DRAW_SEEDS = range(1, 201)
#: cadence against the drawn step frequency while walking at full speed [Hz]
ATOL_CADENCE_HZ = 0.05
#: share of walking-at-full-speed epochs whose cadence is found within ATOL_CADENCE_HZ
MIN_GAIT_FOUND = 0.95
#: share of a car's epochs with a gait found (none expected)
MAX_CAR_GAIT = 0.01
#: speed from the fixes' displacement on a straight track: the function measures on the ellipsoid (h = 0), the
#: track lies 100 m above it, a scale of h / R = 1.6e-5 [-]
RTOL_DISPLACEMENT_SPEED = 3e-5
#: the simulated outage [s]; step updates in it at least this share of its seconds (the rest: standing, stops)
OUTAGE_S = 60.0
MIN_STEP_UPDATES_SHARE = 0.5
#: errors inside 3 sigma during the outage at least this share of its epochs
MIN_INSIDE_3SIGMA = 0.95


def _spec(platform: str, **changes):
    spec = draw_spec(next(s for s in DRAW_SEEDS if draw_spec(s).platform == platform))
    return replace(spec, **changes)


def _walking_at_full_speed(spec, t):
    vel = trajectory(spec).pos_spline(t, 1)
    return np.hypot(vel[:, 0], vel[:, 1]) > 0.95 * spec.speed_mps


def test_the_cadence_of_a_walker_is_its_step_frequency_and_standing_has_none():
    spec = _spec("pedestrian")
    t, _, acc = imu_arrays(build(spec))
    steps = st.step_times(t, acc)
    tq = np.arange(t[0] + 10.0, t[-1], 1.0)
    cad = st.cadence_at(steps, tq)
    walk = _walking_at_full_speed(spec, tq)
    # found and right at all but the epochs whose window still holds the start of a walk (the bounce growing)
    assert np.mean(np.abs(cad[walk] - spec.gait.step_hz) <= ATOL_CADENCE_HZ) >= MIN_GAIT_FOUND
    standing = tq < t[0] + spec.standstill_s - 1.0
    assert standing.any() and not np.isfinite(cad[standing]).any()


@pytest.mark.parametrize("platform", ["city-car", "highway-car"])
def test_a_car_has_no_gait(platform):
    spec = _spec(platform)
    t, _, acc = imu_arrays(build(spec))
    cad = st.cadence_at(st.step_times(t, acc), np.arange(t[0] + 10.0, t[-1], 1.0))
    assert np.isfinite(cad).mean() <= MAX_CAR_GAIT


def test_the_stride_reference_is_the_median_and_spread_of_the_last_window():
    t = np.arange(0.0, 200.0, 1.0)
    cycle = np.array([-0.04, 0.0, 0.04])[np.arange(t.size) % 3]
    stride = np.where(t < 100.0, 0.5, 0.7) + cycle
    med, sig = st.stride_reference(t, stride, 199.5)   # window [139, 199]: 61 samples about 0.7
    assert med == pytest.approx(0.7, abs=1e-12)
    std_err = st.MEDIAN_EFFICIENCY * st.MAD_TO_SIGMA * 0.04 / np.sqrt(61)
    assert sig == pytest.approx(np.hypot(std_err, st.STRIDE_CHANGE_REL * 0.7), rel=1e-9)
    # in an outage the window ends at the last fix (79 s), not at the query time
    med_outage, _ = st.stride_reference(t[:80], stride[:80], 130.0)
    assert med_outage == pytest.approx(0.5, abs=1e-12)
    steady = np.full(t.size, 0.6)
    assert st.stride_reference(t, steady, 199.5)[1] == pytest.approx(st.STRIDE_CHANGE_REL * 0.6, rel=1e-12)
    assert st.stride_reference(t[:5], stride[:5], 10.0) is None


def test_fix_speeds_without_velocity_come_from_the_displacement():
    t = np.arange(0.0, 60.0, 1.0)
    ref = (0.7, 0.3, 100.0)
    ned = np.stack([1.2 * t * np.cos(0.4), 1.2 * t * np.sin(0.4), np.zeros(t.size)], axis=1)   # 1.2 m/s at 23°
    lat, lon, _ = ecef_to_lla(lla_to_ecef(*ref) + ned @ R_ecef_ned(ref[0], ref[1]).T)
    v = st.fix_speeds_mps(t, lat, lon, np.full(t.size, np.nan))
    early = t < st.DISPLACEMENT_BASELINE_S          # no fix a baseline earlier yet
    assert np.isnan(v[early]).all()
    np.testing.assert_allclose(v[~early], 1.2, rtol=RTOL_DISPLACEMENT_SPEED)
    reported = st.fix_speeds_mps(t, lat, lon, np.full(t.size, 1.5))
    np.testing.assert_array_equal(reported, 1.5)


def test_the_sigma_grows_as_one_stride_error_shared_by_the_outage():
    spec = _spec("pedestrian")
    ds = build(spec)
    t, _, acc = imu_arrays(ds)
    g = gnss_table(ds, scenario_config(spec, "ekf"))
    model = st.StepSpeed(t, acc, g.t_s, g.lat_rad, g.lon_rad, g.speed_mps, 0.15)
    tq = np.arange(t[0] + 60.0, t[-1], 1.0)
    k = next(i for i, x in enumerate(tq) if model.at(x, 1) is not None)
    v1, s1 = model.at(tq[k], 1)
    v9, s9 = model.at(tq[k], 9)
    cad = st.cadence_at(model.steps, tq[k:k + 1])[0]
    stride, sig_stride = st.stride_reference(model.t_fix_s, model.stride_m, tq[k])
    assert v9 == v1 == pytest.approx(cad * stride, rel=1e-12)
    assert s1**2 == pytest.approx(0.15**2 + (cad * sig_stride) ** 2, rel=1e-9)
    assert s9**2 - s1**2 == pytest.approx(8 * (cad * sig_stride) ** 2, rel=1e-9)


def _outage_errors(spec, backend: str, use_steps: bool, t_from_s: float, t_to_s: float):
    """(run, errors inside [t_from_s, t_to_s] after the first fix) of ``spec`` with the step speed on or off."""
    cfg = scenario_config(spec, backend)
    cfg = cfg_replace(cfg, aiding=cfg_replace(cfg.aiding, steps=cfg_replace(cfg.aiding.steps, use=use_steps)))
    ds = build(spec)
    r = pipeline.run(cfg, None, progress=False, figures=False, data=ds)
    e = solution_errors(r.solution, r.dataset, r.config.evaluation)
    t = e["t_s"].to_numpy(float) - float(ds.gnss["t_s"].iloc[0])
    return r, e[(t >= t_from_s) & (t <= t_to_s)]


@pytest.mark.parametrize("backend", ["ekf", "isam2"])
def test_in_a_walkers_outage_the_step_speed_is_used_and_the_errors_stay_inside_3_sigma(backend):
    base = _spec("pedestrian", grade="consumer", gnss_condition="open-sky")
    start, dur = 120.0, OUTAGE_S
    spec = replace(base, faults=replace(base.faults, outages=((start, dur),), outlier_fraction=0.0, cluster=None,
                                        jump=None, time_offset_s=0.0))
    (off, e_off), (on, e_on) = (_outage_errors(spec, backend, u, start, start + dur) for u in (False, True))
    assert off.solution.run_info.counts.updates.get("step_speed", 0) == 0
    assert on.solution.run_info.counts.updates.get("step_speed", 0) >= MIN_STEP_UPDATES_SHARE * dur
    # a speed measurement bounds the along-track uncertainty: the outage's last sigma is smaller with it ...
    sig = [float(np.hypot(e["sigma_north_m"].iloc[-1], e["sigma_east_m"].iloc[-1])) for e in (e_off, e_on)]
    assert sig[1] < sig[0]
    # ... and stays honest
    for a in ("north_m", "east_m"):
        inside = np.abs(e_on[a].to_numpy(float)) <= 3.0 * e_on[f"sigma_{a}"].to_numpy(float)
        assert inside.mean() >= MIN_INSIDE_3SIGMA, a
