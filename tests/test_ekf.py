"""The ekf / ekf-rts backends on simulated drives (fgnav.sim): exactness, consistency, outages, gating, RTS."""

from __future__ import annotations

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends import get_backend
from fgnav.backends.ekf import filter_and_smoother, run, run_rts
from fgnav.config import Config, replace
from fgnav.constants import DEG
from fgnav.frames import R_ned_ecef, lla_to_ecef
from fgnav.rotations import wrap_180
from fgnav.sim import gnss as simg
from fgnav.sim import imu as simi
from fgnav.sim import trajectory as simt

from test_ekf_support import ANCHOR, make_dataset, short_drive

ATOL_EXACT_POS_M = 0.01            # issue target: < 1 cm with GNSS, noise-free
ATOL_EXACT_ATT_DEG = 0.001         # issue target: < 0.001 deg
ATOL_FREE_INERTIAL_M = 0.05        # issue target: < 5 cm after 300 s without GNSS from a converged state
NEES_BOUNDS = (0.5, 2.0)           # issue target, per degree of freedom
RMS_NORM_BOUNDS = (0.5, 1.5)       # issue target, rms(error / sigma) per axis
CONVERGE_S = 60.0                  # evaluation from alignment + 60 s (as the real-data targets)


def _cfg(noise=None, **sections) -> Config:
    """Config for simulated data: exact GNSS sigmas pass, constraints as given."""
    cfg = Config()
    if noise is not None:
        cfg = replace(cfg, imu=noise)
    gnss = replace(cfg.aiding.gnss, pos_sigma_floor_m=0.01, vel_sigma_floor_mps=0.01)
    cfg = replace(cfg, aiding=replace(cfg.aiding, gnss=gnss))
    for name, changes in sections.items():
        if name in ("gnss", "constraints", "policy"):
            cfg = replace(cfg, aiding=replace(cfg.aiding, **{name: replace(getattr(cfg.aiding, name), **changes)}))
        else:
            cfg = replace(cfg, **{name: replace(getattr(cfg, name), **changes)})
    return cfg


def _errors(sol, traj, t_from=-np.inf, t_to=np.inf):
    """(t, pos err NED (n, 3), vel err NED, att err deg (n, 3), pos/vel/att sigmas) against the trajectory."""
    df = sol.traj
    t = df[S.T].to_numpy()
    sel = (t >= t_from) & (t <= t_to)
    df, t = df.loc[sel], t[sel]
    tr = traj.truth(t)
    lat_t, lon_t = tr[S.LAT].to_numpy() * DEG, tr[S.LON].to_numpy() * DEG
    d = lla_to_ecef(df[S.LAT].to_numpy() * DEG, df[S.LON].to_numpy() * DEG, df[S.H].to_numpy()) - \
        lla_to_ecef(lat_t, lon_t, tr[S.H].to_numpy())
    e_pos = np.einsum("nij,nj->ni", R_ned_ecef(lat_t, lon_t), d)
    e_vel = (df[S.VEL].to_numpy() - tr[S.VEL].to_numpy()) * np.array([1, 1, -1])
    e_att = wrap_180(df[S.ATT].to_numpy() - tr[S.ATT].to_numpy())
    sig = [df[S.POS_SIGMA].to_numpy(), df[S.VEL_SIGMA].to_numpy(), df[S.ATT_SIGMA].to_numpy()]
    return t, e_pos, e_vel, e_att, sig


# --- exactness -----------------------------------------------------------------------------------------------

NOISE_FREE = simi.PERFECT.to_noise_config()


@pytest.fixture(scope="module")
def noise_free_drive():
    traj = short_drive(420.0)
    ds, _ = make_dataset(traj, simi.PERFECT, simg.PERFECT, seed=11)
    return traj, ds


def test_noise_free_exactness_with_gnss(noise_free_drive):
    traj, ds = noise_free_drive
    sol = run(ds, _cfg(NOISE_FREE), progress=False)
    t, ep, ev, ea, _ = _errors(sol, traj, sol.alignment_time_s + CONVERGE_S)
    assert t.size > 200
    assert np.abs(ep).max() < ATOL_EXACT_POS_M
    assert np.abs(ea).max() < ATOL_EXACT_ATT_DEG
    assert sol.info["rejected_counts"] == {}


def test_noise_free_free_inertial_300_s(noise_free_drive):
    """From a GNSS-converged state, 300 s of pure inertial navigation (no constraints) stays within 5 cm."""
    traj, ds = noise_free_drive
    t_out = ds.gnss[S.T].iloc[100]
    ds.outages = [(float(t_out), float(t_out) + 300.0)]
    try:
        cfg = _cfg(NOISE_FREE, constraints=dict(policy="off", zupt=False))
        sol = run(ds, cfg, progress=False)
    finally:
        ds.outages = []
    t, ep, *_ = _errors(sol, traj, t_out, t_out + 300.0)
    assert t[-1] - t[0] > 295.0
    assert np.linalg.norm(ep, axis=1).max() < ATOL_FREE_INERTIAL_M


def test_backend_registry_finds_ekf():
    # the catalogue's callable is the backend's run with the position sigmas' consider term (fgnav.backends.consider)
    assert get_backend("ekf").__wrapped__ is run and get_backend("ekf-rts").__wrapped__ is run_rts


# --- consistency ---------------------------------------------------------------------------------------------

MATCHED_IMU = simi.grade("hg4930").replace(gyro_misalign_sigma_rad=0.0, acc_misalign_sigma_rad=0.0,
                                            gyro_sf_sigma=0.0, acc_sf_sigma=0.0, name="hg4930-matched")
WHITE_GNSS = simg.GnssErrorModel(name="white", white_sigma_h_m=0.3, white_sigma_u_m=0.6, vel_sigma_h_mps=0.03,
                                 vel_sigma_u_mps=0.06)
N_SEEDS = 20


@pytest.fixture(scope="module")
def consistency_runs():
    traj = short_drive(150.0, static_s=20.0)
    cfg = _cfg(MATCHED_IMU.to_noise_config(), constraints=dict(policy="off"))
    out = []
    for seed in range(N_SEEDS):
        ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=100 + seed)
        sol = run(ds, cfg, progress=False)
        out.append(_errors(sol, traj, sol.alignment_time_s + 30.0))
    return out


def test_consistency_nees_over_seeds(consistency_runs):
    for g in range(3):  # position, velocity, attitude
        nees = np.mean([np.mean(np.sum((r[1 + g] / r[4][g]) ** 2, axis=1)) / 3.0 for r in consistency_runs])
        assert NEES_BOUNDS[0] <= nees <= NEES_BOUNDS[1], f"group {g}: NEES/dof {nees:.2f}"


def test_consistency_rms_normalised_error_per_axis(consistency_runs):
    for g in range(3):
        z = np.concatenate([r[1 + g] / r[4][g] for r in consistency_runs])
        rms = np.sqrt(np.mean(z**2, axis=0))
        assert np.all((rms >= RMS_NORM_BOUNDS[0]) & (rms <= RMS_NORM_BOUNDS[1])), f"group {g}: {rms}"


# --- constraints in outages -----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def outage_drive():
    segs = [simt.Stop(30.0), simt.Straight(15.0, 12.0), simt.Straight(60.0), simt.Turn(90.0, 10.0),
            simt.Straight(20.0), simt.Stop(15.0), simt.Straight(10.0, 10.0), simt.Turn(-60.0, 8.0),
            simt.Straight(30.0), simt.Turn(45.0, 6.0), simt.Straight(20.0)]
    traj = simt.from_segments(segs, ANCHOR, t_start_s=500.0, heading0_deg=75.0)
    # a MEMS-grade IMU (white noise and Gauss-Markov bias 10x the HG4930's) so that 60 s of outage drift
    imu_model = MATCHED_IMU.replace(gyro_wn_radps_rthz=0.3 * DEG / 60, acc_wn_mps2_rthz=0.1 / 60,
                                    gyro_bias_instability_radps=10 * DEG / 3600, acc_bias_instability_mps2=2.5e-3,
                                    bias_tau_s=300.0, gyro_turn_on_sigma_radps=0.0, acc_turn_on_sigma_mps2=0.0,
                                    name="mems")
    ds, _ = make_dataset(traj, imu_model, WHITE_GNSS, seed=7)
    outage = (640.0, 700.0)   # contains the 90 deg turn, the 15 s stop and a restart
    ds.outages = [outage]
    return traj, ds, outage, imu_model.to_noise_config()


def _max_h(sol, traj, outage):
    _, ep, *_ = _errors(sol, traj, *outage)
    return float(np.hypot(ep[:, 0], ep[:, 1]).max())


def test_nhc_and_zupt_reduce_outage_drift(outage_drive):
    traj, ds, outage, noise = outage_drive
    base = dict(policy="thesis")
    e_free = _max_h(run(ds, _cfg(noise, constraints=dict(base, nhc=False, zupt=False)), progress=False),
                    traj, outage)
    e_zupt = _max_h(run(ds, _cfg(noise, constraints=dict(base, nhc=False, zupt=True)), progress=False),
                    traj, outage)
    sol_nhc = run(ds, _cfg(noise, constraints=dict(base, nhc=True, zupt=True)), progress=False)
    e_nhc = _max_h(sol_nhc, traj, outage)
    assert e_zupt < 0.8 * e_free, (e_free, e_zupt)
    assert e_nhc < 0.8 * e_zupt, (e_zupt, e_nhc)
    counts = sol_nhc.info["update_counts"]
    assert counts.get("nhc_accepted", 0) > 20 and counts.get("zupt_imu_still_accepted", 0) > 5
    assert sol_nhc.info["constraint_policy"] == "thesis"


def test_rts_smoother_beats_filter_in_outage(outage_drive):
    traj, ds, outage, noise = outage_drive
    cfg = _cfg(noise, constraints=dict(policy="off", zupt=False))
    fw, sm = filter_and_smoother(ds, cfg, progress=False)
    assert sm.backend == "ekf-rts" and fw.backend == "ekf"
    _, ep_s, *_, sig_s = _errors(sm, traj, *outage)
    _, ep_f, *_, sig_f = _errors(fw, traj, *outage)
    rms_s = np.sqrt(np.mean(np.sum(ep_s[:, :2] ** 2, axis=1)))
    rms_f = np.sqrt(np.mean(np.sum(ep_f[:, :2] ** 2, axis=1)))
    assert rms_s < 0.5 * rms_f, (rms_s, rms_f)
    assert np.all(sig_s[0] <= sig_f[0] + 1e-9)
    # the smoothed errors are consistent with the smoothed sigmas (horizontal, within the outage)
    z = ep_s[:, :2] / sig_s[0][:, :2]
    assert np.sqrt(np.mean(z**2)) < 3.0


# --- gating --------------------------------------------------------------------------------------------------

def test_gating_rejects_injected_100_m_outliers():
    traj = short_drive(200.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=21)
    rng = np.random.default_rng(5)
    rows = np.sort(rng.choice(np.arange(60, len(ds.gnss) - 5), size=8, replace=False))
    g = ds.gnss.copy()
    for k in rows:
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        d_ned = 100.0 * direction
        lat = g.loc[k, S.LAT] * DEG
        g.loc[k, S.LAT] += d_ned[0] / 6.37e6 / DEG
        g.loc[k, S.LON] += d_ned[1] / (6.37e6 * np.cos(lat)) / DEG
        g.loc[k, S.H] -= d_ned[2]
    ds.gnss = g
    sol = run(ds, _cfg(MATCHED_IMU.to_noise_config(), constraints=dict(policy="off")), progress=False)
    assert sol.info["rejected_counts"].get("gnss_pos", 0) == len(rows)
    inn = sol.innovations
    rej_t = np.unique(inn.loc[(inn["kind"] == "gnss_pos") & ~inn["accepted"], S.T].to_numpy())
    np.testing.assert_allclose(rej_t, ds.gnss[S.T].to_numpy()[rows])
    _, ep, *_ = _errors(sol, traj, sol.alignment_time_s + 30.0)
    assert np.abs(ep).max() < 3.0


# --- installation estimation, output options --------------------------------------------------------------------

def test_lever_arm_estimated_from_unknown():
    traj = short_drive(300.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=31)
    lever_true = ds.lever_arm_b_m.copy()
    ds.lever_arm_b_m = None
    cfg = _cfg(MATCHED_IMU.to_noise_config(), gnss=dict(estimate_lever_arm=True, lever_arm_sigma_m=1.0))
    sol = run(ds, cfg, progress=False)
    est = np.array(sol.info["lever_arm_estimated_b_m"])
    sig = np.array(sol.info["lever_arm_sigma_b_m"])
    assert sol.info["lever_arm_source"].startswith("default zero")
    assert "lever_arm" in sol.info["estimated_installation"]
    assert np.all(np.abs(est - lever_true) < np.maximum(4 * sig, 0.05)), (est, lever_true, sig)
    # horizontal components are observable in turns; the vertical one only through pitch/roll changes
    assert np.all(sig[:2] < 0.1)
    assert np.all(np.abs(est[:2] - lever_true[:2]) < 0.1)


@pytest.mark.parametrize("n_states", [21, 27])
def test_larger_state_models_run_and_stay_accurate(n_states):
    traj = short_drive(200.0)
    ds, _ = make_dataset(traj, simi.grade("hg4930"), WHITE_GNSS, seed=41)
    sol = run(ds, _cfg(simi.grade("hg4930").to_noise_config(), ekf=dict(n_states=n_states)), progress=False)
    assert sol.info["n_states"] == n_states
    _, ep, ev, ea, _ = _errors(sol, traj, sol.alignment_time_s + 30.0)
    assert np.sqrt(np.mean(ep[:, :2] ** 2)) < 0.5
    assert np.abs(ea[:, :2]).max() < 0.1


def test_imu_rate_output():
    traj = short_drive(120.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=51)
    sol = run(ds, _cfg(MATCHED_IMU.to_noise_config(), ekf=dict(output="imu")), progress=False)
    t_imu = ds.imu[S.T].to_numpy()
    n_expected = int(np.sum(t_imu > sol.alignment_time_s + 1e-9))
    assert len(sol.traj) == n_expected
    assert np.all(np.isfinite(sol.traj[S.POS_SIGMA].to_numpy()))
    S_cols = list(sol.traj.columns[: len(S.SOLUTION_COLUMNS)])
    assert S_cols == S.SOLUTION_COLUMNS


def test_stop_request_gives_partial_solution_and_info_is_json():
    from fgnav import runctl
    from fgnav.util import json_clean
    traj = short_drive(120.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=52)
    cfg = _cfg(MATCHED_IMU.to_noise_config())
    full = run(ds, cfg, progress=False)
    json_clean(full.info)            # raises TypeError for anything JSON cannot hold
    assert full.info["final_P_min_eigenvalue"] > 0
    assert "partial" not in full.info
    runctl.request_stop()
    try:
        part = run(ds, cfg, progress=False)
    finally:
        runctl.clear_stop()
    assert part.info["partial"] is True and len(part.traj) < len(full.traj)


def test_grouped_covariance_steps_match_per_sample_propagation():
    """ekf.cov_interval_s > 0 (mean F, second-order Φ over ~20 ms) gives the same sigmas and states within 2 %."""
    traj = short_drive(150.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=53)
    a = run(ds, _cfg(MATCHED_IMU.to_noise_config()), progress=False)
    b = run(ds, _cfg(MATCHED_IMU.to_noise_config(), ekf=dict(cov_interval_s=0.02)), progress=False)
    cols = S.POS_SIGMA + S.VEL_SIGMA + S.ATT_SIGMA
    np.testing.assert_allclose(b.traj[cols].to_numpy(), a.traj[cols].to_numpy(), rtol=0.02)
    _, ea, *_ = _errors(a, traj, a.alignment_time_s + 30.0)
    _, eb, *_ = _errors(b, traj, b.alignment_time_s + 30.0)
    np.testing.assert_allclose(eb, ea, atol=0.02)   # [m]


def test_recovers_after_a_run_of_rejected_fixes():
    """A persistent 30 m jump of the fixes is rejected aiding.policy.readmit_after times, then the filter resets
    onto it."""
    traj = short_drive(200.0)
    ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=22)
    g = ds.gnss.copy()
    t_jump = float(g[S.T].iloc[100])
    after = g[S.T].to_numpy() >= t_jump
    lat = np.deg2rad(g.loc[after, S.LAT].to_numpy())
    g.loc[after, S.LON] += np.rad2deg(30.0 / (6.378e6 * np.cos(lat)))
    ds.gnss = g
    cfg = _cfg(MATCHED_IMU.to_noise_config(), constraints=dict(policy="off"))
    sol = run(ds, cfg, progress=False)
    counts = sol.info["update_counts"]
    n_reset = cfg.aiding.policy.readmit_after
    assert counts["gnss_pos_rejected"] >= n_reset and counts["gnss_pos_readmitted"] >= 1
    _, ep, *_ = _errors(sol, traj, t_jump + n_reset + 20.0)
    np.testing.assert_allclose(ep[:, 1], 30.0, atol=1.0)     # east error = the jump: the filter follows the fixes
