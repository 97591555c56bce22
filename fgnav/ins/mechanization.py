"""e-frame strapdown mechanization (thesis "e-frame mechanization (Schwarz & Wei)", steps 1-7).

State: position ``r_e`` [m], velocity ``v_e`` [m/s] relative to the Earth in ECEF, attitude quaternion ``q_e_b``
(scalar first, ``R_e_b = quat_to_R(q_e_b)``). One IMU step of length Δt with mean rates ω̃, f̃ over the step:

1. sensor correction: Δθ_ib = (ω̃ − b_g) Δt / (1 + s_g), Δv_f = (f̃ − b_a) Δt / (1 + s_a) (per axis);
   optional coning/sculling with the previous step's increments (Savage; as KF-GINS):
   Δθ += (1/12) Δθ_prev × Δθ,  Δv += (1/12)(Δθ_prev × Δv + Δv_prev × Δθ);
2. Earth rate: Δθ_eb = Δθ_ib − R_e_bᵀ ω_ie^e Δt;
3. attitude, exact form of steps 2-3: q_e_b ← q(−ω_ie^e Δt) ⊗ q_e_b ⊗ q(Δθ_ib) with the sin/cos quaternion of a
   rotation vector (the left factor is the Earth's rotation over Δt, so no small-angle split of steps 2-3 is made);
4. specific force to e with rotation compensation to third order:
   Δv_f^e = R_e_b,k−1 (I + ½[Δθ_eb ×] + ⅙[Δθ_eb ×]²) Δv_f: with R_e_b(τ) = R_e_b,k−1 exp([ω_eb τ ×]) and
   constant ω_eb, f over the step, ∫_0^Δt R_e_b f dτ = R_e_b,k−1 Σ_n [Δθ_eb ×]^n / (n+1)! Δv_f, kept to n = 2
   (the n = 2 term is the third-order one; without it a free INS from the true state drifts by up to 1 mm in 60 s
   of turns at 200 Hz on exact increments, ``bench/bench_ekf.py outage-exact``);
5. Coriolis and gravity: Δv^e = Δv_f^e − 2 Ω_ie v_mid Δt + γ^e(r_mid) Δt, with γ^e = gravitation + centrifugal
   (:func:`fgnav.frames.gravity_ecef`), evaluated at the predicted mid-step position/velocity (second order);
6. v_k = v_k−1 + Δv^e;  r_k = r_k−1 + ½ (v_k + v_k−1) Δt;
7. output (lat, lon, h) and R_ned_b = R_ned_e R_e_b (:func:`outputs`).

The loops are numba-compiled (``cache=True``); :func:`mechanize` is the array interface.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..constants import OMEGA_IE_RADPS, WGS84_A_M, WGS84_GM_M3PS2, WGS84_J2
from ..frames import ecef_to_lla, R_ned_ecef
from ..rotations import R_to_euler, quat_to_R


@njit(cache=True, inline="always")
def _gravity(r0, r1, r2):
    """Gravity (gravitation J2 + centrifugal) in ECEF [m/s²], as :func:`fgnav.frames.gravity_ecef`."""
    rn2 = r0 * r0 + r1 * r1 + r2 * r2
    rn = math.sqrt(rn2)
    z2 = r2 * r2 / rn2
    k = 1.5 * WGS84_J2 * WGS84_A_M * WGS84_A_M / rn2
    c = -WGS84_GM_M3PS2 / (rn2 * rn)
    w2 = OMEGA_IE_RADPS * OMEGA_IE_RADPS
    g0 = c * r0 * (1.0 + k * (1.0 - 5.0 * z2)) + w2 * r0
    g1 = c * r1 * (1.0 + k * (1.0 - 5.0 * z2)) + w2 * r1
    g2 = c * r2 * (1.0 + k * (3.0 - 5.0 * z2))
    return g0, g1, g2


@njit(cache=True, inline="always")
def _quat_rotvec(x, y, z, out):
    th2 = x * x + y * y + z * z
    th = math.sqrt(th2)
    if th < 1e-8:
        k = 0.5 - th2 / 48.0
        out[0] = 1.0 - th2 / 8.0
    else:
        k = math.sin(0.5 * th) / th
        out[0] = math.cos(0.5 * th)
    out[1] = k * x
    out[2] = k * y
    out[3] = k * z


@njit(cache=True, inline="always")
def _qmul(p, q, out):
    w = p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3]
    x = p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2]
    y = p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1]
    z = p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]
    out[0] = w
    out[1] = x
    out[2] = y
    out[3] = z


@njit(cache=True, inline="always")
def quat_to_R_nb(q, R):
    """R_a_b (3, 3) from q_a_b, written into R (numba)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)


@njit(cache=True)
def mech_step(r, v, q, dth, dv, dt, R, tmp4a, tmp4b, fe_out):
    """One mechanization step (steps 2-6) from CORRECTED increments, in place.

    Parameters
    ----------
    r, v : (3,) ECEF position [m] and velocity [m/s], updated in place
    q : (4,) q_e_b, updated in place
    dth, dv : (3,) corrected (and coning/sculling-compensated) increments Δθ_ib^b [rad], Δv_f^b [m/s]
    dt : step length [s]
    R : (3, 3) work array; holds R_e_b at the START of the step on return
    tmp4a, tmp4b : (4,) work arrays
    fe_out : (3,) receives the mean specific force in ECEF over the step, Δv_f^e / Δt [m/s²]
    """
    quat_to_R_nb(q, R)
    we = OMEGA_IE_RADPS * dt
    # step 2: Δθ_eb = Δθ_ib − R_e_bᵀ ω_ie Δt  (ω_ie^e = (0, 0, Ω))
    e0 = dth[0] - R[2, 0] * we
    e1 = dth[1] - R[2, 1] * we
    e2 = dth[2] - R[2, 2] * we
    # step 4: rotation compensation (I + ½[Δθ_eb ×] + ⅙[Δθ_eb ×]²) Δv_f, then to e
    x0 = e1 * dv[2] - e2 * dv[1]
    x1 = e2 * dv[0] - e0 * dv[2]
    x2 = e0 * dv[1] - e1 * dv[0]
    c0 = dv[0] + 0.5 * x0 + (e1 * x2 - e2 * x1) / 6.0
    c1 = dv[1] + 0.5 * x1 + (e2 * x0 - e0 * x2) / 6.0
    c2 = dv[2] + 0.5 * x2 + (e0 * x1 - e1 * x0) / 6.0
    f0 = R[0, 0] * c0 + R[0, 1] * c1 + R[0, 2] * c2
    f1 = R[1, 0] * c0 + R[1, 1] * c1 + R[1, 2] * c2
    f2 = R[2, 0] * c0 + R[2, 1] * c1 + R[2, 2] * c2
    fe_out[0] = f0 / dt
    fe_out[1] = f1 / dt
    fe_out[2] = f2 / dt
    # step 3: q ← q(−ω_ie Δt) ⊗ q ⊗ q(Δθ_ib)
    _quat_rotvec(dth[0], dth[1], dth[2], tmp4a)
    _qmul(q, tmp4a, tmp4b)
    tmp4a[0] = math.cos(0.5 * we)
    tmp4a[1] = 0.0
    tmp4a[2] = 0.0
    tmp4a[3] = -math.sin(0.5 * we)
    _qmul(tmp4a, tmp4b, q)
    nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] /= nq
    # step 5: Coriolis and gravity at the predicted mid-step state
    g0, g1, g2 = _gravity(r[0] + 0.5 * v[0] * dt, r[1] + 0.5 * v[1] * dt, r[2] + 0.5 * v[2] * dt)
    # first-stage predictor of the mid-step velocity, Coriolis −2 ω_ie × v: (2Ω v_y, −2Ω v_x, 0)
    m0 = v[0] + 0.5 * (f0 + g0 * dt + 2.0 * we * v[1])
    m1 = v[1] + 0.5 * (f1 + g1 * dt - 2.0 * we * v[0])
    d0 = f0 + (g0 + 2.0 * OMEGA_IE_RADPS * m1) * dt
    d1 = f1 + (g1 - 2.0 * OMEGA_IE_RADPS * m0) * dt
    d2 = f2 + g2 * dt
    # step 6: velocity, trapezoidal position
    r[0] += (v[0] + 0.5 * d0) * dt
    r[1] += (v[1] + 0.5 * d1) * dt
    r[2] += (v[2] + 0.5 * d2) * dt
    v[0] += d0
    v[1] += d1
    v[2] += d2


@njit(cache=True)
def correct_increments(gyro, acc, dt, bg, ba, sg, sa, prev_dth, prev_dv, coning, dth, dv):
    """Step 1: bias/scale correction of one sample's mean rates into increments, plus coning/sculling.

    gyro, acc : (3,) raw mean rates; bg, ba : (3,) total biases; sg, sa : (3,) scale factors [-];
    prev_dth, prev_dv : (3,) previous corrected (uncompensated) increments, overwritten with this step's;
    dth, dv : (3,) outputs (compensated increments).
    """
    for i in range(3):
        dth[i] = (gyro[i] - bg[i]) * dt / (1.0 + sg[i])
        dv[i] = (acc[i] - ba[i]) * dt / (1.0 + sa[i])
    if coning:
        p0, p1, p2 = prev_dth[0], prev_dth[1], prev_dth[2]
        u0, u1, u2 = prev_dv[0], prev_dv[1], prev_dv[2]
        a0, a1, a2 = dth[0], dth[1], dth[2]
        b0, b1, b2 = dv[0], dv[1], dv[2]
        for i in range(3):
            prev_dth[i] = dth[i]
            prev_dv[i] = dv[i]
        # (1/12) Δθ_prev × Δθ
        dth[0] = a0 + (p1 * a2 - p2 * a1) / 12.0
        dth[1] = a1 + (p2 * a0 - p0 * a2) / 12.0
        dth[2] = a2 + (p0 * a1 - p1 * a0) / 12.0
        # (1/12)(Δθ_prev × Δv + Δv_prev × Δθ)
        dv[0] = b0 + ((p1 * b2 - p2 * b1) + (u1 * a2 - u2 * a1)) / 12.0
        dv[1] = b1 + ((p2 * b0 - p0 * b2) + (u2 * a0 - u0 * a2)) / 12.0
        dv[2] = b2 + ((p0 * b1 - p1 * b0) + (u0 * a1 - u1 * a0)) / 12.0
    else:
        for i in range(3):
            prev_dth[i] = dth[i]
            prev_dv[i] = dv[i]


@njit(cache=True)
def mech_workspace():
    """Scratch arrays of :func:`correct_increments` + :func:`mech_step`: (R (3, 3), tmp4a (4,), tmp4b (4,),
    fe (3,), dth (3,), dv (3,))."""
    return np.empty((3, 3)), np.empty(4), np.empty(4), np.empty(3), np.empty(3), np.empty(3)


@njit(cache=True)
def _mechanize_loop(r, v, q, dts, gyro, acc, bg, ba, sg, sa, coning, out_r, out_v, out_q):
    R, t4a, t4b, fe, dth, dv = mech_workspace()
    pth = np.zeros(3)
    pdv = np.zeros(3)
    for k in range(dts.size):
        correct_increments(gyro[k], acc[k], dts[k], bg, ba, sg, sa, pth, pdv, coning and k > 0, dth, dv)
        mech_step(r, v, q, dth, dv, dts[k], R, t4a, t4b, fe)
        out_r[k] = r
        out_v[k] = v
        out_q[k] = q


def mechanize(pos_ecef, vel_ecef, q_e_b, dt_s, gyro_radps, acc_mps2, gyro_bias_radps=None, acc_bias_mps2=None,
              gyro_sf=None, acc_sf=None, coning: bool = True):
    """Free-inertial navigation over IMU samples (steps 1-6).

    Parameters
    ----------
    pos_ecef, vel_ecef : (3,) initial ECEF position [m] and velocity [m/s]
    q_e_b : (4,) initial attitude quaternion (scalar first)
    dt_s : (n,) step lengths [s]; gyro_radps, acc_mps2 : (n, 3) raw mean rates over each step, body FRD
    gyro_bias_radps, acc_bias_mps2 : (3,) biases; gyro_sf, acc_sf : (3,) scale factors [-]
    coning : apply coning/sculling compensation

    Returns
    -------
    pos_ecef (n, 3), vel_ecef (n, 3), q_e_b (n, 4) at the end of each step
    """
    n = len(dt_s)
    z = np.zeros(3)
    out_r, out_v, out_q = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 4))
    _mechanize_loop(np.array(pos_ecef, float), np.array(vel_ecef, float), np.array(q_e_b, float),
                    np.ascontiguousarray(dt_s, float), np.ascontiguousarray(gyro_radps, float),
                    np.ascontiguousarray(acc_mps2, float),
                    z if gyro_bias_radps is None else np.asarray(gyro_bias_radps, float),
                    z if acc_bias_mps2 is None else np.asarray(acc_bias_mps2, float),
                    z if gyro_sf is None else np.asarray(gyro_sf, float),
                    z if acc_sf is None else np.asarray(acc_sf, float), bool(coning), out_r, out_v, out_q)
    return out_r, out_v, out_q


def outputs(pos_ecef, vel_ecef, q_e_b):
    """Step 7: (lat_rad, lon_rad, h_m, vel_ned (n, 3), R_ned_b (n, 3, 3), euler (n, 3) roll/pitch/heading [rad])."""
    pos_ecef = np.atleast_2d(pos_ecef)
    lat, lon, h = ecef_to_lla(pos_ecef)
    R_n_e = R_ned_ecef(lat, lon)
    vel_ned = np.einsum("nij,nj->ni", R_n_e, np.atleast_2d(vel_ecef))
    R_n_b = R_n_e @ quat_to_R(np.atleast_2d(q_e_b))
    return lat, lon, h, vel_ned, R_n_b, R_to_euler(R_n_b)
