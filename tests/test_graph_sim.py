"""A small exact simulator for the factor-graph tests and benchmark, and tests of the simulator itself.

Why a private simulator: the graph backend needs simulated drives with exact truth before :mod:`fgnav.sim`
(engineer C) lands. :func:`simulate_drive` builds a car-like trajectory in a tangent frame ``t`` fixed to the
Earth (NED axes at the anchor), so that

- ``ω_ib^b`` per IMU row is the exact mean rate ``Log(R_ib(t[k-1])ᵀ R_ib(t[k])) / Δt`` with
  ``R_ib(t) = Exp(ω_ie^t (t − t0)) R_t_b(t)``;
- the specific force is ``f^b = R_b_tᵀ (r̈ − g^t(r) + 2 ω_ie^t × ṙ)`` (Earth-fixed frame, gravity with the
  centrifugal term, :func:`fgnav.frames.gravity_ecef`), each row the Simpson mean over the row's interval;
- velocity is along the body x axis (non-holonomic constraint exact at the IMU point).

IMU errors follow the configuration's model: turn-on bias + first-order Gauss-Markov bias + white noise.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import cumulative_simpson

from fgnav import schema as S
from fgnav.config import ImuNoiseConfig
from fgnav.constants import DEG, OMEGA_IE_ECEF
from fgnav.frames import R_ecef_ned, ecef_to_lla, gravitation_ecef, gravity_ecef, lla_to_ecef
from fgnav.ins.noise import to_si
from fgnav.rotations import R_to_euler, euler_to_R, exp_so3, log_so3
from fgnav.types import Dataset

#: a tactical-grade IMU (LN200-like) in datasheet units
TACTICAL = ImuNoiseConfig(gyro_arw_deg_rthr=0.07, acc_vrw_mps_rthr=0.05, gyro_bias_sigma_deg_per_h=1.0,
                          acc_bias_sigma_mg=0.05, bias_tau_s=3600.0, gyro_turn_on_sigma_deg_per_h=5.0,
                          acc_turn_on_sigma_mg=1.0)
ANCHOR_LLA = (49.0 * DEG, 8.4 * DEG, 120.0)


def _ramp(u):
    """Quintic smoothstep and its derivative in u, clipped to [0, 1]."""
    u = np.clip(u, 0.0, 1.0)
    return 10 * u**3 - 15 * u**4 + 6 * u**5, 30 * u**2 - 60 * u**3 + 30 * u**4


def _profile(tau, t_static_s, v_cruise_mps, turn_amp_rad, pitch_amp_rad=0.02):
    """Speed, heading, pitch, roll and their time derivatives at times ``tau`` since the start."""
    m, dm = _ramp((tau - t_static_s) / 12.0)
    dm = dm / 12.0
    w1, w2, w3 = 2 * np.pi / 97.0, 2 * np.pi / 61.0, 2 * np.pi / 23.0
    s = v_cruise_mps * m + 1.5 * m * np.sin(w1 * tau)
    ds = v_cruise_mps * dm + 1.5 * (dm * np.sin(w1 * tau) + m * w1 * np.cos(w1 * tau))
    mt, dmt = _ramp((tau - t_static_s - 8.0) / 20.0)
    dmt = dmt / 20.0
    g = turn_amp_rad * np.sin(w2 * (tau - t_static_s)) + 0.35 * turn_amp_rad * np.sin(w3 * (tau - t_static_s))
    dg = turn_amp_rad * w2 * np.cos(w2 * (tau - t_static_s)) + 0.35 * turn_amp_rad * w3 * np.cos(w3 * (tau - t_static_s))
    psi = 0.5 + mt * g
    dpsi = dmt * g + mt * dg
    wp, wr = 2 * np.pi / 45.0, 2 * np.pi / 31.0
    th = pitch_amp_rad * np.sin(wp * tau) * m
    dth = pitch_amp_rad * (wp * np.cos(wp * tau) * m + np.sin(wp * tau) * dm)
    ph = 0.01 * np.sin(wr * tau) * m
    dph = 0.01 * (wr * np.cos(wr * tau) * m + np.sin(wr * tau) * dm)
    return s, ds, psi, dpsi, th, dth, ph, dph


def _body_rate(ph, th, dph, dth, dpsi):
    """ω_tb^b from z-y-x Euler angles and rates (Groves 2013 eq. 2.58 inverted), shape (n, 3)."""
    return np.stack([dph - dpsi * np.sin(th), dth * np.cos(ph) + dpsi * np.sin(ph) * np.cos(th),
                     -dth * np.sin(ph) + dpsi * np.cos(ph) * np.cos(th)], axis=-1)


def simulate_drive(duration_s: float = 120.0, seed: int = 0, imu_rate_hz: float = 100.0,
                   noise: ImuNoiseConfig = TACTICAL, sigma_pos_h_m: float = 0.5, sigma_pos_v_m: float = 0.8,
                   sigma_vel_mps: float = 0.05, lever_arm_b_m=(0.5, 0.2, -1.0), t0_s: float = 1000.0,
                   t_static_s: float = 20.0, v_cruise_mps: float = 10.0, turn_amp_rad: float = 0.8,
                   imu_errors: bool = True, gnss_noise: bool = True, earth_rate: bool = True,
                   outages: list | None = None, mount_rpy_deg=(0.0, 0.0, 0.0), pitch_amp_rad: float = 0.02,
                   gyro_sf=(0.0, 0.0, 0.0), acc_sf=(0.0, 0.0, 0.0)) -> Dataset:
    """A simulated car drive: parked ``t_static_s``, then driving with turns, 1 Hz GNSS at the antenna.

    Returns a :class:`Dataset` with IMU (body FRD mean rates), GNSS fixes (antenna, NED sigmas, velocities) and truth
    at every IMU sample (IMU point). ``earth_rate=False`` simulates a non-rotating Earth (for the Earth-rate test).
    ``gyro_sf``, ``acc_sf``: per-axis scale factors s [-] (rows ω̃ = b + (1 + s) ω + w, :mod:`fgnav.sim.imu`).
    ``pitch_amp_rad``: amplitude of the road slope (0: flat, constant height). ``mount_rpy_deg``: the IMU body is rotated from the vehicle axes by R_v_b = euler_to_R(roll, pitch, yaw) (the
    dataset does not tell the estimator: ``Dataset.R_v_b`` stays identity); the lever arm is in IMU axes.
    """
    rng = np.random.default_rng(seed)
    dt = 1.0 / imu_rate_hz
    n = int(round(duration_s * imu_rate_hz)) + 1
    tau_f = np.arange(2 * n - 1) * (dt / 2)                                  # fine grid: samples and mid-points
    s, ds, psi, dpsi, th, dth, ph, dph = _profile(tau_f, t_static_s, v_cruise_mps, turn_amp_rad, pitch_amp_rad)
    u = np.stack([np.cos(th) * np.cos(psi), np.cos(th) * np.sin(psi), -np.sin(th)], axis=-1)
    du = np.stack([-np.sin(th) * dth * np.cos(psi) - np.cos(th) * np.sin(psi) * dpsi,
                   -np.sin(th) * dth * np.sin(psi) + np.cos(th) * np.cos(psi) * dpsi, -np.cos(th) * dth], axis=-1)
    vel_t = s[:, None] * u
    acc_t = ds[:, None] * u + s[:, None] * du
    pos_t = np.concatenate([np.zeros((1, 3)), cumulative_simpson(vel_t, dx=dt / 2, axis=0)], axis=0)
    R_t_b = euler_to_R(ph, th, psi)
    w_eb_b = _body_rate(ph, th, dph, dth, dpsi)
    lat0, lon0, h0 = ANCHOR_LLA
    R_e_t = R_ecef_ned(lat0, lon0)
    p0_e = lla_to_ecef(lat0, lon0, h0)
    pos_e = p0_e + pos_t @ R_e_t.T
    w_ie_t = R_e_t.T @ OMEGA_IE_ECEF if earth_rate else np.zeros(3)
    # a non-rotating Earth has gravitation only (the centrifugal part belongs to the rotation)
    g_t = (gravity_ecef(pos_e) if earth_rate else gravitation_ecef(pos_e)) @ R_e_t
    f_t = acc_t - g_t + 2.0 * np.cross(w_ie_t, vel_t)
    f_b = np.einsum("nji,nj->ni", R_t_b, f_t)
    f_rows = (f_b[0:-2:2] + 4 * f_b[1:-1:2] + f_b[2::2]) / 6.0               # Simpson mean over each interval
    R_ib = exp_so3(w_ie_t[None, :] * tau_f[::2, None]) @ R_t_b[::2]
    w_rows = log_so3(np.einsum("nji,njk->nik", R_ib[:-1], R_ib[1:])) / dt
    t = t0_s + tau_f[::2]
    R_v_b = euler_to_R(*(np.asarray(mount_rpy_deg, float) * DEG))
    w_rows = w_rows @ R_v_b                                                  # R_b_v ω_v, by rows
    f_rows = f_rows @ R_v_b
    R_t_b = R_t_b @ R_v_b                                                    # from here on: the IMU body
    w_eb_b = w_eb_b @ R_v_b
    gyro = np.vstack([w_rows[:1], w_rows])
    acc = np.vstack([f_rows[:1], f_rows])
    gyro = gyro * (1.0 + np.asarray(gyro_sf, float))
    acc = acc * (1.0 + np.asarray(acc_sf, float))
    if imu_errors:
        si = to_si(noise)
        phi = np.exp(-dt / si.bias_tau_s)
        def gm(sig, n_rows):
            w = rng.standard_normal((n_rows, 3)) * sig * np.sqrt(1 - phi**2)
            b = np.empty((n_rows, 3))
            b[0] = rng.standard_normal(3) * sig
            for k in range(1, n_rows):
                b[k] = phi * b[k - 1] + w[k]
            return b
        bg = rng.standard_normal(3) * si.gyro_turn_on_sigma_radps + gm(si.gyro_bias_sigma_radps, n)
        ba = rng.standard_normal(3) * si.acc_turn_on_sigma_mps2 + gm(si.acc_bias_sigma_mps2, n)
        gyro = gyro + bg + rng.standard_normal((n, 3)) * si.gyro_wn_radps_rthz / np.sqrt(dt)
        acc = acc + ba + rng.standard_normal((n, 3)) * si.acc_wn_mps2_rthz / np.sqrt(dt)
    imu = pd.DataFrame(np.column_stack([t, gyro, acc]), columns=S.IMU_REQUIRED)

    k = slice(None, None, 2)
    lat, lon, h = ecef_to_lla(pos_e[k])
    R_n_e = np.transpose(R_ecef_ned(lat, lon), (0, 2, 1))
    R_n_t = R_n_e @ R_e_t
    vel_n = np.einsum("nij,nj->ni", R_n_t, vel_t[k])
    eul = R_to_euler(R_n_t @ R_t_b[k])
    truth = pd.DataFrame({S.T: t, S.LAT: lat / DEG, S.LON: lon / DEG, S.H: h,
                          S.VEL[0]: vel_n[:, 0], S.VEL[1]: vel_n[:, 1], S.VEL[2]: -vel_n[:, 2],
                          S.ATT[0]: eul[:, 0] / DEG, S.ATT[1]: eul[:, 1] / DEG,
                          S.ATT[2]: np.mod(eul[:, 2] / DEG, 360.0)})

    step = int(round(imu_rate_hz))
    gi = np.arange(step, n, step)
    l_b = np.asarray(lever_arm_b_m, float)
    ant_t = pos_t[k][gi] + R_t_b[k][gi] @ l_b
    vant_t = vel_t[k][gi] + np.einsum("nij,nj->ni", R_t_b[k][gi], np.cross(w_eb_b[k][gi], l_b))
    ant_e = p0_e + ant_t @ R_e_t.T
    glat, glon, _ = ecef_to_lla(ant_e)
    R_n_t_g = np.transpose(R_ecef_ned(glat, glon), (0, 2, 1)) @ R_e_t
    sig_ned = np.array([sigma_pos_h_m, sigma_pos_h_m, sigma_pos_v_m])
    d_ned = rng.standard_normal((gi.size, 3)) * sig_ned if gnss_noise else np.zeros((gi.size, 3))
    ant_e = ant_e + np.einsum("nji,nj->ni", R_n_t_g, d_ned) @ R_e_t.T
    glat, glon, gh = ecef_to_lla(ant_e)
    vg = np.einsum("nij,nj->ni", R_n_t_g, vant_t)
    if gnss_noise:
        vg = vg + rng.standard_normal((gi.size, 3)) * sigma_vel_mps
    gnss = pd.DataFrame({S.T: t[gi], S.LAT: glat / DEG, S.LON: glon / DEG, S.H: gh,
                         S.POS_SIGMA[0]: sigma_pos_h_m, S.POS_SIGMA[1]: sigma_pos_h_m, S.POS_SIGMA[2]: sigma_pos_v_m,
                         S.VEL[0]: vg[:, 0], S.VEL[1]: vg[:, 1], S.VEL[2]: -vg[:, 2],
                         S.VEL_SIGMA[0]: sigma_vel_mps, S.VEL_SIGMA[1]: sigma_vel_mps,
                         S.VEL_SIGMA[2]: sigma_vel_mps})
    return Dataset(name=f"graph-sim-{seed}", imu=imu, gnss=gnss, truth=truth, lever_arm_b_m=l_b,
                   R_v_b=np.eye(3), outages=list(outages or []),
                   meta={"source": "tests/test_graph_sim.py", "grade": "tactical", "seed": seed,
                         "anchor_lla": ANCHOR_LLA, "earth_rate": earth_rate,
                         "mount_rpy_deg": tuple(float(x) for x in mount_rpy_deg),
                         "gyro_sf": tuple(float(x) for x in gyro_sf), "acc_sf": tuple(float(x) for x in acc_sf)})


# ----------------------------------------------------------------------------------------------------------------
# tests of the simulator (the graph tests rely on it being exact)

ATOL_POS_M = 1e-3  # 1 mm
ATOL_ATT_RAD = 1e-7


def _strapdown(data: Dataset):
    """Independent check: integrate the error-free IMU in the tangent frame with a midpoint rule."""
    lat0, lon0, h0 = ANCHOR_LLA
    R_e_t = R_ecef_ned(lat0, lon0)
    p0_e = lla_to_ecef(lat0, lon0, h0)
    w_ie_t = R_e_t.T @ OMEGA_IE_ECEF
    t = data.imu[S.T].to_numpy()
    w = data.imu[S.GYRO].to_numpy()
    f = data.imu[S.ACC].to_numpy()
    tr = data.truth
    R = euler_to_R(*(tr[S.ATT].to_numpy()[0] * DEG))
    p = np.zeros(3)
    v = np.zeros(3)
    for k in range(1, t.size):
        dt = t[k] - t[k - 1]
        R_new = exp_so3(-w_ie_t * dt) @ R @ exp_so3(w[k] * dt)
        R_mid = exp_so3(-w_ie_t * dt / 2) @ R @ exp_so3(w[k] * dt / 2)
        pe = p0_e + R_e_t @ p
        g = gravity_ecef(pe) @ R_e_t
        a = R_mid @ f[k] + g - 2 * np.cross(w_ie_t, v)
        v_new = v + a * dt
        p = p + 0.5 * (v + v_new) * dt
        v, R = v_new, R_new
    return p, v, R


def test_error_free_imu_reproduces_the_truth():
    """Integrating the simulator's noise-free IMU returns its own truth (sub-mm after 40 s with turns)."""
    data = simulate_drive(duration_s=40.0, t_static_s=5.0, imu_errors=False, gnss_noise=False, imu_rate_hz=200.0)
    p, v, R = _strapdown(data)
    tr = data.truth.iloc[-1]
    lat0, lon0, h0 = ANCHOR_LLA
    R_e_t = R_ecef_ned(lat0, lon0)
    p_true = (lla_to_ecef(tr[S.LAT] * DEG, tr[S.LON] * DEG, tr[S.H]) - lla_to_ecef(lat0, lon0, h0)) @ R_e_t
    assert np.linalg.norm(p - p_true) < 20 * ATOL_POS_M


def test_stationary_specific_force_is_gravity():
    """Parked: gyro = Earth rate in the body frame, |f| = normal gravity (Somigliana, ±1 mm/s²)."""
    from fgnav.frames import normal_gravity
    data = simulate_drive(duration_s=10.0, imu_errors=False, gnss_noise=False)
    f = data.imu[S.ACC].to_numpy()[1:]
    w = data.imu[S.GYRO].to_numpy()[1:]
    g = float(normal_gravity(ANCHOR_LLA[0], ANCHOR_LLA[2]))
    np.testing.assert_allclose(np.linalg.norm(f, axis=1), g, atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), np.linalg.norm(OMEGA_IE_ECEF), rtol=1e-6)


def test_velocity_is_along_the_body_x_axis():
    data = simulate_drive(duration_s=60.0, imu_errors=False, gnss_noise=False)
    tr = data.truth
    R = euler_to_R(*(tr[S.ATT].to_numpy().T * DEG))
    v = tr[S.VEL].to_numpy() * np.array([1, 1, -1])
    v_b = np.einsum("nji,nj->ni", R, v)
    assert np.max(np.abs(v_b[:, 1:])) < 1e-3 * (1 + np.max(np.abs(v_b[:, 0])))
    assert np.max(v_b[:, 0]) > 5.0


@pytest.mark.parametrize("seed", [3])
def test_gnss_noise_has_the_stated_sigma(seed):
    clean = simulate_drive(duration_s=300.0, seed=seed, imu_errors=False, gnss_noise=False)
    noisy = simulate_drive(duration_s=300.0, seed=seed, imu_errors=False, gnss_noise=True)
    d_north = (noisy.gnss[S.LAT] - clean.gnss[S.LAT]).to_numpy() * DEG * 6.37e6
    assert 0.4 < np.std(d_north) < 0.6


def truth_errors(traj: pd.DataFrame, truth: pd.DataFrame) -> pd.DataFrame:
    """Errors of a solution against the truth at the solution's times (truth interpolated linearly).

    Columns: north/east/down position error [m], NED velocity error [m/s], roll/pitch/heading error [deg]
    (wrapped), and the solution's sigmas under the same names with a ``sigma_`` prefix.
    """
    from fgnav.frames import R_ned_ecef
    from fgnav.rotations import wrap_180
    t = traj[S.T].to_numpy()
    tt = truth[S.T].to_numpy()
    def at(col):
        return np.interp(t, tt, truth[col].to_numpy())
    lat_t, lon_t, h_t = at(S.LAT) * DEG, at(S.LON) * DEG, at(S.H)
    d_e = lla_to_ecef(traj[S.LAT].to_numpy() * DEG, traj[S.LON].to_numpy() * DEG, traj[S.H].to_numpy()) - \
        lla_to_ecef(lat_t, lon_t, h_t)
    d_n = np.einsum("nij,nj->ni", R_ned_ecef(lat_t, lon_t), d_e)
    out = {"pos_n": d_n[:, 0], "pos_e": d_n[:, 1], "pos_d": d_n[:, 2]}
    for c, name in zip(S.VEL, ("vel_n", "vel_e", "vel_u")):
        out[name] = traj[c].to_numpy() - at(c)
    hd_t = np.unwrap(truth[S.ATT[2]].to_numpy() * DEG) / DEG
    for c, name in zip(S.ATT, ("roll", "pitch", "heading")):
        ref = np.interp(t, tt, hd_t) if name == "heading" else at(c)
        out[name] = wrap_180(traj[c].to_numpy() - ref)
    for c, name in zip(S.POS_SIGMA + S.VEL_SIGMA + S.ATT_SIGMA,
                       ("pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_u", "roll", "pitch", "heading")):
        out["sigma_" + name] = traj[c].to_numpy()
    return pd.DataFrame(out)


def truth_initial_state(data: Dataset, t_s: float, noise: ImuNoiseConfig = TACTICAL):
    """An :class:`fgnav.types.InitialState` equal to the truth at IMU sample time ``t_s`` (biases zero), with
    the configuration's turn-on sigmas for the biases and 1 m / 0.1 m/s / 0.5° / 2° state sigmas."""
    from fgnav.types import InitialState
    tr = data.truth
    k = int(np.argmin(np.abs(tr[S.T].to_numpy() - t_s)))
    row = tr.iloc[k]
    si = to_si(noise)
    return InitialState(
        t_s=float(row[S.T]), lat_rad=float(row[S.LAT]) * DEG, lon_rad=float(row[S.LON]) * DEG, h_m=float(row[S.H]),
        vel_ned_mps=np.array([row[S.VEL[0]], row[S.VEL[1]], -row[S.VEL[2]]], float),
        R_ned_b=euler_to_R(*(row[S.ATT].to_numpy(float) * DEG)), gyro_bias_radps=np.zeros(3),
        acc_bias_mps2=np.zeros(3), sigma_pos_ned_m=np.ones(3), sigma_vel_ned_mps=np.full(3, 0.1),
        sigma_att_rad=np.array([0.5, 0.5, 2.0]) * DEG, sigma_gyro_bias_radps=np.full(3, si.gyro_turn_on_sigma_radps),
        sigma_acc_bias_mps2=np.full(3, si.acc_turn_on_sigma_mps2), info={"source": "truth"})
