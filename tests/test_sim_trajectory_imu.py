"""Simulator kinematics: a perfect IMU integrated by an independent integrator reproduces its trajectory; the
synthesized rates and specific forces match closed forms and the derivatives of the trajectory / reference."""

import numpy as np
import pytest
from scipy.interpolate import make_interp_spline

from fgnav import frames
from fgnav import schema as S
from fgnav.constants import DEG, OMEGA_IE_ECEF, OMEGA_IE_RADPS
from fgnav.datasets import data_dir
from fgnav.rotations import R_to_quat, log_so3, quat_mul, quat_to_R, skew, wrap_pi
from fgnav.sim import imu as simimu
from fgnav.sim import trajectory as simtraj

ATOL_POS_M = 1e-3  # 1 mm after the whole (60-80 s) trajectory
ATOL_VEL_MPS = 1e-4  # 0.1 mm/s
ATOL_ATT_RAD = 1e-6  # 1 µrad
ATOL_RATE_FD_RADPS = 1e-7  # central difference of the attitude, h = 1 ms
ATOL_ACC_FD_MPS2 = 1e-5  # central difference of the velocity, h = 1 ms
ATOL_STATIC_F_MPS2 = 2e-4  # J2 gravitation vs Somigliana normal gravity (model truncation, see test_frames)
ATOL_STATIC_W_RADPS = 1e-12
ANCHOR = (45.0 * DEG, 10.0 * DEG, 200.0)
NAGOYA = data_dir() / "nagoya_urban"


def _dynamic_trajectory():
    segs = [simtraj.Straight(5.0, 10.0), simtraj.Turn(90.0, 6.0), simtraj.Climb(8.0, 15.0),
            simtraj.Turn(-120.0, 8.0), simtraj.Straight(10.0, 20.0), simtraj.Stop(5.0), simtraj.Straight(5.0, 8.0)]
    return simtraj.from_segments(segs, ANCHOR, t_start_s=100.0, heading0_deg=20.0)


def _integrate_ecef(imu, t0, pos0, vel0, R0):
    """Independent e-frame integrator: classical RK4 on q̇ = ½ q⊗ω_ib^b − ½ ω_ie^e⊗q, v̇ = R f − 2Ω v + g(r),
    ṙ = v, with ω(t), f(t) the derivatives of quintic splines through the running sums of the increments
    (the increments are integrals of the rates, so the running sums sample their antiderivative exactly).
    Returns the states at the IMU times: R (n, 3, 3), v (n, 3), r (n, 3)."""
    t = imu[S.T].to_numpy()
    tk = np.concatenate([[t0], t])
    dt = np.diff(tk)
    theta = np.vstack([np.zeros(3), np.cumsum(imu[S.GYRO].to_numpy() * dt[:, None], axis=0)])
    dvel = np.vstack([np.zeros(3), np.cumsum(imu[S.ACC].to_numpy() * dt[:, None], axis=0)])
    mid = 0.5 * (tk[:-1] + tk[1:])
    w_spl = make_interp_spline(tk, theta, k=5).derivative()
    f_spl = make_interp_spline(tk, dvel, k=5).derivative()
    w_k, w_m = w_spl(tk), w_spl(mid)
    f_k, f_m = f_spl(tk), f_spl(mid)
    W = skew(OMEGA_IE_ECEF)
    q_ie = np.concatenate([[0.0], OMEGA_IE_ECEF])

    def deriv(w, f, q, v, r):
        qd = 0.5 * quat_mul(q, np.concatenate([[0.0], w])) - 0.5 * quat_mul(q_ie, q)
        return qd, quat_to_R(q) @ f - 2.0 * W @ v + frames.gravity_ecef(r), v

    q, v, r = R_to_quat(R0), np.array(vel0, float), np.array(pos0, float)
    out_R, out_v, out_r = [], [], []
    for k in range(t.size):
        h = dt[k]
        k1 = deriv(w_k[k], f_k[k], q, v, r)
        k2 = deriv(w_m[k], f_m[k], q + 0.5 * h * k1[0], v + 0.5 * h * k1[1], r + 0.5 * h * k1[2])
        k3 = deriv(w_m[k], f_m[k], q + 0.5 * h * k2[0], v + 0.5 * h * k2[1], r + 0.5 * h * k2[2])
        k4 = deriv(w_k[k + 1], f_k[k + 1], q + h * k3[0], v + h * k3[1], r + h * k3[2])
        q = q + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        q /= np.linalg.norm(q)
        v = v + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        r = r + h / 6.0 * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        out_R.append(quat_to_R(q))
        out_v.append(v.copy())
        out_r.append(r.copy())
    return np.array(out_R), np.array(out_v), np.array(out_r)


def _check_reproduces(traj, rate_hz):
    imu = simimu.perfect_imu(traj, rate_hz)
    t0 = traj.t_start_s
    k0 = traj.kinematics(np.array([t0]))
    R, v, r = _integrate_ecef(imu, t0, k0["pos_ecef"][0], k0["vel_ecef"][0], k0["R_ecef_b"][0])
    t = imu[S.T].to_numpy()
    kin = traj.kinematics(t)
    np.testing.assert_allclose(r, kin["pos_ecef"], atol=ATOL_POS_M, rtol=0)
    np.testing.assert_allclose(v, kin["vel_ecef"], atol=ATOL_VEL_MPS, rtol=0)
    dphi = log_so3(np.einsum("nji,njk->nik", R, kin["R_ecef_b"]))
    assert np.max(np.linalg.norm(dphi, axis=1)) < ATOL_ATT_RAD


def test_perfect_imu_reproduces_segment_trajectory():
    traj = _dynamic_trajectory()
    assert traj.t_end_s - traj.t_start_s > 60.0
    _check_reproduces(traj, 100.0)


def test_perfect_imu_reproduces_reference_fit_trajectory():
    from fgnav.io.nagoya import read_nagoya_reference

    ref = read_nagoya_reference(NAGOYA / "reference.csv")
    t = ref[S.T].to_numpy()
    part = ref.loc[(t >= t[0] + 200.0) & (t <= t[0] + 260.0)]  # a moving 60 s stretch
    traj = simtraj.from_reference(part)
    assert np.max(np.hypot(part[S.VEL[0]], part[S.VEL[1]])) > 3.0
    _check_reproduces(traj, 100.0)


def test_rates_and_specific_force_match_trajectory_derivatives():
    traj = _dynamic_trajectory()
    rng = np.random.default_rng(3)
    t = np.sort(rng.uniform(traj.t_start_s + 1.0, traj.t_end_s - 1.0, 200))
    h = 1e-3
    kin = traj.kinematics(t)
    # ω_ib^b from the attitude: log(R(t-h)^T R(t+h)) / 2h is ω_eb^b; add the Earth rate in body axes
    Rm, Rp = traj.R_ecef_b(t - h), traj.R_ecef_b(t + h)
    w_eb = log_so3(np.einsum("nji,njk->nik", Rm, Rp)) / (2 * h)
    w_ib = w_eb + np.einsum("nji,j->ni", kin["R_ecef_b"], OMEGA_IE_ECEF)
    np.testing.assert_allclose(kin["omega_ib_b"], w_ib, atol=ATOL_RATE_FD_RADPS, rtol=0)
    # f^b = R_b_e (dv/dt + 2 Ω v − g)
    acc = (traj.vel_ecef(t + h) - traj.vel_ecef(t - h)) / (2 * h)
    f_e = acc + 2.0 * np.cross(OMEGA_IE_ECEF, kin["vel_ecef"]) - frames.gravity_ecef(kin["pos_ecef"])
    np.testing.assert_allclose(kin["f_ib_b"], np.einsum("nji,nj->ni", kin["R_ecef_b"], f_e),
                               atol=ATOL_ACC_FD_MPS2, rtol=0)
    # and the velocity is the derivative of the position
    vel_fd = (traj.pos_ecef(t + h) - traj.pos_ecef(t - h)) / (2 * h)
    np.testing.assert_allclose(kin["vel_ecef"], vel_fd, atol=1e-6, rtol=0)


def test_static_imu_senses_normal_gravity_and_earth_rate():
    lat = 51.0 * DEG
    traj = simtraj.from_segments([simtraj.Stop(10.0)], (lat, -114.0 * DEG, 1100.0), heading0_deg=30.0)
    imu = simimu.perfect_imu(traj, 50.0)
    f = imu[S.ACC].to_numpy()
    w = imu[S.GYRO].to_numpy()
    R_n_b = traj.R_ned_b(imu[S.T].to_numpy())
    f_n = np.einsum("nij,nj->ni", R_n_b, f)
    w_n = np.einsum("nij,nj->ni", R_n_b, w)
    g = frames.normal_gravity(lat, 1100.0)
    np.testing.assert_allclose(f_n, np.tile([0.0, 0.0, -g], (len(f), 1)), atol=ATOL_STATIC_F_MPS2, rtol=0)
    # Earth rate in NED: (Ω cos φ, 0, −Ω sin φ) (Groves eq. 5.41)
    expect = np.array([OMEGA_IE_RADPS * np.cos(lat), 0.0, -OMEGA_IE_RADPS * np.sin(lat)])
    np.testing.assert_allclose(w_n, np.tile(expect, (len(w), 1)), atol=ATOL_STATIC_W_RADPS, rtol=0)


def test_segments_hold_the_nonholonomic_constraint_and_turn_angles():
    traj = _dynamic_trajectory()
    t = np.linspace(traj.t_start_s, traj.t_end_s, 500)
    v_b = np.einsum("nji,nj->ni", traj.R_ecef_b(t), traj.vel_ecef(t))
    assert np.max(np.abs(v_b[:, 1:])) < 1e-4  # m/s: lateral and vertical body velocity vanish
    heading = traj.truth(np.array([traj.t_start_s, traj.t_end_s]))["heading_deg"].to_numpy()
    # 20 + 90 - 120 = -10 deg (350), to within the meridian convergence of a few hundred metres
    assert abs(wrap_pi((heading[1] - 350.0) * DEG)) < 0.01 * DEG
    end = traj.truth(np.array([traj.t_end_s]))
    start = traj.truth(np.array([traj.t_start_s]))
    assert float(end[S.H].iloc[0] - start[S.H].iloc[0]) == pytest.approx(8.0, abs=0.01)


def test_reference_fit_follows_the_reference_and_its_derivatives():
    """The IMU synthesized from the POS LV fit agrees with the reference's own velocity and heading changes."""
    from fgnav.io.nagoya import read_nagoya_reference

    ref = read_nagoya_reference(NAGOYA / "reference.csv")
    traj = simtraj.from_reference(ref)
    assert traj.info["fit_pos_rms_m"] < 0.05  # the reference's positions and velocities disagree at ~3 cm
    assert traj.info["fit_att_rms_deg"] < 0.05
    t = ref[S.T].to_numpy()
    # heading change over each 0.2 s interval: reference vs the synthesized yaw rate integrated
    imu = simimu.perfect_imu(traj, 100.0)
    ti = imu[S.T].to_numpy()
    R_n_b = traj.R_ned_b(ti)
    w_n = np.einsum("nij,nj->ni", R_n_b, imu[S.GYRO].to_numpy())
    lat = ref[S.LAT].to_numpy() * DEG
    earth_d = -OMEGA_IE_RADPS * np.sin(lat.mean())
    cum = np.concatenate([[0.0], np.cumsum(w_n[:, 2] - earth_d) / 100.0])
    cum_t = np.concatenate([[traj.t_start_s], ti])
    dpsi_imu = np.diff(np.interp(t, cum_t, cum))
    dpsi_ref = wrap_pi(np.diff(ref["heading_deg"].to_numpy() * DEG))
    moving = np.hypot(ref[S.VEL[0]], ref[S.VEL[1]]).to_numpy()[1:] > 1.0
    rms = np.sqrt(np.mean((dpsi_imu - dpsi_ref)[moving] ** 2))
    assert rms < 0.05 * DEG  # per 0.2 s (transport rate and reference noise are below this)
    # velocity change over each interval: reference vs the fitted trajectory
    v_fit = traj.truth(t)[S.VEL].to_numpy()
    dv = np.diff(v_fit, axis=0) - np.diff(ref[S.VEL].to_numpy(), axis=0)
    assert np.sqrt(np.mean(dv**2)) < 0.05  # m/s per 0.2 s


RTKLIB = data_dir() / "rtklib_car"


def test_imu_synthesized_from_the_rtk_track_matches_the_real_imu():
    """The rtklib_car RTK track (no attitude: heading = course, pitch = path angle) fitted and synthesized gives
    the yaw rate and forward specific force the car's real MEMS IMU measured (1-s averages while moving)."""
    import warnings

    from scipy.ndimage import uniform_filter1d

    from fgnav.config import DatasetConfig
    from fgnav.datasets import load_dataset

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.InputWarning)
        d = load_dataset(DatasetConfig(name="rtklib-car", kind="rtklib-car"))
    with pytest.raises(ValueError, match="attitude"):
        simtraj.from_reference(d.truth)
    traj = simtraj.from_reference(d.truth, attitude_from_course=True)
    t_all = d.imu[S.T].to_numpy()
    keep = (t_all > traj.t_start_s + 1.0) & (t_all < traj.t_end_s - 1.0)
    t = t_all[keep]
    kin = traj.kinematics(t)
    moving = np.linalg.norm(kin["vel_ecef"], axis=1) > 3.0
    n_avg = 100  # 1 s at 100 Hz
    real_wz = uniform_filter1d(d.imu[S.GYRO[2]].to_numpy()[keep], n_avg)
    sim_wz = uniform_filter1d(kin["omega_ib_b"][:, 2], n_avg)
    real_fx = uniform_filter1d(d.imu[S.ACC[0]].to_numpy()[keep], n_avg)
    sim_fx = uniform_filter1d(kin["f_ib_b"][:, 0], n_avg)
    assert np.sqrt(np.mean(sim_wz[moving] ** 2)) > 0.1  # rad/s: the drive turns
    # consumer-MEMS gyro bias (~0.01 rad/s class) and the antenna-vs-IMU point bound the agreement
    assert np.sqrt(np.mean((real_wz - sim_wz)[moving] ** 2)) < 0.02
    # accelerometer bias, the mounting-angle uncertainty (a 1 deg pitch error is 0.17 m/s^2) and road slope
    assert np.sqrt(np.mean((real_fx - sim_fx)[moving] ** 2)) < 0.25
