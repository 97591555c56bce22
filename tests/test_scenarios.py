"""The randomized scenario generator (issue 13): reproducible seeds, a truth the IMU follows, platforms that move
as specified; a small seeded subset of campaign runs completes and reports its metrics (targets not asserted:
they are the estimator's goal)."""

import re
from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.campaigns.scenarios import (SEED_COLUMN, failure_classes, failure_table, scenario_columns, summarize,
                                      write_campaign)
from fgnav.campaigns.spec import load_spec
from fgnav.campaigns.tasks import TaskHooks, run_task
from fgnav.config import ConfigError, DatasetConfig
from fgnav.constants import DEG
from fgnav.datasets import load_dataset
from fgnav.ins.mechanization import mechanize
from fgnav.frames import lla_to_ecef
from fgnav.rotations import R_to_quat, euler_to_R, log_so3, quat_to_R
from fgnav.sim import imu as simimu
from fgnav.sim.gnss import antenna_truth
from fgnav.config.profiles import GRADES
from fgnav.sim.scenarios import (GRADE_PRESETS, GRADES_OF, PLATFORMS, PROFILE_OF, build, draw_spec, imu_model,
                                 scenario, scenario_config, scenario_overrides, trajectory)

#: seeds whose specs are drawn for the distribution checks (drawing is cheap, nothing is built)
DRAW_SEEDS = range(1, 201)
#: free-inertial drift allowed over 60 s with exact increments: the mechanization's second-order truncation
#: (measured: walker at 200 Hz 7 mm / 2e-8 rad — 29 mm at 100 Hz, the step cycle's 4 m/s² at 2 Hz; phone at
#: 25.5 Hz 3.5 mm; highway at 200 Hz 0.5 µm)
ATOL_MECH_POS_M = 0.02
ATOL_MECH_ATT_RAD = 1e-6
#: body-frame velocity direction of a car within its ±1° mounting (plus roll in turns) [rad]
CAR_SIDESLIP_MAX_RAD = 2.5 * DEG
#: the phone's body-frame velocity direction against R_v_bᵀ e_x on straight stretches [-]
ATOL_PHONE_DIRECTION = 0.05
#: step-cycle peak of the walker's vertical acceleration against the drawn step frequency [Hz]
ATOL_STEP_HZ = 0.05
SPEED_STILL_MPS = 1e-6
#: relative tolerance of a grade figure against the simulator preset (the table rounds to 4 digits)
RTOL_GRADE = 1e-3


def _first_seed(platform: str) -> int:
    return next(s for s in DRAW_SEEDS if draw_spec(s).platform == platform)


def test_specs_are_reproducible_and_cover_every_platform_and_grade():
    specs = [draw_spec(s) for s in DRAW_SEEDS]
    assert [draw_spec(s) for s in DRAW_SEEDS] == specs
    assert len({s.as_dict().__repr__() for s in specs}) == len(specs)
    assert {s.platform for s in specs} == set(PLATFORMS)
    for s in specs:
        assert s.grade in GRADES_OF[s.platform] and s.profile == PROFILE_OF[s.platform]
        assert 300.0 <= s.duration_s <= 480.0
        for start, dur in s.faults.outages:
            assert 10.0 <= dur <= 120.0 and start >= 90.0
    assert {s.grade for s in specs} == {"consumer", "industrial", "tactical"}
    assert {s.gnss_condition for s in specs} == {"open-sky", "urban"}
    assert any(s.faults.jump for s in specs) and any(s.faults.cluster for s in specs)
    assert any(s.faults.time_offset_s for s in specs) and any(s.faults.outlier_fraction for s in specs)


def test_a_scenario_rebuilds_identically():
    seed = _first_seed("phone-in-car")  # the cheapest (25.5 Hz)
    a, spec_a = scenario(seed)
    b, spec_b = scenario(seed)
    assert spec_a == spec_b
    np.testing.assert_array_equal(a.imu.to_numpy(), b.imu.to_numpy())
    np.testing.assert_array_equal(a.gnss.to_numpy(), b.gnss.to_numpy())
    assert a.meta["scenario"] == spec_a.as_dict() and a.R_v_b is None


@pytest.mark.parametrize("platform", ["pedestrian", "phone-in-car", "highway-car"])
def test_free_inertial_mechanization_of_a_noise_free_scenario_follows_the_truth(platform):
    spec = draw_spec(_first_seed(platform))
    traj = trajectory(spec)
    t0 = traj.t_start_s + spec.standstill_s + 20.0  # in motion (walking: with the step cycle)
    imu = simimu.perfect_imu(traj, 200.0 if platform == "pedestrian" else spec.imu_rate_hz, t0, t0 + 60.0)
    k0 = traj.kinematics(np.array([t0]))
    t = imu[S.T].to_numpy()
    r, v, q = mechanize(k0["pos_ecef"][0], k0["vel_ecef"][0], R_to_quat(k0["R_ecef_b"][0]),
                        np.diff(np.concatenate([[t0], t])), imu[S.GYRO].to_numpy(), imu[S.ACC].to_numpy())
    kin = traj.kinematics(t[-1:])
    assert np.linalg.norm(r[-1] - kin["pos_ecef"][0]) < ATOL_MECH_POS_M
    assert np.linalg.norm(log_so3(quat_to_R(q[-1]).T @ kin["R_ecef_b"][0])) < ATOL_MECH_ATT_RAD


def test_pedestrian_walks_with_a_step_cycle_and_stands_still_at_the_start():
    spec = draw_spec(_first_seed("pedestrian"))
    traj = trajectory(spec)
    t = np.arange(traj.t_start_s, traj.t_end_s, 0.01)
    vel = traj.pos_spline(t, 1)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    assert np.all(speed[t < traj.t_start_s + spec.standstill_s - 0.5] < SPEED_STILL_MPS)
    walking = speed > 0.9 * spec.speed_mps
    assert walking.mean() > 0.3 and np.median(speed[walking]) == pytest.approx(spec.speed_mps, rel=0.15)
    # vertical acceleration of the longest walking stretch: its spectrum peaks at the step frequency
    acc_down = traj.pos_spline(t, 2)[:, 2]
    edges = np.flatnonzero(np.diff(walking.astype(int)))
    bounds = list(zip(edges[::2] + 1, edges[1::2] + 1)) if not walking[0] else []
    i0, i1 = max(bounds, key=lambda b: b[1] - b[0])
    seg = acc_down[i0:i1] - acc_down[i0:i1].mean()
    freq = np.fft.rfftfreq(seg.size, 0.01)
    peak = freq[np.argmax(np.abs(np.fft.rfft(seg)))]
    assert abs(peak - spec.gait.step_hz) < ATOL_STEP_HZ
    assert np.max(np.abs(seg)) > 0.5 * spec.gait.vertical_acc_amplitude_mps2()


def _body_velocity_direction(traj, t):
    kin = traj.kinematics(t)
    v_b = np.einsum("nji,nj->ni", kin["R_ecef_b"], kin["vel_ecef"])
    return v_b / np.linalg.norm(v_b, axis=1, keepdims=True), kin


def test_car_imu_moves_along_its_axes_and_the_phone_along_its_mounting():
    car = draw_spec(_first_seed("city-car-moving"))
    tr = trajectory(car)
    t = np.arange(tr.t_start_s, tr.t_end_s, 0.5)
    t = t[np.linalg.norm(tr.vel_ecef(t), axis=1) > 1.0]  # the direction is undefined at a standstill
    d, _ = _body_velocity_direction(tr, t)
    assert np.max(np.arccos(np.clip(d[:, 0], -1, 1))) < CAR_SIDESLIP_MAX_RAD
    assert np.linalg.norm(tr.vel_ecef([tr.t_start_s])) > 7.0  # moving start

    phone = draw_spec(_first_seed("phone-in-car"))
    tr = trajectory(phone)
    t = np.arange(tr.t_start_s, tr.t_end_s, 0.5)
    speed = np.linalg.norm(tr.vel_ecef(t), axis=1)
    rate = np.linalg.norm(tr.omega_eb_b(t), axis=1)
    straight = (speed > 5.0) & (rate < 0.01)
    d, _ = _body_velocity_direction(tr, t[straight])
    R_v_b = euler_to_R(*(np.asarray(phone.mounting_rpy_deg) * DEG))
    expected = R_v_b.T @ np.array([1.0, 0.0, 0.0])
    assert straight.sum() > 20
    assert np.max(np.linalg.norm(d - expected, axis=1)) < ATOL_PHONE_DIRECTION


def test_noise_free_fixes_lie_on_the_antenna_truth_and_faults_are_injected():
    seed = _first_seed("city-car")
    spec = draw_spec(seed)
    clean = replace(spec, imu_model="perfect", imu_rate_hz=50.0, gnss_model="perfect", gnss_condition="open-sky",
                    faults=replace(spec.faults, outages=(), outlier_fraction=0.0, cluster=None, jump=None,
                                   time_offset_s=0.0))
    ds = build(clean)
    assert ds.gnss[S.T].iloc[0] == pytest.approx(ds.imu[S.T].iloc[0] - 1.0 / 50.0 + 1.0, abs=1e-6)
    pos, _, _ = antenna_truth(trajectory(clean), ds.gnss[S.T].to_numpy(), clean.lever_arm_b_m)
    fix = lla_to_ecef(ds.gnss[S.LAT].to_numpy() * DEG, ds.gnss[S.LON].to_numpy() * DEG, ds.gnss[S.H].to_numpy())
    assert np.max(np.linalg.norm(fix - pos, axis=1)) < 0.1  # the perfect model: 0 m error (sigmas 0.01 m)
    faulty = replace(clean, faults=replace(clean.faults, outages=((100.0, 30.0),), jump=(150.0, 10, 20.0, 0.0, 0.0)))
    ds2 = build(faulty)
    t2 = ds2.gnss[S.T].to_numpy() - ds2.gnss[S.T].iloc[0]
    assert not np.any((t2 >= 100.0) & (t2 < 130.0)) and len(ds2.outages) == 1
    assert [f["kind"] for f in ds2.meta["faults"]] == ["gnss_jump", "gnss_outage"]
    jump = ds2.meta["faults"][0]
    assert jump["n"] == 10
    moved = (ds2.gnss[S.T] >= jump["t_start_s"]) & (ds2.gnss[S.T] <= jump["t_end_s"])
    p2 = lla_to_ecef(*(ds2.gnss.loc[moved, c].to_numpy() * k for c, k in ((S.LAT, DEG), (S.LON, DEG), (S.H, 1.0))))
    p1 = fix[np.isin(ds.gnss[S.T].to_numpy(), ds2.gnss.loc[moved, S.T].to_numpy())]
    np.testing.assert_allclose(np.linalg.norm(p2 - p1, axis=1), 20.0, atol=1e-6)


def test_the_dataset_kind_and_the_config_state_only_what_a_user_would():
    spec = draw_spec(3)
    assert set(scenario_overrides(spec)) == {"dataset.kind", "dataset.name", "dataset.options.seed",
                                             "profile.platform", "imu.grade"}
    cfg = scenario_config(spec)
    assert cfg.dataset.kind == "scenario" and cfg.dataset.options["seed"] == 3
    assert cfg.imu.grade == spec.grade and cfg.aiding.constraints.nhc == (spec.profile != "pedestrian")
    assert cfg.aiding.gnss.lever_arm_b_m == () and cfg.aiding.constraints.mounting_rpy_deg == ()
    with pytest.raises(ConfigError, match="dataset.options.colour"):
        load_dataset(DatasetConfig(name="x", kind="scenario", options={"seed": 3, "colour": 1}))


@pytest.mark.parametrize("grade", sorted(GRADE_PRESETS))
def test_the_simulated_imu_is_the_grade_the_filter_is_told(grade):
    """Every quantity of the config's grade preset equals the simulator preset's (same units via
    ``to_noise_config``): a scenario's IMU is the IMU its grade name describes."""
    ref = simimu.grade(GRADE_PRESETS[grade]).to_noise_config()
    for k, v in GRADES[grade].items():
        assert v == pytest.approx(getattr(ref, k), rel=RTOL_GRADE), (grade, k)


def test_a_seeded_subset_runs_and_reports_the_campaign_metrics(tmp_path):
    seeds = [_first_seed(p) for p in ("city-car", "highway-car", "phone-in-car", "city-car-moving", "pedestrian")]
    spec = load_spec(write_campaign(tmp_path, seeds, ["ekf"]))
    assert len(spec.tasks) == len(seeds)
    rows = [run_task(t, tmp_path, TaskHooks(after_run=scenario_columns)) for t in spec.tasks]
    for r in rows:
        assert r["status"] in ("ok", "failed")
        if r["status"] == "failed":
            assert r["error"] and "\n" not in r["error"] and "Traceback" not in r["error"]
            continue
        assert r["platform"] == draw_spec(r["scenario_seed"]).platform
        assert np.isfinite(r["horiz_rms_m"]) and np.isfinite(r["raw_horiz_rms_m"]) and r["raw_horiz_rms_m"] > 0
        for a in ("north_m", "east_m", "up_m"):
            assert 0.0 <= r[f"inside3s_{a}"] <= 1.0
        assert r["n_divergences"] >= 0 and r["reinitialisations"] >= 0
        assert r["worst_horiz_m"] >= 0 and r["t_worst_s"] >= 0 and r["nrms_heading_deg"] >= 0
        assert abs(r["heading_err0_deg"]) <= 180 and r["sigma_heading0_deg"] > 0
        assert 0.0 <= r["gnss_rejected_frac"] <= 1.0 and r["gate_resets"] >= 0
    assert sum(r["status"] == "ok" for r in rows) >= 3
    s = summarize(rows)
    assert s.n_scenarios == len(seeds)
    assert re.fullmatch(r"scenarios 5, divergence-free [\d.]+ %, filter <= raw [\d.]+ %, smoother <= filter "
                        r"(nan|[\d.]+) %, inside 3 sigma [\d.]+ %", s.last_line())


AXES = ("north_m", "east_m", "up_m")


def _row(seed: int, backend: str, rms: float, raw: float = 2.0, inside: float = 0.99, div: int = 0, **kw) -> dict:
    return {SEED_COLUMN: seed, "backend": backend, "status": "ok", "horiz_rms_m": rms, "raw_horiz_rms_m": raw,
            "n_divergences": div, "reinitialisations": 0, **{f"inside3s_{a}": inside for a in AXES}, **kw}


def test_the_summary_counts_each_criterion_and_names_the_failing_seeds():
    """Four scenarios of ekf + ekf-rts with one miss of each criterion: the shares and the failure classes
    (criterion, runs, example seeds) follow from the rows."""
    rows = [_row(1, "ekf", 1.0), _row(1, "ekf-rts", 0.5),
            _row(2, "ekf", 3.0), _row(2, "ekf-rts", 2.0),            # filter > raw
            _row(3, "ekf", 1.0, div=1, divergence_reasons="40 s: covariance blow-up (position sigma 12 m)",
                 heading_err0_deg=2.0, sigma_heading0_deg=1.0), _row(3, "ekf-rts", 1.5),  # smoother > filter
            _row(4, "ekf", 1.0, inside=0.5, **{f"nrms_{a}": 3.0 for a in AXES}),           # outside 3 sigma
            _row(4, "ekf-rts", 0.5, heading_err0_deg=50.0, sigma_heading0_deg=2.0)]
    s = summarize(rows)
    assert (s.n_scenarios, s.divergence_free_pct, s.filter_le_raw_pct) == (4, 87.5, 75.0)
    assert (s.smoother_le_filter_pct, s.inside_3sigma_pct) == (75.0, 87.5)
    by = {(c, k): set(g["seed_"]) for (c, k), g in s.failures.groupby(["criterion", "cause"])}
    assert by == {("filter>raw", "large error"): {2}, ("divergence", "divergence: covariance blow-up"): {3},
                  ("smoother>filter", "large error"): {3}, ("outside 3σ", "sigmas over-confident"): {4}}
    classes = failure_classes(s.failures)
    assert classes["runs"].sum() == 4 and set(classes["seeds"]) == {"2", "3", "4"}
    assert len(failure_table(classes).splitlines()) == 2 + len(classes)
    rows[-1]["inside3s_up_m"] = 0.5  # a smoother that starts 50 deg off (3 sigma: 6 deg) misses 3 sigma too
    fail = summarize(rows).failures
    assert fail[fail["seed_"] == 4].set_index("backend")["cause"].to_dict() == {
        "ekf": "sigmas over-confident", "ekf-rts": "initial heading wrong"}


def test_the_worst_error_inside_an_outage_is_outage_drift():
    """Filter RMS above the raw fixes' with the largest error inside one of the scenario's outages (or 10 s
    after it): ``outage drift``; the same run with its largest error elsewhere: ``large error``."""
    seed = next(s for s in DRAW_SEEDS if draw_spec(s).faults.outages)
    start, dur = draw_spec(seed).faults.outages[0]
    causes = []
    for t_worst in (start + dur + 5.0, start - 20.0):
        fail = summarize([_row(seed, "ekf", 9.0, t_worst_s=t_worst)]).failures
        causes.append(fail.loc[fail["criterion"] == "filter>raw", "cause"].item())
    assert causes == ["outage drift", "large error"]


def test_a_worse_isam2_smoothed_trajectory_is_listed_with_its_own_rms():
    fail = summarize([_row(1, "isam2", 1.0, smoothed_horiz_rms_m=1.4)]).failures
    row = fail[fail["criterion"] == "smoother>filter"].iloc[0]
    assert row["backend"] == "isam2:smoothed" and row["horiz_rms_m"] == 1.4
