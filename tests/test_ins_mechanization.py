"""Strapdown mechanization against closed-form motions on the rotating WGS84 Earth."""

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.constants import DEG, OMEGA_IE_RADPS
from fgnav.frames import R_ecef_ned, gravitation_ecef, gravity_ecef, lla_to_ecef, radii_of_curvature
from fgnav.ins.mechanization import mechanize, outputs
from fgnav.rotations import R_to_quat, euler_to_R, log_so3, quat_to_R

ATOL_POS_M = 0.005       # 5 mm after 300 s of free inertial navigation
ATOL_VEL_MPS = 1e-4
ATOL_ATT_RAD = 1e-8
DT_S = 0.005             # 200 Hz
DURATION_S = 300.0


def _parallel_motion(lat_rad, h_m, v_east_mps, R_n_b, t_s):
    """Closed form: constant east speed along a parallel at constant height, constant attitude in NED.

    The NED frame rotates about the Earth axis at λ̇ + Ω relative to inertial space, so body rate and specific
    force are constant in the body frame: ω_ib^b = R_b_e (0, 0, λ̇ + Ω), f^b = R_b_e (−W² ρ − G(r)).
    Returns (pos_ecef (n, 3), vel_ecef (n, 3), R_e_b (n, 3, 3), omega_ib_b (3,), f_ib_b (3,)).
    """
    _, n_m = radii_of_curvature(lat_rad)
    lon_rate = v_east_mps / ((n_m + h_m) * np.cos(lat_rad))
    lon = 0.3 + lon_rate * t_s
    pos = lla_to_ecef(np.full_like(t_s, lat_rad), lon, np.full_like(t_s, h_m))
    R_e_n = R_ecef_ned(np.full_like(t_s, lat_rad), lon)
    vel = R_e_n[:, :, 1] * v_east_mps
    R_e_b = R_e_n @ R_n_b
    w_total = lon_rate + OMEGA_IE_RADPS
    omega_b = R_e_b[0].T @ np.array([0.0, 0.0, w_total])
    a_i = -w_total**2 * np.array([pos[0, 0], pos[0, 1], 0.0])
    f_b = R_e_b[0].T @ (a_i - gravitation_ecef(pos[0]))
    return pos, vel, R_e_b, omega_b, f_b


@pytest.mark.parametrize("v_east", [0.0, 25.0])
@pytest.mark.parametrize("coning", [True, False])
def test_closed_form_parallel_motion(v_east, coning):
    lat = 47.0 * DEG
    R_n_b = euler_to_R(2.0 * DEG, -3.0 * DEG, 90.0 * DEG)
    n = int(DURATION_S / DT_S)
    t = np.arange(n + 1) * DT_S
    pos, vel, R_e_b, w_b, f_b = _parallel_motion(lat, 350.0, v_east, R_n_b, t)
    r, v, q = mechanize(pos[0], vel[0], R_to_quat(R_e_b[0]), np.full(n, DT_S), np.tile(w_b, (n, 1)),
                        np.tile(f_b, (n, 1)), coning=coning)
    assert np.linalg.norm(r[-1] - pos[-1]) < ATOL_POS_M
    assert np.linalg.norm(v[-1] - vel[-1]) < ATOL_VEL_MPS
    assert np.linalg.norm(log_so3(quat_to_R(q[-1]).T @ R_e_b[-1])) < ATOL_ATT_RAD


def test_stationary_specific_force_is_minus_gravity():
    """At rest the specific force is −γ^e (gravity incl. centrifugal): one step keeps v = 0 to 1e-9 m/s."""
    pos = lla_to_ecef(30 * DEG, 10 * DEG, 0.0)
    R_e_b = R_ecef_ned(30 * DEG, 10 * DEG) @ euler_to_R(0.0, 0.0, 0.0)
    f_b = -R_e_b.T @ gravity_ecef(pos)
    w_b = R_e_b.T @ np.array([0, 0, OMEGA_IE_RADPS])
    r, v, q = mechanize(pos, np.zeros(3), R_to_quat(R_e_b), np.full(200, DT_S), np.tile(w_b, (200, 1)),
                        np.tile(f_b, (200, 1)))
    assert np.max(np.abs(v)) < 1e-9


def test_bias_and_scale_correction_step1():
    """Step 1: a biased and scaled gyro/accel gives the same result as the ideal one once corrected."""
    lat = 10 * DEG
    R_n_b = euler_to_R(0.0, 0.0, 30 * DEG)
    n = 2000
    t = np.arange(n + 1) * DT_S
    pos, vel, R_e_b, w_b, f_b = _parallel_motion(lat, 0.0, 15.0, R_n_b, t)
    bg, ba = np.array([1e-4, -2e-4, 3e-4]), np.array([0.02, -0.01, 0.03])
    sg, sa = np.array([1e-3, -2e-3, 5e-4]), np.array([-1e-3, 2e-3, 1e-3])
    w_raw = w_b * (1 + sg) + bg
    f_raw = f_b * (1 + sa) + ba
    r, v, q = mechanize(pos[0], vel[0], R_to_quat(R_e_b[0]), np.full(n, DT_S), np.tile(w_raw, (n, 1)),
                        np.tile(f_raw, (n, 1)), bg, ba, sg, sa)
    assert np.linalg.norm(r[-1] - pos[-1]) < ATOL_POS_M


def test_outputs_round_trip():
    lat, lon, h = 0.7, -1.2, 123.0
    R_n_b = euler_to_R(0.1, -0.2, 2.5)
    pos = lla_to_ecef(lat, lon, h)
    R_e_b = R_ecef_ned(lat, lon) @ R_n_b
    v_ned = np.array([1.0, -2.0, 0.5])
    la, lo, hh, vn, Rn, eul = outputs(pos, R_ecef_ned(lat, lon) @ v_ned, R_to_quat(R_e_b))
    np.testing.assert_allclose([la[0], lo[0], hh[0]], [lat, lon, h], atol=1e-9)
    np.testing.assert_allclose(vn[0], v_ned, atol=1e-12)
    np.testing.assert_allclose(eul[0], [0.1, -0.2, 2.5], atol=1e-12)


# --- rotation compensation of the specific force (step 4) ---------------------------------------------------------

#: a fast constant rotation for one step (10 rad/s at 200 Hz: |Δθ| = 0.05 rad) and a large specific force
STEP_RATE_RADPS = np.array([6.0, -3.0, 7.5])
STEP_FORCE_MPS2 = np.array([4.0, 12.0, -9.0])
#: Gauss-Legendre nodes of the reference integral ∫ R_e_b(τ) f dτ over the step
N_NODES_REFERENCE = 12
#: free INS over a figure-8 from exact increments: max horizontal drift [m] in 58 s (second-order form: 0.32 mm)
ATOL_FIGURE8_DRIFT_M = 1e-4


def test_specific_force_increment_third_order():
    """Step 4 against the exact integral of the rotating attitude over one step with constant body rate and
    specific force: R_e_b(τ) = exp(−[ω_ie τ ×]) R_e_b,0 exp([ω_ib τ ×]) (e-frame rotating with the Earth).

    The first term the mechanization omits is ([Δθ ×]³ / 24) Δv, of size |Δθ|³ |Δv| / 24; the second-order form
    (without ⅙ [Δθ ×]²) would leave |Δθ|² |Δv| / 6, 9 times the tolerance of twice the omitted term.
    """
    from fgnav.ins.mechanization import mech_step, mech_workspace  # noqa: PLC0415
    from fgnav.rotations import exp_so3  # noqa: PLC0415
    pos = lla_to_ecef(40 * DEG, 20 * DEG, 100.0)
    R0 = R_ecef_ned(40 * DEG, 20 * DEG) @ euler_to_R(5 * DEG, -10 * DEG, 60 * DEG)
    dth, dv = STEP_RATE_RADPS * DT_S, STEP_FORCE_MPS2 * DT_S
    x, w = np.polynomial.legendre.leggauss(N_NODES_REFERENCE)
    tau = 0.5 * DT_S * (x + 1.0)
    w_ie = np.array([0.0, 0.0, OMEGA_IE_RADPS])
    ref = sum(0.5 * DT_S * wk * exp_so3(-w_ie * tk) @ R0 @ exp_so3(STEP_RATE_RADPS * tk) @ STEP_FORCE_MPS2
              for tk, wk in zip(tau, w))
    R, t4a, t4b, fe, _, _ = mech_workspace()
    mech_step(pos.copy(), np.zeros(3), R_to_quat(R0), dth, dv, DT_S, R, t4a, t4b, fe)
    omitted = np.linalg.norm(dth) ** 3 * np.linalg.norm(dv) / 24.0
    assert np.linalg.norm(fe * DT_S - ref) < 2.0 * omitted


def test_free_ins_figure8_drift_from_exact_increments():
    """A free INS from the true state over a 15 m figure-8 at 5 m/s (1.7 m/s² centripetal, 0.33 rad/s) and 20 s
    straight, on the simulator's exact 200 Hz increments, stays within 0.1 mm horizontally (measured 0.008 mm; 0.32 mm
    with the second-order rotation compensation)."""
    from fgnav.frames import R_ned_ecef, ecef_to_lla  # noqa: PLC0415
    from fgnav.sim import perfect_imu  # noqa: PLC0415
    from fgnav.sim.trajectory import Figure8, Straight, from_segments  # noqa: PLC0415
    traj = from_segments([Figure8(15.0, 5.0), Straight(20.0)], (51.0 * DEG, -114.0 * DEG, 1100.0), speed0_mps=5.0)
    imu = perfect_imu(traj, 1.0 / DT_S)
    t = np.concatenate([[traj.t_start_s], imu[S.T].to_numpy()])
    t0 = t[:1]
    r, _, _ = mechanize(traj.pos_ecef(t0)[0], traj.vel_ecef(t0)[0], R_to_quat(traj.R_ecef_b(t0)[0]), np.diff(t),
                        imu[S.GYRO].to_numpy(), imu[S.ACC].to_numpy())
    r_true = traj.pos_ecef(t[1:])
    lat, lon, _ = ecef_to_lla(r_true)
    e = np.einsum("nij,nj->ni", R_ned_ecef(lat, lon), r - r_true)
    assert np.hypot(e[:, 0], e[:, 1]).max() < ATOL_FIGURE8_DRIFT_M
