"""Alignment from unknown heading, stillness detector, epoch stream."""

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.config import Config, ConfigError, replace
from fgnav.constants import DEG
from fgnav.frames import lla_to_ecef
from fgnav.ins.alignment import align
from fgnav.models.measurements import GnssPosMeas, GnssVelMeas, NhcMeas, ZuptMeas
from fgnav.models.stillness import detect_stillness
from fgnav.models.stream import iter_epochs
from fgnav.rotations import R_to_euler, wrap_pi
from fgnav.sim import gnss as simg
from fgnav.sim import imu as simi

from test_ekf_support import make_dataset, short_drive

ATOL_TILT_RAD = 0.01 * DEG          # static coarse tilt with a perfect IMU
ATOL_HEADING_RAD = 0.05 * DEG       # kinematic heading from noise-free GNSS velocity, no sideslip
ATOL_POS_M = 0.01                   # lever arm removed, extrapolated to the IMU time
ATOL_GYRO_BIAS_RADPS = 0.5 * DEG / 3600   # static mean minus Earth rate, noise-free
ATOL_VEL_MPS = 0.01


def _truth_at(ds, t):
    tr = ds.truth
    k = int(np.argmin(np.abs(tr[S.T].to_numpy() - t)))
    assert abs(tr[S.T].iloc[k] - t) < 1e-9
    return tr.iloc[k]


@pytest.mark.parametrize("heading0_deg", [237.0, 12.0])
def test_alignment_from_unknown_heading_noise_free(heading0_deg):
    traj = short_drive(heading0_deg=heading0_deg)
    bias = (30 * DEG / 3600, -50 * DEG / 3600, 20 * DEG / 3600)
    imu_model = simi.PERFECT.replace(gyro_turn_on_mean_radps=bias)
    ds, _ = make_dataset(traj, imu_model, simg.PERFECT, seed=1)
    init = align(ds, Config())
    tr = _truth_at(ds, init.t_s)
    eul = R_to_euler(init.R_ned_b)
    assert abs(wrap_pi(eul[2] - tr[S.ATT[2]] * DEG)) < ATOL_HEADING_RAD
    assert abs(eul[0] - tr[S.ATT[0]] * DEG) < ATOL_TILT_RAD
    assert abs(eul[1] - tr[S.ATT[1]] * DEG) < ATOL_TILT_RAD
    np.testing.assert_allclose(init.gyro_bias_radps, bias, atol=ATOL_GYRO_BIAS_RADPS)
    p = lla_to_ecef(init.lat_rad, init.lon_rad, init.h_m)
    p_true = lla_to_ecef(tr[S.LAT] * DEG, tr[S.LON] * DEG, tr[S.H])
    assert np.linalg.norm(p - p_true) < ATOL_POS_M
    v_true = np.array([tr[S.VEL[0]], tr[S.VEL[1]], -tr[S.VEL[2]]])
    np.testing.assert_allclose(init.vel_ned_mps, v_true, atol=ATOL_VEL_MPS)
    assert init.info["heading_source"].startswith("kinematic")
    assert init.info["tilt_source"] == "static coarse alignment"
    assert "static_period_s" in init.info
    assert np.linalg.norm(np.hypot(*init.vel_ned_mps[:2])) > Config().alignment.min_speed_mps


#: static alignment on a perfect IMU, anchor at 1110 m, 51 deg N (where the J2 + centrifugal plumb line is 0.92
#: arcsec off the ellipsoidal normal) and 27 s of motion at 10 m/s before the alignment epoch (NED turn 9 arcsec)
ATOL_TILT_EXACT_RAD = 0.01 / 3600 * DEG


@pytest.mark.parametrize("heading0_deg", [30.0, 237.0])
def test_static_alignment_tilt_is_exact_on_a_perfect_imu(heading0_deg):
    """The static tilt, carried to the alignment epoch, matches the truth to 0.01 arcsec and the accelerometer
    bias is zero: the tilt is taken against the gravity model's own plumb line and carried across the NED frame's
    turn (both were ~0.5-0.9 arcsec errors before)."""
    from fgnav.sim import trajectory as simt
    # a brisk start (3 s to 10 m/s): the first fix after the stop already shows motion, so the static period
    # (which ends 1 s before that fix) holds no acceleration
    segs = [simt.Stop(30.0), simt.Straight(3.0, 10.0), simt.Straight(40.0)]
    traj = simt.from_segments(segs, (51.0789 * DEG, -114.1339 * DEG, 1110.0), t_start_s=1000.0,
                              heading0_deg=heading0_deg)
    ds, _ = make_dataset(traj, simi.PERFECT, simg.PERFECT, seed=3)
    cfg = replace(Config(), alignment=replace(Config().alignment, t_start_s=1000.0 + 30.0 + 30.0))
    init = align(ds, cfg)
    assert init.info["tilt_source"] == "static coarse alignment"
    R_true = traj.R_ned_b(np.array([init.t_s]))[0]
    from fgnav.rotations import log_so3
    d_theta = log_so3(R_true @ init.R_ned_b.T)
    assert np.all(np.abs(d_theta[:2]) < ATOL_TILT_EXACT_RAD)
    assert np.all(np.abs(init.acc_bias_mps2) < 1e-8)


def test_alignment_overrides_are_honoured():
    ds, _ = make_dataset(short_drive(), simi.PERFECT, simg.PERFECT, seed=2)
    cfg = Config()
    cfg = replace(cfg, alignment=replace(cfg.alignment, heading_deg=10.0, roll_deg=1.0,
                                         gyro_bias_radps=(0.0, 0.0, 1e-5)))
    init = align(ds, cfg)
    eul = R_to_euler(init.R_ned_b) / DEG
    assert eul[2] == pytest.approx(10.0, abs=1e-9)
    assert eul[0] == pytest.approx(1.0, abs=1e-9)
    np.testing.assert_allclose(init.gyro_bias_radps, [0.0, 0.0, 1e-5])
    assert init.info["heading_source"] == "config" and init.info["gyro_bias_source"] == "config"


def test_alignment_given_mode_needs_angles():
    ds, _ = make_dataset(short_drive(), simi.PERFECT, simg.PERFECT, seed=2)
    cfg = replace(Config(), alignment=replace(Config().alignment, mode="given"))
    with pytest.raises(ConfigError, match="alignment.mode"):
        align(ds, cfg)


def test_alignment_without_static_period():
    """A drive that starts moving: tilt from the quasi-static specific force, biases zero, heading kinematic."""
    from fgnav.sim import trajectory as simt
    traj = simt.from_segments([simt.Straight(60.0), simt.Turn(45.0, 10.0), simt.Straight(30.0)],
                              (0.8, 0.2, 50.0), t_start_s=0.0, heading0_deg=100.0, speed0_mps=8.0)
    ds, _ = make_dataset(traj, simi.PERFECT, simg.PERFECT, seed=3)
    init = align(ds, Config())
    tr = _truth_at(ds, init.t_s)
    eul = R_to_euler(init.R_ned_b)
    assert "static_period_s" not in init.info
    assert init.info["gyro_bias_source"].startswith("zero")
    assert abs(wrap_pi(eul[2] - tr[S.ATT[2]] * DEG)) < ATOL_HEADING_RAD
    assert abs(eul[1] - tr[S.ATT[1]] * DEG) < 0.05 * DEG


def test_stillness_detector_on_simulated_stops():
    traj = short_drive()
    ds, _ = make_dataset(traj, simi.grade("hg4930"), simg.PERFECT, seed=4)
    cfg = Config()
    still = detect_stillness(ds.imu, cfg.aiding.constraints, 45 * DEG, 300.0)
    t = ds.imu[S.T].to_numpy()
    speed = np.linalg.norm(traj.vel_ecef(t), axis=1)
    # without vibration (the simulator has none) steady straight driving looks still to an IMU; a backend gates
    # IMU ZUPTs with its own speed (zupt_imu_max_speed_mps). Manoeuvres must never be flagged:
    # below the backend's IMU-ZUPT speed gate, manoeuvres held over the whole causal window must never be flagged
    # (a sustained constant acceleration is a tilt to an accelerometer: only its tiny norm change betrays it)
    import pandas as pd
    w = int(cfg.aiding.constraints.zupt_window_s * 200)
    acc_n = pd.Series(np.linalg.norm(traj.acc_ecef(t), axis=1)).rolling(w, min_periods=1).min().to_numpy()
    rate_n = pd.Series(np.linalg.norm(traj.omega_eb_b(t), axis=1)).rolling(w, min_periods=1).min().to_numpy()
    manoeuvre = ((acc_n > 0.3) | (rate_n > 0.02)) & (speed < cfg.aiding.constraints.zupt_imu_max_speed_mps)
    assert not np.any(still & manoeuvre), "a manoeuvring sample flagged still"
    # standstill samples with a full window of standstill behind them are caught
    fully = np.convolve((speed < 1e-6).astype(float), np.ones(w), "full")[: t.size] >= w
    assert still[fully].mean() > 0.95


def test_epoch_stream_contents_and_exact_segments():
    traj = short_drive()
    outage = (1100.0, 1130.0)
    ds, _ = make_dataset(traj, simi.PERFECT, simg.PERFECT, seed=5, outages=[outage])
    # fixes at x.5 s, IMU at 200 Hz: every fix splits an IMU interval
    cfg = Config()
    info = {}
    epochs = list(iter_epochs(ds, cfg, t_start_s=float(ds.imu[S.T].iloc[10]), info=info))
    dt_total = sum(float(e.segment.dt_s.sum()) for e in epochs)
    assert dt_total == pytest.approx(epochs[-1].t_s - float(ds.imu[S.T].iloc[10]), abs=1e-9)
    for e in epochs:
        if e.segment.n:
            assert e.segment.t_s[-1] == pytest.approx(e.t_s, abs=1e-9)
    in_out = [e for e in epochs if outage[0] + 2 < e.t_s < outage[1]]
    assert in_out and all(not any(isinstance(m, (GnssPosMeas, GnssVelMeas)) for m in e.measurements) for e in in_out)
    assert all(e.outage for e in in_out)
    # thesis policy: NHC only inside outages, at 1 Hz
    nhc_t = [e.t_s for e in epochs if any(isinstance(m, NhcMeas) for m in e.measurements)]
    assert nhc_t and all(outage[0] < t <= outage[1] + 1.5 for t in nhc_t)
    assert np.all(np.diff(nhc_t) == pytest.approx(1.0, abs=1e-6))
    zupt = [e for e in epochs if any(isinstance(m, ZuptMeas) and m.source == "gnss_speed" for m in e.measurements)]
    speeds = np.linalg.norm(traj.vel_ecef(np.array([e.t_s for e in zupt])), axis=1)
    assert zupt and speeds.max() < cfg.aiding.constraints.zupt_gnss_speed_mps
    assert info["measurement_counts"]["gnss_pos"] == sum(e.gnss for e in epochs)


def test_static_tilt_error_is_horizontal_acc_bias_over_g():
    """The relation the EKF's correlated initial covariance uses: δθ_N = δb_E^n / g, δθ_E = −δb_N^n / g."""
    from fgnav.rotations import log_so3
    traj = short_drive()
    b_acc = (2e-3 * 9.81, -1e-3 * 9.81, 0.5e-3 * 9.81)
    ds, _ = make_dataset(traj, simi.PERFECT.replace(acc_turn_on_mean_mps2=b_acc), simg.PERFECT, seed=8)
    init = align(ds, Config())
    tb = init.info["tilt_bias_correlated"]
    a, b = init.info["static_period_s"]
    t_mid = np.array([0.5 * (a + b)])
    R_true = traj.R_ned_b(t_mid)[0]
    R_s = np.asarray(tb["R_ned_b_static"])
    d_theta = log_so3(R_true @ R_s.T)                    # R_true = Exp(δθ) R̂
    d_b_n = R_s @ (np.asarray(b_acc) - init.acc_bias_mps2)
    g = tb["gravity_mps2"]
    np.testing.assert_allclose(d_theta[:2], [d_b_n[1] / g, -d_b_n[0] / g], atol=2e-3 * DEG)
    assert abs(d_theta[0]) > 0.05 * DEG      # the bias is visible as tilt
    # the map the backends' joint prior uses gives the same tilt error from the body-frame bias error
    A = init.att_per_acc_bias
    np.testing.assert_allclose(A @ (np.asarray(b_acc) - init.acc_bias_mps2), [*d_theta[:2], 0.0], atol=2e-3 * DEG)
    assert init.sigma_att_rad[0] < Config().alignment.sigma_roll_pitch_deg * DEG


#: in-motion alignment sigmas: every |error| inside this many sigma, and the predicted sigma within this factor
#: of the empirical spread over the seeds
N_SIGMA_INSIDE = 3.0
SIGMA_SPREAD_FACTOR = 2.0
#: white position noise of the simulated fixes (KITTI-like, no GNSS velocity) [m]
FIX_NOISE_M = 1.5


def _moving_start_dataset(seed: int):
    """A drive moving from its first sample (accelerating, turning), HG4930-class IMU with random turn-on
    biases, 1 Hz fixes with 1.5 m white noise and no velocity (velocities differenced from the fixes)."""
    from fgnav.sim import trajectory as simt
    traj = simt.from_segments([simt.Straight(25.0, speed_mps=14.0), simt.Turn(60.0, 12.0), simt.Straight(30.0)],
                              (0.8, 0.2, 50.0), t_start_s=0.0, heading0_deg=40.0, speed0_mps=8.0)
    imu_model = simi.grade("hg4930").replace(gyro_turn_on_mean_radps=(0.0, 0.0, 0.0),
                                            acc_turn_on_mean_mps2=(0.0, 0.0, 0.0))
    gnss_model = simg.GnssErrorModel(white_sigma_h_m=FIX_NOISE_M, white_sigma_u_m=2 * FIX_NOISE_M)
    ds, _ = make_dataset(traj, imu_model, gnss_model, seed=seed)
    for c in (*S.VEL, *S.VEL_SIGMA):
        if c in ds.gnss:
            ds.gnss[c] = np.nan
    return ds, replace(Config(), imu=imu_model.to_noise_config())


def test_in_motion_alignment_sigmas_are_honest():
    """No standstill, noisy fixes without velocity: the tilt/heading errors are inside 3 sigma over several seeds
    and the predicted sigmas match the empirical spread within a factor 2 (the 1-s window of the old method gave
    about 8 deg tilt errors here while reporting 0.5 deg)."""
    errs, sigs = [], []
    for seed in range(10, 18):
        ds, cfg = _moving_start_dataset(seed)
        init = align(ds, cfg)
        tr = _truth_at(ds, init.t_s)
        eul = R_to_euler(init.R_ned_b)
        err = np.array([eul[0] - tr[S.ATT[0]] * DEG, eul[1] - tr[S.ATT[1]] * DEG,
                        wrap_pi(eul[2] - tr[S.ATT[2]] * DEG)])
        errs.append(err)
        sigs.append(init.sigma_att_rad)
        assert "static_period_s" not in init.info and "tilt_window_s" in init.info
    errs, sigs = np.array(errs), np.array(sigs)
    assert np.all(np.abs(errs) < N_SIGMA_INSIDE * sigs), (errs / DEG, sigs / DEG)
    # the tilt's noise part: RMS error of roll and pitch vs the mean reported sigma
    spread = np.sqrt(np.mean(errs[:, :2] ** 2))
    assert 1 / SIGMA_SPREAD_FACTOR < spread / sigs[:, 0].mean() < SIGMA_SPREAD_FACTOR, (spread / DEG, sigs[:, 0] / DEG)
    # the heading sigma is floored at sigma_heading_deg (course vs heading model error): only an upper bound
    assert np.sqrt(np.mean(errs[:, 2] ** 2)) < SIGMA_SPREAD_FACTOR * sigs[:, 2].mean()


def test_differenced_velocity_sigma_from_fix_sigmas():
    """σ_v = √(σ_p[k+1]² + σ_p[k−1]²) / (t[k+1] − t[k−1]) per axis, used for the initial velocity sigma."""
    ds, cfg = _moving_start_dataset(20)
    init = align(ds, cfg)
    sp = ds.gnss[[c for c in ds.gnss.columns if c.startswith("sigma_north")][0]].to_numpy()
    t_g = ds.gnss[S.T].to_numpy()
    k = int(np.argmin(np.abs(t_g - init.info["alignment_fix_time_s"])))
    expected = np.hypot(sp[k + 1], sp[k - 1]) / (t_g[k + 1] - t_g[k - 1])
    assert init.sigma_vel_ned_mps[0] == pytest.approx(expected, rel=1e-9)


def test_poor_in_motion_alignment_warns_and_is_summarised():
    """A gyro turn-on sigma of a consumer part (5 deg/s) makes the gyro-carried windows useless: the predicted
    tilt sigma exceeds the poor threshold, an AlignmentWarning says so, and the summary for metrics.json has it."""
    from fgnav.ins.alignment import POOR_TILT_SIGMA_DEG, AlignmentWarning
    from fgnav.results import AlignmentSummary
    ds, cfg = _moving_start_dataset(21)
    cfg = replace(cfg, imu=replace(cfg.imu, gyro_turn_on_sigma_deg_per_h=18000.0, acc_turn_on_sigma_mg=60.0))
    with pytest.warns(AlignmentWarning, match="poor"):
        init = align(ds, cfg)
    assert init.sigma_att_rad[0] > POOR_TILT_SIGMA_DEG * DEG
    summary = AlignmentSummary.from_info(init.info)
    assert summary.quality == "poor"
    assert summary.sigma_roll_pitch_deg == pytest.approx(init.sigma_att_rad[0] / DEG)
    assert summary.tilt_window_s is not None and len(summary.tilt_window_s) == 2


def test_good_static_alignment_summary():
    from fgnav.results import AlignmentSummary
    ds, _ = make_dataset(short_drive(), simi.PERFECT, simg.PERFECT, seed=2)
    summary = AlignmentSummary.from_info(align(ds, Config()).info)
    assert summary.quality == "good" and summary.tilt_window_s is None


def test_static_alignment_keeps_its_sigmas():
    """With a standstill the in-motion windows are not used: heading sigma max(σ_v / v, sigma_heading_deg) from
    the alignment fix, the configured velocity sigma, the static tilt marginal (below the in-motion values)."""
    ds, _ = make_dataset(short_drive(), simi.grade("hg4930"), simg.SPP, seed=6)
    cfg = Config()
    init = align(ds, cfg)
    assert "static_period_s" in init.info and "tilt_window_s" not in init.info
    assert "heading_window_s" not in init.info
    k = int(np.argmin(np.abs(ds.gnss[S.T].to_numpy() - init.info["alignment_fix_time_s"])))
    sv = float(np.max(ds.gnss[list(S.VEL_SIGMA)].to_numpy()[k, :2]))
    expected = max(sv / init.info["alignment_speed_mps"], cfg.alignment.sigma_heading_deg * DEG)
    assert init.sigma_att_rad[2] == pytest.approx(expected, rel=1e-12)
    np.testing.assert_array_equal(init.sigma_vel_ned_mps, np.full(3, cfg.alignment.sigma_vel_mps))
    assert init.info["tilt_sigma_source"].startswith("static")


def test_a_single_fix_cannot_give_a_differenced_velocity():
    """A re-alignment near the end of a drive may see one fix: a clear error (the recovery then ends the output),
    not a division by zero (scenario seed 1197)."""
    from types import SimpleNamespace

    from fgnav.ins.motion_alignment import MotionData, velocity_terms

    g = SimpleNamespace(n=1, t_s=np.array([100.0]), sigma_ned_m=np.ones((1, 3)))
    d = MotionData(np.zeros(1), np.zeros((1, 3)), np.zeros((1, 3)), g, np.full((1, 3), np.nan), np.zeros(1),
                   np.array([False]), 0.1)
    with pytest.raises(ValueError, match="two fixes"):
        velocity_terms(d, 0)


#: relative tolerance of the joint prior's marginals against the reported sigmas
REL_MARGINAL = 1e-9


def test_joint_attitude_bias_prior_is_a_valid_covariance_with_the_reported_marginals():
    """InitialState.att_acc_bias_cov: PSD, the attitude marginals are the reported sigmas, and the combination the
    static levelling leaves (δθ − A δb) has only the noise-of-the-mean variance; the ekf's P0 carries it in e."""
    from fgnav.backends.ekf.filter import _Filter
    from fgnav.ins.error_model import Err
    ds, _ = make_dataset(short_drive(), simi.grade("hg4930"), simg.SPP, seed=6)
    init = align(ds, Config())
    cov_ba = np.diag(init.sigma_acc_bias_mps2 ** 2)
    P_att, C = init.att_acc_bias_cov(cov_ba)
    J = np.block([[P_att, C], [C.T, cov_ba]])
    assert np.linalg.eigvalsh(J).min() > -1e-18
    np.testing.assert_allclose(np.sqrt(np.diag(P_att)), init.sigma_att_rad, rtol=REL_MARGINAL)
    A = init.att_per_acc_bias
    T = np.hstack([np.eye(3), -A])               # δθ − A δb
    resid = T @ J @ T.T
    noise = init.info["tilt_bias_correlated"]["tilt_noise_sigma_rad"]
    assert np.sqrt(resid[0, 0]) < 1.01 * noise < 0.2 * init.sigma_att_rad[0]
    P0 = _Filter(ds, Config(), init, False).P
    assert np.abs(P0[Err.ATT, Err.BA]).max() > 0.5 * init.sigma_att_rad[0] * init.sigma_acc_bias_mps2[0]
