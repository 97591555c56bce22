"""ekf: mounting-angle estimation through the NHC, height constraint, external heading and the zero angular-rate
update on simulated drives."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends.ekf import run
from fgnav.config import Config
from fgnav.constants import DEG
from fgnav.rotations import R_to_euler, euler_to_R, wrap_pi

from test_ekf import MATCHED_IMU, WHITE_GNSS, _cfg, _errors
from test_ekf_support import ANCHOR, make_dataset, short_drive

ATOL_MOUNT_DEG = 0.15       # yaw/pitch mounting recovered through the NHC over a 300 s drive


def test_mounting_angles_estimated_through_nhc():
    traj = short_drive(300.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=61)
    # re-mount the IMU: body b = vehicle v rotated by R_v_b (roll 0, pitch -1 deg, yaw 2 deg)
    R_v_b = euler_to_R(0.0, -1.0 * DEG, 2.0 * DEG)
    imu = ds.imu.copy()
    imu[S.GYRO] = imu[S.GYRO].to_numpy() @ R_v_b          # ω_b = R_b_v ω_v  (row form: ω_vᵀ R_v_b)
    imu[S.ACC] = imu[S.ACC].to_numpy() @ R_v_b
    ds.imu = imu
    ds.lever_arm_b_m = R_v_b.T @ ds.lever_arm_b_m
    cfg = _cfg(MATCHED_IMU.to_noise_config(), constraints=dict(policy="always", estimate_mounting=True))
    sol = run(ds, cfg, progress=False)
    rpy = np.array(sol.info["mounting_estimated_rpy_deg"])
    assert sol.info["nhc_forced_for_calibration"] and "mounting" in sol.info["estimated_installation"]
    np.testing.assert_allclose(rpy[1:], [-1.0, 2.0], atol=ATOL_MOUNT_DEG)
    # the solution's attitude is the IMU's: R_n_b = R_n_v R_v_b
    t = sol.traj[S.T].to_numpy()
    sel = t > sol.alignment_time_s + 60
    R_n_b_true = traj.R_ned_b(t[sel]) @ R_v_b
    hd_true = R_to_euler(R_n_b_true)[:, 2]
    d = wrap_pi(sol.traj[S.ATT[2]].to_numpy()[sel] * DEG - hd_true)
    assert np.sqrt(np.mean(d**2)) < 0.05 * DEG


def test_height_constraint_limits_vertical_drift_in_outage():
    traj = short_drive(300.0)
    ds, _ = make_dataset(traj, MATCHED_IMU.replace(acc_bias_instability_mps2=5e-3, bias_tau_s=200.0),
                         WHITE_GNSS, seed=71)
    outage = (1150.0, 1240.0)
    ds.outages = [outage]
    noise = MATCHED_IMU.replace(acc_bias_instability_mps2=5e-3, bias_tau_s=200.0).to_noise_config()
    off = run(ds, _cfg(noise, constraints=dict(policy="thesis", height=False, nhc=False)), progress=False)
    on = run(ds, _cfg(noise, constraints=dict(policy="thesis", height=True, nhc=False)), progress=False)
    # the drive between the outage bounds has no hills, so "height = last updated height" holds
    _, ep_off, *_ = _errors(off, traj, *outage)
    _, ep_on, *_ = _errors(on, traj, *outage)
    assert on.info["update_counts"].get("height_accepted", 0) > 60
    assert np.abs(ep_on[:, 2]).max() < 0.5 * np.abs(ep_off[:, 2]).max()


def test_external_heading_updates_are_used():
    traj = short_drive(200.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=81)
    rng = np.random.default_rng(3)
    g = ds.gnss.copy()
    hd_true = R_to_euler(traj.R_ned_b(g[S.T].to_numpy()))[:, 2] / DEG
    g["heading_deg"] = hd_true + rng.normal(0.0, 0.05, len(g))
    g["sigma_heading_deg"] = 0.05
    ds.gnss = g
    cfg_off = _cfg(MATCHED_IMU.to_noise_config(), constraints=dict(policy="off"))
    cfg_on = _cfg(MATCHED_IMU.to_noise_config(), constraints=dict(policy="off", heading=True))
    off, on = run(ds, cfg_off, progress=False), run(ds, cfg_on, progress=False)
    assert on.info["update_counts"]["heading_accepted"] > 100
    t0 = on.alignment_time_s + 5.0
    e_off = _errors(off, traj, t0, t0 + 30.0)[3][:, 2]
    e_on = _errors(on, traj, t0, t0 + 30.0)[3][:, 2]
    assert np.sqrt(np.mean(e_on**2)) < 0.5 * np.sqrt(np.mean(e_off**2))
    assert on.traj[S.ATT_SIGMA[2]].iloc[-1] < off.traj[S.ATT_SIGMA[2]].iloc[-1]


def test_calibration_pass_keeps_the_thesis_policy():
    traj = short_drive(300.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=62)
    R_v_b = euler_to_R(0.0, 1.0 * DEG, -1.5 * DEG)
    imu = ds.imu.copy()
    imu[S.GYRO] = imu[S.GYRO].to_numpy() @ R_v_b
    imu[S.ACC] = imu[S.ACC].to_numpy() @ R_v_b
    ds.imu = imu
    ds.lever_arm_b_m = R_v_b.T @ ds.lever_arm_b_m
    ds.outages = [(1150.0, 1180.0)]
    cfg = _cfg(MATCHED_IMU.to_noise_config(), constraints=dict(policy="thesis", estimate_mounting=True),
               ekf=dict(installation_calibration="pass"))
    sol = run(ds, cfg, progress=False)
    found = sol.info["installation_calibration_pass"]
    np.testing.assert_allclose(found["mounting_rpy_deg"][1:], [1.0, -1.5], atol=ATOL_MOUNT_DEG)
    assert sol.info["nhc_forced_for_calibration"] is False
    # thesis policy in the second pass: NHC only inside the 30 s outage (1 Hz)
    assert 0 < sol.info["update_counts"]["nhc_accepted"] <= 32


GYRO_Z_BIAS_RADPS = 0.002   # added to the simulated gyro z: 413 deg/h, a consumer MEMS turn-on bias


def test_zaru_estimates_the_gyro_bias_and_holds_the_heading_at_a_stop():
    """At a 60 s stop the ZARU observes the gyro biases (ω̄ − b = ω_ie): the z bias error afterwards is within
    4 σ of the ZARU's information (σ_zaru / √n for n updates), and the heading changes over the stop by no more
    than that bias error times the stop plus 4 σ of the gyro's angle random walk."""
    import fgnav.sim.trajectory as simt  # noqa: PLC0415
    traj = simt.from_segments([simt.Stop(20.0), simt.Straight(15.0, 10.0), simt.Turn(90.0, 10.0),
                               simt.Straight(10.0, 0.0), simt.Stop(60.0)], ANCHOR, t_start_s=1000.0,
                              heading0_deg=30.0)
    ds, info = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=7)
    ds.imu[S.GYRO[2]] += GYRO_Z_BIAS_RADPS
    noise = replace(MATCHED_IMU.to_noise_config(), gyro_turn_on_sigma_deg_per_h=1000.0)
    true_bz_deg_h = (GYRO_Z_BIAS_RADPS + info["gyro_turn_on"][2]) / DEG * 3600.0
    stop_s = 58.0
    out = {}
    for zaru in (False, True):
        cfg = _cfg(noise, alignment=dict(estimate_gyro_bias_from_static=False), constraints=dict(zaru=zaru))
        sol = run(ds, cfg, progress=False)
        t, _, _, e_att, *_ = _errors(sol, traj, t_from=traj.t_end_s - stop_s)
        out[zaru] = (e_att[-1, 2] - e_att[0, 2], sol.info["final_gyro_bias_deg_per_h"][2] - true_bz_deg_h,
                     sol.info["update_counts"].get("zaru_accepted", 0))
    assert out[False][2] == 0
    drift_deg, bias_err_deg_h, n = out[True]
    assert n >= stop_s - 2
    zaru_sigma_deg_h = cfg.aiding.constraints.zaru_sigma_radps / DEG * 3600.0
    assert abs(bias_err_deg_h) < 4.0 * zaru_sigma_deg_h / np.sqrt(n)
    arw_deg = noise.gyro_arw_deg_rthr * np.sqrt(stop_s / 3600.0)
    assert abs(drift_deg) < abs(bias_err_deg_h) * stop_s / 3600.0 + 4.0 * arw_deg
    assert abs(drift_deg) < abs(out[False][0])


#: relative tolerance on the ZARU noise variance: the windows hold whole IMU samples, so T is the window length to
#: one sample (1/100 s of 1-2 s) [-]
RTOL_ZARU_VAR = 0.02


def test_overlapping_zaru_windows_carry_no_extra_information():
    """A stop gives the same gyro-noise information per constraint epoch whatever the still window: windows of T
    seconds at rate f overlap T·f times, so the ZARU's noise variance is max(1, T f) N²/T — N² f for T f ≥ 1 (a 2-s
    window at 1 Hz is not twice as informative as a 1-s window; each sample is used twice)."""
    from fgnav.backends.ekf.filter import _Filter  # noqa: PLC0415
    from test_graph_sim import simulate_drive, truth_initial_state  # noqa: PLC0415
    data = simulate_drive(duration_s=40.0, seed=1, t_static_s=30.0)
    var = {}
    for window_s in (1.0, 2.0, 4.0):
        cfg = Config(aiding=replace(Config().aiding, constraints=replace(
            Config().aiding.constraints, zaru=True, zupt_window_s=window_s, rate_hz=1.0)))
        f = _Filter(data, cfg, truth_initial_state(data, 1000.0), rts=False)
        z = f.zaru(1020.0)
        var[window_s] = z.sigma_radps**2 - cfg.aiding.constraints.zaru_sigma_radps**2
        n_g = f.noise.gyro_wn_radps_rthz
    for window_s in (2.0, 4.0):
        assert var[window_s] == pytest.approx(var[1.0], rel=RTOL_ZARU_VAR)
    assert var[1.0] == pytest.approx(n_g**2 * 1.0, rel=RTOL_ZARU_VAR)
