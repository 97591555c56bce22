"""Evaluation against a reference: alignment, interpolation, lever arms, statistics, metrics.json contract."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.config import EvaluationConfig, SectionConfig
from fgnav.evaluation import (
    EvaluationWarning,
    comparison_table_markdown,
    compute_errors,
    evaluate,
    interpolate_truth,
    outage_table_markdown,
    resample_indices,
    section_table_markdown,
)
from fgnav.evaluation.errors import quat_from_euler, quat_slerp
from fgnav.evaluation.metrics import consistency_metrics, metrics_from_errors, outage_metrics
from fgnav.frames import ecef_to_lla, ned_to_ecef
from fgnav.rotations import R_to_euler, euler_to_R, quat_to_R
from fgnav.util import dumps_json
from test_evaluation_fixtures import (
    ANCHOR,
    DEG,
    T0_S,
    circle_truth,
    make_dataset,
    make_solution,
    offset_positions,
)

ATOL_POS_M = 1e-6       # 1 µm: closed-form offsets survive LLA/ECEF round trips far better than this
ATOL_INTERP_M = 1e-3    # 1 mm: interpolation of a 30 m/s track sampled at 1 Hz
ATOL_VEL_MPS = 1e-9
ATOL_LEVER_VEL_MPS = 1e-3
ATOL_DEG = 1e-9
EVERY_EPOCH = EvaluationConfig(rate_hz=0.0)

QUANTITIES = ["north_m", "east_m", "up_m", "vel_north_mps", "vel_east_mps", "vel_up_mps", "roll_deg", "pitch_deg",
              "heading_deg"]


# --- closed-form statistics ------------------------------------------------------------------------------------

def test_constant_ned_offset_gives_exact_statistics():
    truth = circle_truth(duration_s=120.0)
    off = np.array([1.2, -0.7, 0.4])  # north, east, down [m]
    sol = make_solution(offset_positions(truth, off))
    m = evaluate(sol, make_dataset(truth), EVERY_EPOCH)
    a = m["errors"]["all"]
    want = {"north_m": 1.2, "east_m": -0.7, "up_m": -0.4}
    for q, v in want.items():
        assert a[q]["mean"] == pytest.approx(v, abs=ATOL_POS_M)
        assert a[q]["std"] == pytest.approx(0.0, abs=ATOL_POS_M)
        assert a[q]["rms"] == pytest.approx(abs(v), abs=ATOL_POS_M)
    hz = np.hypot(1.2, 0.7)
    for k in ("rms", "p50", "p95", "max"):
        assert a["horizontal_m"][k] == pytest.approx(hz, abs=ATOL_POS_M)
    assert a["rms_3d_m"] == pytest.approx(np.linalg.norm(off), abs=ATOL_POS_M)
    assert a["n_epochs"] == len(truth)
    for q in ("vel_north_mps", "roll_deg", "heading_deg"):
        assert a[q]["rms"] == pytest.approx(0.0, abs=1e-9)


def test_alternating_error_gives_known_mean_std_rms():
    # north error 0.5 ± 1 alternately: mean 0.5, population std 1, rms sqrt(1.25) (thesis Table 5-4 convention)
    truth = circle_truth(duration_s=99.9)  # 1000 epochs, an even number
    n = len(truth)
    north = 0.5 + np.where(np.arange(n) % 2 == 0, 1.0, -1.0)
    sol = make_solution(offset_positions(truth, np.stack([north, np.zeros(n), np.zeros(n)], axis=1)))
    s = evaluate(sol, make_dataset(truth), EVERY_EPOCH)["errors"]["all"]["north_m"]
    assert s["mean"] == pytest.approx(0.5, abs=ATOL_POS_M)
    assert s["std"] == pytest.approx(1.0, abs=ATOL_POS_M)
    assert s["rms"] == pytest.approx(np.sqrt(1.25), abs=ATOL_POS_M)


@pytest.mark.parametrize("offset_deg", [2.5, -2.5, 179.0])
def test_heading_offset_across_the_0_360_wrap(offset_deg):
    truth = circle_truth(duration_s=300.0)  # more than two laps: heading passes 360 -> 0 twice
    assert np.any(np.diff(truth["heading_deg"].to_numpy()) < -300.0)
    traj = truth.copy()
    traj["heading_deg"] = np.mod(truth["heading_deg"] + offset_deg, 360.0)
    m = evaluate(make_solution(traj), make_dataset(truth), EVERY_EPOCH)["errors"]["all"]
    assert m["heading_deg"]["mean"] == pytest.approx(offset_deg, abs=1e-6)
    assert m["heading_deg"]["std"] == pytest.approx(0.0, abs=1e-6)
    assert m["heading_deg"]["rms"] == pytest.approx(abs(offset_deg), abs=1e-6)
    assert m["roll_deg"]["rms"] == pytest.approx(0.0, abs=1e-6)
    assert m["pitch_deg"]["rms"] == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize("offset_deg, want_deg", [(190.0, -170.0), (-190.0, 170.0), (540.0 - 0.5, 179.5)])
def test_heading_difference_is_wrapped_into_minus_180_to_180(offset_deg, want_deg):
    truth = circle_truth(duration_s=30.0)
    traj = truth.copy()
    traj["heading_deg"] = truth["heading_deg"] + offset_deg  # deliberately not reduced to [0, 360)
    err = compute_errors(traj, truth)
    np.testing.assert_allclose(err["heading_deg"], want_deg, atol=1e-6)


def test_constant_velocity_bias_gives_exact_statistics():
    truth = circle_truth(duration_s=60.0)
    traj = truth.copy()
    bias = {"vel_north_mps": 0.1, "vel_east_mps": -0.2, "vel_up_mps": 0.05}
    for c, b in bias.items():
        traj[c] = truth[c] + b
    a = evaluate(make_solution(traj), make_dataset(truth), EVERY_EPOCH)["errors"]["all"]
    for c, b in bias.items():
        assert a[c]["mean"] == pytest.approx(b, abs=ATOL_VEL_MPS)
        assert a[c]["std"] == pytest.approx(0.0, abs=ATOL_VEL_MPS)
        assert a[c]["rms"] == pytest.approx(abs(b), abs=ATOL_VEL_MPS)
    assert a["horizontal_m"]["rms"] == pytest.approx(0.0, abs=ATOL_POS_M)


def test_horizontal_percentiles_match_numpy():
    rng = np.random.default_rng(11)
    truth = circle_truth(duration_s=199.9)
    off = rng.normal(0.0, [1.0, 2.0, 0.5], size=(len(truth), 3))
    a = evaluate(make_solution(offset_positions(truth, off)), make_dataset(truth), EVERY_EPOCH)["errors"]["all"]
    h = np.hypot(off[:, 0], off[:, 1])
    hz = a["horizontal_m"]
    assert hz["p50"] == pytest.approx(np.percentile(h, 50), abs=ATOL_POS_M)
    assert hz["p95"] == pytest.approx(np.percentile(h, 95), abs=ATOL_POS_M)
    assert hz["max"] == pytest.approx(h.max(), abs=ATOL_POS_M)
    assert hz["rms"] == pytest.approx(np.sqrt(np.mean(h**2)), abs=ATOL_POS_M)
    assert a["rms_3d_m"] == pytest.approx(np.sqrt(np.mean(np.sum(off**2, axis=1))), abs=ATOL_POS_M)


# --- interpolation ---------------------------------------------------------------------------------------------

def _great_circle(t_s, speed_mps, r_m, a, b):
    """Points on a great circle of radius r_m through unit vectors a, b (ECEF), moving at speed_mps."""
    th = speed_mps * (t_s - T0_S) / r_m
    return r_m * (np.cos(th)[:, None] * a + np.sin(th)[:, None] * b)


def test_interpolated_great_circle_track_is_accurate_to_a_millimetre_across_the_antimeridian():
    # a track at 30 m/s crossing longitude 180 on a sphere of radius a + 100 m; truth at 1 Hz,
    # solution epochs at 10 Hz off the truth grid; the solution lies exactly on the track
    r = 6378137.0 + 100.0
    lat0 = 20.0 * DEG
    lon0 = 179.99 * DEG
    a = np.array([np.cos(lat0) * np.cos(lon0), np.cos(lat0) * np.sin(lon0), np.sin(lat0)])
    east = np.array([-np.sin(lon0), np.cos(lon0), 0.0])
    b = 0.8 * east + 0.6 * np.cross(a, east)  # unit, orthogonal to a: heading between east and north
    t_tr = T0_S + np.arange(0.0, 120.0 + 1e-9, 1.0)
    lat, lon, h = ecef_to_lla(_great_circle(t_tr, 30.0, r, a, b))
    assert lon.max() > 179.9 * DEG and lon.min() < -179.9 * DEG  # it does cross the antimeridian
    truth = pd.DataFrame({S.T: t_tr, S.LAT: lat / DEG, S.LON: lon / DEG, S.H: h})
    t_sol = T0_S + 0.37 + np.arange(0.0, 119.0, 0.1)
    la, lo, hs = ecef_to_lla(_great_circle(t_sol, 30.0, r, a, b))
    traj = pd.DataFrame({S.T: t_sol, S.LAT: la / DEG, S.LON: lo / DEG, S.H: hs})
    err = compute_errors(make_solution(traj).traj, truth)
    assert len(err) == len(t_sol)
    assert np.max(np.abs(err[["north_m", "east_m", "up_m"]].to_numpy())) < ATOL_INTERP_M


def test_attitude_is_slerped_through_north_not_through_south():
    t = T0_S + np.array([0.0, 1.0])
    truth = pd.DataFrame({S.T: t, S.LAT: 35.0, S.LON: 137.0, S.H: 0.0, "roll_deg": [0.0, 10.0],
                          "pitch_deg": [0.0, 0.0], "heading_deg": [350.0, 10.0]})
    out = interpolate_truth(truth, T0_S + np.array([0.25, 0.5]))
    head = out["heading_deg"].to_numpy()
    # halfway: heading 0 (not 180); a quarter: 355 deg within the small roll coupling of the slerp
    assert min(head[1], 360.0 - head[1]) == pytest.approx(0.0, abs=0.1)
    assert head[0] == pytest.approx(355.0, abs=0.1)
    assert out["roll_deg"].to_numpy()[1] == pytest.approx(5.0, abs=0.1)


def test_slerp_matches_constant_rate_rotation():
    # rotation at a constant body rate: slerp between the ends reproduces the intermediate attitudes exactly
    from fgnav.rotations import exp_so3

    R0 = euler_to_R(0.1, -0.2, 2.0)
    w = np.array([0.3, -0.5, 1.1])
    taus = np.linspace(0.0, 1.0, 11)
    q0 = quat_from_euler(*R_to_euler(R0))
    q1 = quat_from_euler(*R_to_euler(R0 @ exp_so3(w)))
    q = quat_slerp(np.tile(q0, (11, 1)), np.tile(q1, (11, 1)), taus)
    want = np.stack([R0 @ exp_so3(tt * w) for tt in taus])
    np.testing.assert_allclose(quat_to_R(q), want, atol=1e-12)


def test_epochs_outside_the_truth_span_or_in_a_truth_gap_are_not_evaluated():
    truth = circle_truth(rate_hz=1.0, duration_s=100.0)
    t = truth[S.T].to_numpy()
    gappy = truth.loc[(t < T0_S + 40.0) | (t > T0_S + 60.0)].reset_index(drop=True)  # a 21 s gap
    t_sol = T0_S + np.arange(-10.0, 110.0 + 1e-9, 0.5)
    traj = interpolate_truth(truth, np.clip(t_sol, t[0], t[-1]))
    traj[S.T] = t_sol
    err = compute_errors(traj, gappy)
    te = err[S.T].to_numpy() - T0_S
    want = t_sol - T0_S
    want = want[(want >= 0.0) & (want <= 100.0) & ~((want > 39.0) & (want < 61.0))]
    np.testing.assert_array_equal(te, want)
    # inside the span the solution follows the true track, so the interpolated reference agrees to mm
    assert np.nanmax(np.abs(err[["north_m", "east_m"]].to_numpy())) < 0.01
    # with a larger threshold the gap is bridged
    assert len(compute_errors(traj, gappy, max_gap_s=30.0)) > len(err)


def test_resampling_weighs_time_not_epochs():
    # 100 Hz for 11 s with a 1 m north error, then 1 Hz for 11 s with 3 m: at 1 Hz both get 11 epochs
    t_fast = T0_S + np.arange(0.0, 10.995, 0.01)
    t_slow = T0_S + np.arange(11.0, 21.5, 1.0)
    t = np.concatenate([t_fast, t_slow])
    truth = circle_truth(rate_hz=100.0, duration_s=22.0)
    traj = interpolate_truth(truth, t)
    north = np.where(t < T0_S + 11.0, 1.0, 3.0)
    traj = offset_positions(traj, np.stack([north, 0 * north, 0 * north], axis=1))
    sol = make_solution(traj)
    data = make_dataset(truth)
    m1 = evaluate(sol, data, EvaluationConfig(rate_hz=1.0))["errors"]["all"]
    assert m1["n_epochs"] == 22
    assert m1["north_m"]["mean"] == pytest.approx(2.0, abs=ATOL_POS_M)
    m0 = evaluate(sol, data, EVERY_EPOCH)["errors"]["all"]
    assert m0["north_m"]["mean"] == pytest.approx((1.0 * len(t_fast) + 3.0 * len(t_slow)) / len(t), abs=ATOL_POS_M)


def test_resample_indices_pick_nearest_epochs_and_skip_gaps():
    t = np.array([0.02, 0.49, 0.97, 1.6, 5.01, 5.9, 7.0])
    idx = resample_indices(t, 1.0)
    # grid 1..7 s: 1 -> 0.97, 2 -> 1.6 (0.4 s away, within half a period), 3 and 4 -> none (solution gap),
    # 5 -> 5.01, 6 -> 5.9, 7 -> 7.0
    np.testing.assert_array_equal(t[idx], [0.97, 1.6, 5.01, 5.9, 7.0])
    assert np.array_equal(resample_indices(t, 0.0), np.arange(t.size))


# --- lever arms ------------------------------------------------------------------------------------------------

def _rotating_vehicle(t, lever_b_m):
    """IMU moving on a straight line while the vehicle yaws and rocks; position/velocity of the IMU and of the
    point ``lever_b_m`` (body FRD) from it, attitude and body rate in closed form."""
    tt = t - T0_S
    v_imu = np.array([5.0, 2.0, 0.0])
    pos_imu_ned = tt[:, None] * v_imu
    wz, a_r, a_p, w = 0.3, 0.1, 0.05, 0.5
    roll, pitch, yaw = a_r * np.sin(w * tt), a_p * np.cos(w * tt), wz * tt
    droll, dpitch, dyaw = a_r * w * np.cos(w * tt), -a_p * w * np.sin(w * tt), np.full_like(tt, wz)
    # body rate from z-y-x Euler rates (Groves 2013 eq. 2.56 inverse)
    omega_b = np.stack([droll - dyaw * np.sin(pitch),
                        dpitch * np.cos(roll) + dyaw * np.sin(roll) * np.cos(pitch),
                        -dpitch * np.sin(roll) + dyaw * np.cos(roll) * np.cos(pitch)], axis=1)
    R = euler_to_R(roll, pitch, yaw)
    pos_pt_ned = pos_imu_ned + R @ lever_b_m
    vel_pt_ned = v_imu + np.einsum("nij,nj->ni", R, np.cross(omega_b, lever_b_m))
    return pos_imu_ned, v_imu, pos_pt_ned, vel_pt_ned, np.stack([roll, pitch, yaw], axis=1)


def _frame(t, pos_ned, vel_ned, att_rad):
    lat, lon, h = ecef_to_lla(ned_to_ecef(pos_ned, ANCHOR))
    vel = np.broadcast_to(vel_ned, pos_ned.shape)
    return pd.DataFrame({S.T: t, S.LAT: lat / DEG, S.LON: lon / DEG, S.H: h, "vel_north_mps": vel[:, 0],
                         "vel_east_mps": vel[:, 1], "vel_up_mps": -vel[:, 2], "roll_deg": att_rad[:, 0] / DEG,
                         "pitch_deg": att_rad[:, 1] / DEG, "heading_deg": np.mod(att_rad[:, 2] / DEG, 360.0)})


def test_truth_lever_arm_is_removed_with_a_rotating_attitude():
    lever = np.array([1.5, -0.5, -1.0])  # truth point relative to the IMU, body FRD [m]
    t_tr = T0_S + np.arange(0.0, 60.0 + 1e-9, 0.02)
    _, _, p_pt, v_pt, att = _rotating_vehicle(t_tr, lever)
    truth = _frame(t_tr, p_pt, v_pt, att)
    t_sol = T0_S + 0.013 + np.arange(0.0, 59.9, 0.01)
    p_imu, v_imu, _, _, att_s = _rotating_vehicle(t_sol, lever)
    sol = make_solution(_frame(t_sol, p_imu, v_imu, att_s))
    err = compute_errors(sol.traj, truth, truth_lever_arm_b_m=lever)
    assert err.attrs["lever_arm_applied"]
    assert np.max(np.abs(err[["north_m", "east_m", "up_m"]].to_numpy())) < ATOL_INTERP_M
    assert np.max(np.abs(err[["vel_north_mps", "vel_east_mps", "vel_up_mps"]].to_numpy())) < ATOL_LEVER_VEL_MPS
    assert np.max(np.abs(err[["roll_deg", "pitch_deg", "heading_deg"]].to_numpy())) < 1e-3
    # without the lever arm the difference is the rotated lever itself (so the test above can fail)
    raw = compute_errors(sol.traj, truth)
    assert np.median(np.hypot(raw["north_m"], raw["east_m"])) > 1.0
    assert np.max(np.abs(raw["vel_north_mps"])) > 0.1


def test_antenna_point_solution_is_compared_with_the_antenna_reference():
    l_truth = np.array([0.2, 0.0, 0.3])
    l_ant = np.array([-0.8, 0.4, -1.2])
    t_tr = T0_S + np.arange(0.0, 30.0 + 1e-9, 0.02)
    _, _, p_pt, v_pt, att = _rotating_vehicle(t_tr, l_truth)
    truth = _frame(t_tr, p_pt, v_pt, att)
    t_sol = T0_S + np.arange(0.5, 29.5, 1.0)
    _, _, p_ant, v_ant, _ = _rotating_vehicle(t_sol, l_ant)
    traj = _frame(t_sol, p_ant, v_ant, att[:1].repeat(t_sol.size, 0) * np.nan)
    err = compute_errors(traj, truth, truth_lever_arm_b_m=l_truth, point="antenna", antenna_lever_arm_b_m=l_ant)
    assert err.attrs["point"] == "antenna"
    assert np.max(np.abs(err[["north_m", "east_m", "up_m"]].to_numpy())) < ATOL_INTERP_M
    assert np.max(np.abs(err[["vel_north_mps", "vel_east_mps", "vel_up_mps"]].to_numpy())) < ATOL_LEVER_VEL_MPS
    assert err["roll_deg"].isna().all()


def test_lever_arm_without_truth_attitude_warns_and_compares_at_the_truth_point():
    truth = circle_truth(duration_s=20.0).drop(columns=["roll_deg", "pitch_deg", "heading_deg"])
    sol = make_solution(truth)
    with pytest.warns(EvaluationWarning, match="no attitude"):
        err = compute_errors(sol.traj, truth, truth_lever_arm_b_m=[1.0, 0.0, 0.0])
    assert not err.attrs["lever_arm_applied"]
    np.testing.assert_allclose(err["north_m"], 0.0, atol=ATOL_POS_M)


def test_unknown_antenna_lever_arm_warns_and_uses_the_imu_point():
    truth = circle_truth(duration_s=20.0)
    with pytest.warns(EvaluationWarning, match="antenna lever arm unknown"):
        err = compute_errors(make_solution(truth).traj, truth, point="antenna")
    assert err.attrs["point"] == "imu"


# --- outages and consistency -----------------------------------------------------------------------------------

def _error_frame(t, north, east=None, up=None, sig=None):
    n = len(t)
    df = pd.DataFrame({S.T: t, "north_m": north, "east_m": np.zeros(n) if east is None else east,
                       "up_m": np.zeros(n) if up is None else up})
    for c in QUANTITIES[3:]:
        df[c] = np.nan
    for c in [*S.POS_SIGMA, *S.VEL_SIGMA, *S.ATT_SIGMA]:
        df[c] = np.nan
    return df


def test_per_outage_maxima_on_a_constructed_error_series():
    t = np.arange(0.0, 1000.0, 0.1)
    outages = [(100.0, 160.0), (300.0, 360.0), (500.0, 530.0), (2000.0, 2060.0)]
    growth = [0.002, 0.005, 0.01]  # horizontal error k (t - t0)^2 inside outage i, 0.1 m outside
    north = np.full(t.size, 0.1)
    for (a, b), k in zip(outages, growth):
        sel = (t >= a) & (t < b)
        north[sel] = k * (t[sel] - a) ** 2
    om = outage_metrics(_error_frame(t, 0.6 * north, 0.8 * north), outages)
    last = [159.9 - 100.0, 359.9 - 300.0, 529.9 - 500.0]  # last epoch before each end (end excluded)
    want = np.array([k * d**2 for k, d in zip(growth, last)])
    got = [o["max_horizontal_m"] for o in om["per_outage"]]
    np.testing.assert_allclose(got[:3], want, rtol=1e-9)
    assert got[3] is None and om["per_outage"][3]["n_epochs"] == 0  # beyond the data
    assert om["count"] == 4 and om["n_evaluated"] == 3
    assert om["mean_max_horizontal_m"] == pytest.approx(want.mean(), rel=1e-9)
    assert om["rms_max_horizontal_m"] == pytest.approx(np.sqrt(np.mean(want**2)), rel=1e-9)
    assert om["worst_max_horizontal_m"] == pytest.approx(want.max(), rel=1e-9)


def test_outage_maxima_use_every_solution_epoch_not_the_resampled_grid():
    # error grows during the outage; at 1 Hz evaluation the last 0.9 s would be missed
    truth = circle_truth(rate_hz=10.0, duration_s=120.0)
    t = truth[S.T].to_numpy()
    a, b = T0_S + 30.0, T0_S + 60.0
    north = np.where((t >= a) & (t < b), 0.01 * (t - a) ** 2, 0.0)
    sol = make_solution(offset_positions(truth, np.stack([north, 0 * north, 0 * north], axis=1)))
    m = evaluate(sol, make_dataset(truth, outages=[(a, b)]), EvaluationConfig(rate_hz=1.0))
    assert m["outages"]["per_outage"][0]["max_horizontal_m"] == pytest.approx(0.01 * 29.9**2, rel=1e-6)
    assert m["errors"]["all"]["horizontal_m"]["max"] == pytest.approx(0.01 * 29.0**2, rel=1e-6)


def test_nees_and_normalised_rms_of_consistent_gaussian_errors_are_one():
    rng = np.random.default_rng(2024)
    n = 20000
    t = np.arange(n, dtype=float)
    sig = rng.uniform(0.2, 3.0, size=(n, 3))
    e = rng.normal(size=(n, 3)) * sig
    df = _error_frame(t, e[:, 0], e[:, 1], e[:, 2])
    df[S.POS_SIGMA] = sig
    c = consistency_metrics(df)
    # mean of n·3 chi-square(1)/3 values: std sqrt(2/(3n)); rms of n N(0,1): std ≈ sqrt(1/(2n))
    tol_nees = 5.0 * np.sqrt(2.0 / (3.0 * n))
    tol_rms = 5.0 * np.sqrt(1.0 / (2.0 * n))
    assert c["nees_per_dof"]["position"] == pytest.approx(1.0, abs=tol_nees)
    for q in ("north_m", "east_m", "up_m"):
        assert c["rms_normalized"][q] == pytest.approx(1.0, abs=tol_rms)
    assert c["nees_per_dof"]["velocity"] is None and c["rms_normalized"]["roll_deg"] is None
    # sigmas twice too large: NEES 1/4
    df[S.POS_SIGMA] = 2.0 * sig
    assert consistency_metrics(df)["nees_per_dof"]["position"] == pytest.approx(0.25, abs=tol_nees / 4.0)


def test_consistency_end_to_end_through_the_alignment():
    rng = np.random.default_rng(7)
    truth = circle_truth(rate_hz=10.0, duration_s=299.9)
    n = len(truth)
    sig = np.array([0.5, 0.7, 1.5])
    off_nu = rng.normal(size=(n, 3)) * sig  # north, east, up
    traj = offset_positions(truth, off_nu * [1.0, 1.0, -1.0])
    traj[S.POS_SIGMA] = sig
    m = evaluate(make_solution(traj), make_dataset(truth), EVERY_EPOCH)
    assert m["consistency"]["all"]["nees_per_dof"]["position"] == pytest.approx(1.0, abs=5 * np.sqrt(2 / (3 * n)))


# --- sections and metrics.json ---------------------------------------------------------------------------------

def test_sections_on_the_display_clock_and_converged_after_alignment():
    truth = circle_truth(rate_hz=10.0, duration_s=300.0)
    data = make_dataset(truth, t_display0_s=T0_S - 1000.0)  # display zero 1000 s before the data
    sol = make_solution(truth, alignment_time_s=T0_S + 20.0)
    cfg = EvaluationConfig(sections=[SectionConfig("middle", 1100.0, 1150.0)], converged_after_alignment_s=60.0,
                           rate_hz=1.0)
    m = evaluate(sol, data, cfg)
    assert m["errors"]["middle"]["n_epochs"] == 51
    assert m["errors"]["middle"]["t_start_s"] == pytest.approx(T0_S + 100.0)
    assert m["errors"]["converged"]["t_start_s"] == pytest.approx(T0_S + 80.0)
    assert m["errors"]["converged"]["n_epochs"] == 221
    assert m["errors"]["all"]["n_epochs"] == 301
    assert m["alignment_time_s"] == pytest.approx(T0_S + 20.0)


def _strict_loads(text):
    def bad(token):
        raise ValueError(f"non-standard JSON token {token}")
    return json.loads(text, parse_constant=bad)


def test_metrics_json_of_the_gnss_baseline_has_required_keys_and_no_nan():
    truth = circle_truth(rate_hz=10.0, duration_s=300.0)
    lever = np.array([0.5, 0.0, -1.0])
    data = make_dataset(truth, lever_arm_b_m=lever, outages=[(T0_S + 100.0, T0_S + 160.0)])
    from fgnav.backends.gnss import run as run_gnss

    sol = run_gnss(data, None)
    sol.wall_time_s = float("nan")
    m = evaluate(sol, data, EvaluationConfig(sections=[SectionConfig("s1", 10.0, 50.0)]))
    m2 = _strict_loads(dumps_json(m))
    for k in ("dataset", "backend", "data_duration_s", "wall_time_s", "alignment_time_s", "errors", "outages",
              "consistency"):
        assert k in m2
    assert m2["backend"] == "gnss" and m2["dataset"] == "synthetic"
    assert m2["wall_time_s"] is None
    assert m2["data_duration_s"] == pytest.approx(300.0)
    assert set(m2["errors"]) == {"all", "converged", "s1"}
    for sec in m2["errors"].values():
        for q in QUANTITIES:
            assert set(sec[q]) == {"mean", "std", "rms"}
        assert set(sec["horizontal_m"]) == {"rms", "p50", "p95", "max"}
        for k in ("rms_3d_m", "n_epochs", "t_start_s", "t_end_s"):
            assert k in sec
    a = m2["errors"]["all"]
    assert a["roll_deg"] == {"mean": None, "std": None, "rms": None}
    assert a["vel_north_mps"]["rms"] is None
    # GNSS fixes are the IMU truth; the antenna reference is 1 m above and 0.5 m ahead: error = -R_ned_b l
    assert m2["reference_point"] == "antenna"
    assert a["up_m"]["mean"] == pytest.approx(-1.0, abs=0.05)
    assert a["horizontal_m"]["rms"] == pytest.approx(0.5, abs=0.05)
    o = m2["outages"]
    assert o["per_outage"][0]["max_horizontal_m"] is None  # the raw fixes have no epoch inside the outage
    for k in ("mean_max_horizontal_m", "rms_max_horizontal_m", "worst_max_horizontal_m"):
        assert k in o
    for k in ("t_start_s", "t_end_s", "max_horizontal_m"):
        assert k in o["per_outage"][0]


def test_no_outage_key_without_outages_and_null_stats_without_truth():
    truth = circle_truth(duration_s=30.0)
    m = evaluate(make_solution(truth), make_dataset(truth), EVERY_EPOCH)
    assert "outages" not in m
    data = make_dataset(truth)
    data.truth = None
    with pytest.warns(EvaluationWarning, match="no reference"):
        m = evaluate(make_solution(truth), data, EVERY_EPOCH)
    assert m["errors"]["all"]["north_m"]["rms"] is None and m["errors"]["all"]["n_epochs"] == 0
    _strict_loads(dumps_json(m))


def test_metrics_from_errors_section_bounds_are_inclusive():
    t = np.arange(0.0, 10.0 + 1e-9, 1.0)
    df = _error_frame(t, t.copy())
    m = metrics_from_errors(df, {"all": (0.0, 10.0), "x": (2.0, 4.0)})
    assert m["errors"]["x"]["n_epochs"] == 3
    assert m["errors"]["x"]["north_m"]["mean"] == pytest.approx(3.0)


# --- tables ----------------------------------------------------------------------------------------------------

def test_tables_show_the_numbers_of_the_metrics():
    truth = circle_truth(duration_s=120.0)
    data = make_dataset(truth, outages=[(T0_S + 30.0, T0_S + 40.0)])
    m = evaluate(make_solution(offset_positions(truth, [1.234, 0.0, 0.0])), data, EVERY_EPOCH)
    md = section_table_markdown(m)
    north_rows = [ln for ln in md.splitlines() if ln.startswith("| North (m)")]
    assert len(north_rows) == 2  # all and converged
    assert all("1.234" in r for r in north_rows)
    assert "Heading (deg)" in md and "GNSS outages" in md
    comp = comparison_table_markdown({"ekf": m, "other": m})
    lines = [ln for ln in comp.splitlines() if ln.startswith("| ekf") or ln.startswith("| other")]
    assert len(lines) == 2 and all("1.234" in ln for ln in lines)
    out = outage_table_markdown({"ekf": m})
    assert "30.0" in out and "1.234" in out


def test_dataset_sections_are_on_the_data_clock_and_unknown_alignment_starts_converged_at_the_first_epoch():
    truth = circle_truth(rate_hz=10.0, duration_s=200.0)
    data = make_dataset(truth, t_display0_s=T0_S - 500.0, sections={"hill": (T0_S + 10.0, T0_S + 19.0)})
    m = evaluate(make_solution(truth), data, EvaluationConfig(rate_hz=1.0, converged_after_alignment_s=60.0))
    assert m["alignment_time_s"] is None
    assert m["errors"]["hill"]["n_epochs"] == 10
    assert m["errors"]["converged"]["t_start_s"] == pytest.approx(T0_S + 60.0)
    assert m["sections"]["hill"] == {"t_start_s": T0_S + 10.0, "t_end_s": T0_S + 19.0}
