"""Continuous-time trajectories for exact IMU and GNSS synthesis.

A :class:`Trajectory` is a pair of quintic B-splines over time:

- ``pos_t(t)``: position of the IMU in a fixed tangent frame ``t`` [m] — the NED axes at an anchor point,
  fixed to the Earth, so that ``pos_ecef = pos0_ecef + R_ecef_t @ pos_t`` is an exact linear map and the
  spline's derivatives are the e-frame velocity and acceleration;
- ``euler_t(t)``: roll, pitch and (unwrapped) heading [rad] of ``R_t_b`` (z-y-x, as in :mod:`fgnav.rotations`);
  Euler angles are singular at pitch ±90°, which no ground vehicle reaches.

Because ``t`` is fixed in the e-frame, ``ω_eb^b`` is the body rate of the Euler-angle spline and
``ω_ib^b = R_b_e ω_ie^e + ω_eb^b``; the specific force is ``f^e = r̈^e + 2 Ω_ie ṙ^e − g^e(r)`` (thesis eq. 2.28,
e-frame form), with :func:`fgnav.frames.gravity_ecef` — the same Earth model the mechanization uses.

Trajectories are built from segments (:func:`from_segments`: straight, turn, stop, climb, figure-8) or fitted to a
reference trajectory (:func:`from_reference`: a penalised least-squares quintic spline through positions,
velocities and attitude).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import scipy.sparse as sp
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import BSpline, make_interp_spline
from scipy.sparse.linalg import spsolve

from .. import frames
from .. import schema as S
from ..constants import DEG, OMEGA_IE_ECEF, STANDARD_GRAVITY_MPS2
from ..rotations import R_to_euler, euler_to_R

SPLINE_DEGREE = 5


def euler_rates_to_body_rate(euler_rad, euler_dot_radps):
    """Body angular rate of ``R_a_b`` [rad/s] from z-y-x Euler angles and their rates, shape (n, 3).

    ``ω_ab^b = [φ̇ − ψ̇ sin θ, θ̇ cos φ + ψ̇ sin φ cos θ, −θ̇ sin φ + ψ̇ cos φ cos θ]`` (Groves 2013 eq. 2.58 inverted).
    """
    e = np.asarray(euler_rad, float)
    d = np.asarray(euler_dot_radps, float)
    sr, cr = np.sin(e[..., 0]), np.cos(e[..., 0])
    sp_, cp = np.sin(e[..., 1]), np.cos(e[..., 1])
    return np.stack([
        d[..., 0] - d[..., 2] * sp_,
        d[..., 1] * cr + d[..., 2] * sr * cp,
        -d[..., 1] * sr + d[..., 2] * cr * cp,
    ], axis=-1)


@dataclass
class Trajectory:
    """A smooth IMU trajectory over ``[t_start_s, t_end_s]`` (see the module docstring).

    Attributes
    ----------
    pos_spline : BSpline, values (3,) — IMU position in the tangent frame ``t`` (NED at the anchor) [m]
    euler_spline : BSpline, values (3,) — roll, pitch, unwrapped heading of ``R_t_b`` [rad]
    anchor_lla : (lat_rad, lon_rad, h_m) of the tangent-frame origin
    info : provenance and fit figures (e.g. fit residual RMS)
    """

    pos_spline: BSpline
    euler_spline: BSpline
    anchor_lla: tuple[float, float, float]
    info: dict = field(default_factory=dict)

    def __post_init__(self):
        self.pos0_ecef = frames.lla_to_ecef(*self.anchor_lla)
        self.R_ecef_t = frames.R_ecef_ned(self.anchor_lla[0], self.anchor_lla[1])

    @property
    def t_start_s(self) -> float:
        k = self.pos_spline.k
        return float(self.pos_spline.t[k])

    @property
    def t_end_s(self) -> float:
        k = self.pos_spline.k
        return float(self.pos_spline.t[-k - 1])

    # --- kinematics ------------------------------------------------------------------------------------------
    def pos_ecef(self, t_s) -> np.ndarray:
        """IMU position, ECEF [m], shape (n, 3)."""
        return self.pos0_ecef + self.pos_spline(np.asarray(t_s, float)) @ self.R_ecef_t.T

    def vel_ecef(self, t_s) -> np.ndarray:
        """IMU velocity relative to the Earth, ECEF axes [m/s], shape (n, 3)."""
        return self.pos_spline(np.asarray(t_s, float), 1) @ self.R_ecef_t.T

    def acc_ecef(self, t_s) -> np.ndarray:
        """Second time derivative of the ECEF position [m/s²], shape (n, 3)."""
        return self.pos_spline(np.asarray(t_s, float), 2) @ self.R_ecef_t.T

    def R_ecef_b(self, t_s) -> np.ndarray:
        """Attitude ``R_ecef_b``, shape (n, 3, 3)."""
        e = self.euler_spline(np.asarray(t_s, float))
        return self.R_ecef_t @ euler_to_R(e[..., 0], e[..., 1], e[..., 2])

    def omega_eb_b(self, t_s) -> np.ndarray:
        """Body rate relative to the Earth [rad/s], shape (n, 3)."""
        t = np.asarray(t_s, float)
        return euler_rates_to_body_rate(self.euler_spline(t), self.euler_spline(t, 1))

    def lla(self, t_s):
        """(lat_rad, lon_rad, h_m) of the IMU, each shape (n,)."""
        return frames.ecef_to_lla(self.pos_ecef(t_s))

    def R_ned_b(self, t_s) -> np.ndarray:
        """Attitude relative to the local NED at the current position, shape (n, 3, 3)."""
        lat, lon, _ = self.lla(t_s)
        return frames.R_ned_ecef(lat, lon) @ self.R_ecef_b(t_s)

    def kinematics(self, t_s) -> dict:
        """Everything the IMU synthesis needs at times ``t_s`` (n,): ``pos_ecef, vel_ecef, R_ecef_b, omega_ib_b,
        f_ib_b`` (e-frame equations, thesis eq. 2.28)."""
        t = np.asarray(t_s, float)
        p_t = self.pos_spline(t)
        v_t = self.pos_spline(t, 1)
        a_t = self.pos_spline(t, 2)
        e = self.euler_spline(t)
        R_t_b = euler_to_R(e[:, 0], e[:, 1], e[:, 2])
        omega_tb_b = euler_rates_to_body_rate(e, self.euler_spline(t, 1))
        pos_ecef = self.pos0_ecef + p_t @ self.R_ecef_t.T
        vel_ecef = v_t @ self.R_ecef_t.T
        acc_ecef = a_t @ self.R_ecef_t.T
        # f^e = r̈ + 2 ω_ie × ṙ − g(r); g includes the centrifugal term (thesis eq. 2.28)
        f_ecef = acc_ecef + 2.0 * np.cross(OMEGA_IE_ECEF, vel_ecef) - frames.gravity_ecef(pos_ecef)
        R_ecef_b = self.R_ecef_t @ R_t_b
        f_ib_b = np.einsum("nji,nj->ni", R_ecef_b, f_ecef)
        omega_ie_b = OMEGA_IE_ECEF @ R_ecef_b  # R_b_e ω_ie^e, row form
        return dict(pos_ecef=pos_ecef, vel_ecef=vel_ecef, R_ecef_b=R_ecef_b, omega_ib_b=omega_ie_b + omega_tb_b,
                    omega_eb_b=omega_tb_b, f_ib_b=f_ib_b)

    def truth(self, t_s, lever_arm_b_m=None) -> pd.DataFrame:
        """Truth DataFrame (:data:`fgnav.schema.TRUTH_REQUIRED` + velocity + attitude) at ``t_s``.

        ``lever_arm_b_m`` (3,) moves the point from the IMU to another point fixed in the body (e.g. the antenna).
        """
        t = np.asarray(t_s, float)
        pos = self.pos_ecef(t)
        vel = self.vel_ecef(t)
        R_e_b = self.R_ecef_b(t)
        if lever_arm_b_m is not None:
            la = np.asarray(lever_arm_b_m, float)
            pos = pos + R_e_b @ la
            # antenna velocity v + R_e_b (ω_eb^b × l^b) (thesis GNSS update, lever-arm term)
            vel = vel + np.einsum("nij,nj->ni", R_e_b, np.cross(self.omega_eb_b(t), la))
        lat, lon, h = frames.ecef_to_lla(pos)
        R_n_e = frames.R_ned_ecef(lat, lon)
        vel_ned = np.einsum("nij,nj->ni", R_n_e, vel)
        eul = R_to_euler(R_n_e @ R_e_b)
        return pd.DataFrame({
            S.T: t, S.LAT: lat / DEG, S.LON: lon / DEG, S.H: h,
            S.VEL[0]: vel_ned[:, 0], S.VEL[1]: vel_ned[:, 1], S.VEL[2]: -vel_ned[:, 2],
            S.ATT[0]: eul[:, 0] / DEG, S.ATT[1]: eul[:, 1] / DEG, S.ATT[2]: np.mod(eul[:, 2] / DEG, 360.0),
        })


# --- trajectories from segments ------------------------------------------------------------------------------

#: body roll per g of lateral acceleration in turns (outward lean of a car) [rad/g]
ROLL_PER_G_RAD = 0.05


def _smoothstep(u):
    """C³ ramp 0 -> 1 on u ∈ [0, 1] (septic smootherstep): 35u⁴ − 84u⁵ + 70u⁶ − 20u⁷."""
    u = np.clip(u, 0.0, 1.0)
    return u**4 * (35.0 - 84.0 * u + 70.0 * u**2 - 20.0 * u**3)


def _bump(u):
    """Derivative of :func:`_smoothstep` (integral 1 over [0, 1]): 140 u³ (1 − u)³."""
    u = np.clip(u, 0.0, 1.0)
    return 140.0 * u**3 * (1.0 - u) ** 3


@dataclass(frozen=True)
class Straight:
    """Drive straight for ``duration_s``, changing speed smoothly to ``speed_mps`` (None: keep the speed)."""
    duration_s: float
    speed_mps: float | None = None


@dataclass(frozen=True)
class Turn:
    """Turn by ``angle_deg`` (positive = right, clockwise seen from above) in ``duration_s`` at constant speed."""
    angle_deg: float
    duration_s: float


@dataclass(frozen=True)
class Stop:
    """Brake to standstill (peak deceleration ``decel_mps2``) and stand still for ``duration_s``."""
    duration_s: float
    decel_mps2: float = 2.0


@dataclass(frozen=True)
class Climb:
    """Drive over a hill section that changes the height by ``rise_m`` in ``duration_s`` (pitch rises and returns
    to zero smoothly) at constant speed."""
    rise_m: float
    duration_s: float


@dataclass(frozen=True)
class Figure8:
    """Figure-8 alignment manoeuvre: a full right turn then a full left turn of radius ≈ ``radius_m``."""
    radius_m: float
    speed_mps: float


def _segment_profile(seg, v0, u_t):
    """Speed [m/s], heading change [rad], yaw rate [rad/s], pitch [rad] of one segment on local times ``u_t`` [s]."""
    zero = np.zeros_like(u_t)
    if isinstance(seg, Straight):
        v1 = v0 if seg.speed_mps is None else seg.speed_mps
        v = v0 + (v1 - v0) * _smoothstep(u_t / seg.duration_s)
        return v, zero, zero, zero
    if isinstance(seg, Turn):
        a = seg.angle_deg * DEG
        u = u_t / seg.duration_s
        return np.full_like(u_t, v0), a * _smoothstep(u), a * _bump(u) / seg.duration_s, zero
    if isinstance(seg, Climb):
        u = u_t / seg.duration_s
        shape = 64.0 * np.clip(u, 0, 1) ** 3 * (1.0 - np.clip(u, 0, 1)) ** 3  # peak 1 at u = 0.5
        # rise = v T ∫ sin(θp shape) du; ∫ shape du = 64/140; solve for θp by fixed-point on the sine
        theta_p = seg.rise_m / (v0 * seg.duration_s * 64.0 / 140.0)
        uu = np.linspace(0, 1, 2001)
        sh = 64.0 * uu**3 * (1 - uu) ** 3
        for _ in range(20):
            rise = v0 * seg.duration_s * np.trapezoid(np.sin(theta_p * sh), uu)
            theta_p *= seg.rise_m / rise if rise != 0 else 1.0
        return np.full_like(u_t, v0), zero, zero, theta_p * shape
    raise TypeError(f"unknown segment {seg!r}")


def _expand(segments, v_start):
    """Replace Stop and Figure8 by primitive parts; returns a list of (primitive, duration_s)."""
    out = []
    v = v_start
    for seg in segments:
        if isinstance(seg, Stop):
            if v > 0:
                # smoothstep peak slope 35/16: peak deceleration = 35/16 v / T
                t_dec = 35.0 / 16.0 * v / seg.decel_mps2
                out.append(Straight(t_dec, 0.0))
            if seg.duration_s > 0:
                out.append(Straight(seg.duration_s, 0.0))
            v = 0.0
        elif isinstance(seg, Figure8):
            t_circle = 2.0 * np.pi * seg.radius_m / seg.speed_mps
            if abs(v - seg.speed_mps) > 1e-9:
                raise ValueError(f"Figure8 at {seg.speed_mps} m/s must start at that speed (vehicle at {v} m/s)")
            out += [Turn(360.0, t_circle), Turn(-360.0, t_circle)]
        else:
            if isinstance(seg, Climb) and v <= 0:
                raise ValueError("a Climb segment needs a moving vehicle (speed > 0)")
            out.append(seg)
            if isinstance(seg, Straight) and seg.speed_mps is not None:
                v = seg.speed_mps
    return out


def from_segments(segments, anchor_lla, t_start_s: float = 0.0, heading0_deg: float = 0.0,
                  speed0_mps: float = 0.0, dt_grid_s: float = 0.02) -> Trajectory:
    """Build a trajectory from driving segments.

    Parameters
    ----------
    segments : sequence of :class:`Straight`, :class:`Turn`, :class:`Stop`, :class:`Climb`, :class:`Figure8`
    anchor_lla : (lat_rad, lon_rad, h_m) of the start point
    t_start_s : time of the start [s]
    heading0_deg : initial heading [deg]
    speed0_mps : initial speed [m/s]
    dt_grid_s : grid on which the (C³) speed, heading and pitch profiles are interpolated by quintic splines [s]

    The vehicle's heading equals its course and its pitch the path grade (the non-holonomic constraint holds);
    in turns the body rolls outward by :data:`ROLL_PER_G_RAD` per g of lateral acceleration.
    """
    parts = _expand(list(segments), speed0_mps)
    t_list, v_list, psi_list, psid_list, th_list = [], [], [], [], []
    t0, v0, psi0 = float(t_start_s), float(speed0_mps), float(heading0_deg) * DEG
    for seg in parts:
        dur = seg.duration_s
        n = max(int(np.ceil(dur / dt_grid_s)), 2)
        u = np.linspace(0.0, dur, n + 1)[:-1]
        v, dpsi, psid, th = _segment_profile(seg, v0, u)
        t_list.append(t0 + u)
        v_list.append(v)
        psi_list.append(psi0 + dpsi)
        psid_list.append(psid)
        th_list.append(th)
        v_end, dpsi_end, _, _ = _segment_profile(seg, v0, np.array([dur]))
        v0, psi0 = float(v_end[0]), psi0 + float(dpsi_end[0])
        t0 += dur
    t = np.concatenate(t_list + [[t0]])
    v = np.concatenate(v_list + [[v0]])
    psi = np.concatenate(psi_list + [[psi0]])
    psid = np.concatenate(psid_list + [[0.0]])
    th = np.concatenate(th_list + [[0.0]])
    roll = -ROLL_PER_G_RAD * v * psid / STANDARD_GRAVITY_MPS2
    # heading and pitch are relative to the LOCAL NED at the current position (the road follows the ellipsoid)
    vel_ned = np.stack([v * np.cos(th) * np.cos(psi), v * np.cos(th) * np.sin(psi), -v * np.sin(th)], axis=1)
    lat0, lon0, h0 = (float(x) for x in anchor_lla)
    lat, h = np.full(t.size, lat0), np.full(t.size, h0)
    for _ in range(2):  # geodetic rates depend on lat, h (Groves eq. 2.111); two passes converge far below 1 µm
        m_m, n_m = frames.radii_of_curvature(lat)
        lat = lat0 + cumulative_trapezoid(vel_ned[:, 0] / (m_m + h), t, initial=0.0)
        h = h0 + cumulative_trapezoid(-vel_ned[:, 2], t, initial=0.0)
    m_m, n_m = frames.radii_of_curvature(lat)
    lon = lon0 + cumulative_trapezoid(vel_ned[:, 1] / ((n_m + h) * np.cos(lat)), t, initial=0.0)
    R_t_ned = frames.R_ned_ecef(lat0, lon0) @ frames.R_ecef_ned(lat, lon)
    vel_t = np.einsum("nij,nj->ni", R_t_ned, vel_ned)
    eul = R_to_euler(R_t_ned @ euler_to_R(roll, th, psi))
    eul[:, 2] = np.unwrap(eul[:, 2])
    vel_spline = make_interp_spline(t, vel_t, k=SPLINE_DEGREE)
    pos_spline = vel_spline.antiderivative()
    euler_spline = make_interp_spline(t, eul, k=SPLINE_DEGREE)
    return Trajectory(pos_spline, euler_spline, tuple(float(x) for x in anchor_lla),
                      info={"source": "segments", "n_segments": len(parts)})


def car_drive(anchor_lla, t_start_s: float = 0.0, duration_s: float = 1800.0, heading0_deg: float = 30.0):
    """A car drive of about ``duration_s`` with standstills, turns, stops, hills and a figure-8.

    Starts with 120 s at standstill (alignment), then a figure-8 at 5 m/s, then repeated city/suburban blocks
    (accelerate, turn, climb, stop) until the duration is reached; ends with a stop.
    """
    segs = [Stop(120.0), Straight(6.0, 5.0), Figure8(15.0, 5.0), Straight(10.0, 5.0)]
    block = [Straight(15.0, 14.0), Straight(20.0), Turn(90.0, 8.0), Straight(10.0, 20.0), Climb(25.0, 30.0),
             Straight(20.0), Turn(-45.0, 6.0), Climb(-25.0, 30.0), Straight(15.0, 10.0), Turn(-90.0, 9.0),
             Straight(10.0), Stop(20.0), Straight(12.0, 12.0), Turn(135.0, 14.0), Straight(25.0, 16.0),
             Turn(-60.0, 8.0), Straight(20.0), Stop(15.0)]

    def length(ss):
        return sum(s.duration_s for s in _expand(ss, 0.0))

    base = length(segs)
    blk = length(block)
    n_blocks = max(int((duration_s - base - 10.0) // blk), 0)
    segs = segs + block * n_blocks
    rest = duration_s - length(segs)
    if rest > 0.0:  # every block ends at standstill: fill up with standstill
        segs.append(Stop(rest))
    return from_segments(segs, anchor_lla, t_start_s=t_start_s, heading0_deg=heading0_deg)


# --- trajectories fitted to a reference ----------------------------------------------------------------------

def _clamped_knots(t0: float, t1: float, spacing_s: float, k: int) -> np.ndarray:
    n_int = max(int(np.ceil((t1 - t0) / spacing_s)), 1)
    inner = np.linspace(t0, t1, n_int + 1)
    return np.concatenate([np.full(k, t0), inner, np.full(k, t1)])


def _design(x, knots, k, nu=0):
    """Sparse B-spline design matrix (n_x, n_coef) of the ``nu``-th derivative (nu = 0 or 1).

    First derivative: B'_{i,k} = k [B_{i,k−1} / (t_{i+k} − t_i) − B_{i+1,k−1} / (t_{i+k+1} − t_{i+1})] (de Boor).
    """
    if nu == 0:
        return BSpline.design_matrix(x, knots, k).tocsr()
    n = knots.size - k - 1
    lower = BSpline.design_matrix(x, knots[1:-1], k - 1).tocsr()  # B_{j,k-1}, j = 1 .. n-1
    j = np.arange(1, n)
    d_left = knots[j + k] - knots[j]  # B_{j,k-1} enters B'_{j,k} with +k/(t_{j+k} - t_j) and B'_{j-1,k} with -
    rows = np.concatenate([j - 1, j - 1])
    cols = np.concatenate([j, j - 1])
    vals = np.concatenate([k / d_left, -k / d_left])
    M = sp.csr_matrix((vals, (rows, cols)), shape=(n - 1, n))
    return (lower @ M).tocsr()


def _pspline_fit(knots, k, t_val, y_val, w_val, t_der=None, y_der=None, w_der=None, penalty_w=0.0, order=3):
    """Penalised least-squares spline: minimise Σ w (s(t) − y)² + Σ w' (s'(t) − y')² + penalty_w Σ (Δ^order c)²."""
    n = knots.size - k - 1
    A = _design(t_val, knots, k)
    lhs = A.T @ sp.diags(w_val) @ A
    rhs = A.T @ (w_val[:, None] * y_val)
    if t_der is not None and t_der.size:
        B = _design(t_der, knots, k, nu=1)
        lhs = lhs + B.T @ sp.diags(w_der) @ B
        rhs = rhs + B.T @ (w_der[:, None] * y_der)
    D = sp.eye(n, format="csr")
    for _ in range(order):
        D = D[1:] - D[:-1]
    lhs = lhs + penalty_w * (D.T @ D)
    c = spsolve(lhs.tocsc(), rhs)
    return BSpline(knots, np.asarray(c).reshape(n, -1), k)


#: below this horizontal speed the course is not used for the heading [m/s]
COURSE_MIN_SPEED_MPS = 1.0


def attitude_from_velocity(ref: pd.DataFrame, min_speed_mps: float = COURSE_MIN_SPEED_MPS) -> pd.DataFrame:
    """Add roll/pitch/heading columns to a track with NED velocity columns: heading = course, pitch = flight-path
    angle atan(v_up / v_h), roll = 0 (a car with its axes along its velocity, the non-holonomic constraint).
    Where the speed is below ``min_speed_mps`` the heading is interpolated (unwrapped) between the moving epochs
    and the pitch is held at the nearest moving value."""
    missing = [c for c in S.VEL if c not in ref.columns]
    if missing:
        raise ValueError(f"attitude from the course needs velocity columns, missing {missing}")
    vn, ve, vu = (ref[c].to_numpy(float) for c in S.VEL)
    vh = np.hypot(vn, ve)
    moving = vh >= min_speed_mps
    if moving.sum() < 2:
        raise ValueError(f"attitude from the course needs at least two epochs faster than {min_speed_mps} m/s")
    t = ref[S.T].to_numpy(float)
    psi = np.unwrap(np.arctan2(ve[moving], vn[moving]))
    theta = np.arctan2(vu[moving], vh[moving])
    out = ref.copy()
    out[S.ATT[0]] = 0.0
    out[S.ATT[1]] = np.interp(t, t[moving], theta) / DEG
    out[S.ATT[2]] = np.mod(np.interp(t, t[moving], psi) / DEG, 360.0)
    return out


def from_reference(ref: pd.DataFrame, knot_spacing_s: float = 0.2, sigma_pos_m: float = 0.02,
                   sigma_vel_mps: float = 0.02, sigma_att_deg: float = 0.02, sigma_jerk_mps3: float = 5.0,
                   sigma_ang_jerk_radps3: float = 2.0, anchor_lla=None,
                   attitude_from_course: bool = False) -> Trajectory:
    """Fit a smooth trajectory through a reference (position, velocity and attitude).

    Parameters
    ----------
    ref : truth DataFrame (:data:`fgnav.schema.TRUTH_REQUIRED`; velocity and attitude columns used when present —
        attitude is required), the point the reference refers to becomes the IMU point
    knot_spacing_s : knot spacing of the quintic splines [s] (sets the fit's bandwidth)
    sigma_pos_m, sigma_vel_mps, sigma_att_deg : weights of the reference samples (their assumed noise)
    sigma_jerk_mps3, sigma_ang_jerk_radps3 : prior on the third derivative (P-spline penalty on third differences of
        the coefficients, Eilers & Marx 1996); keeps the fit well posed across gaps
    anchor_lla : tangent-frame origin (default: the first reference position)
    attitude_from_course : a reference without attitude (e.g. an RTK track) gets the attitude of a car that
        follows its velocity (:func:`attitude_from_velocity`)

    The fit residuals (RMS position [m], velocity [m/s], attitude [deg]) are stored in ``info``.
    """
    has_att = all(c in ref.columns for c in S.ATT)
    if not has_att:
        if attitude_from_course:
            ref = attitude_from_velocity(ref)
        else:
            raise ValueError(f"reference trajectory needs attitude columns {S.ATT} "
                             f"(or attitude_from_course=True with velocity columns)")
    t = ref[S.T].to_numpy(float)
    lat = ref[S.LAT].to_numpy(float) * DEG
    lon = ref[S.LON].to_numpy(float) * DEG
    h = ref[S.H].to_numpy(float)
    if anchor_lla is None:
        anchor_lla = (float(lat[0]), float(lon[0]), float(h[0]))
    k = SPLINE_DEGREE
    knots = _clamped_knots(t[0], t[-1], knot_spacing_s, k)
    pos0 = frames.lla_to_ecef(*anchor_lla)
    R_t_e = frames.R_ned_ecef(anchor_lla[0], anchor_lla[1])
    pos_t = (frames.lla_to_ecef(lat, lon, h) - pos0) @ R_t_e.T
    R_t_ned = R_t_e @ frames.R_ecef_ned(lat, lon)
    has_vel = all(c in ref.columns for c in S.VEL)
    t_der = y_der = w_der = None
    if has_vel:
        vel_ned = np.stack([ref[S.VEL[0]], ref[S.VEL[1]], -ref[S.VEL[2]]], axis=1).astype(float)
        ok = np.all(np.isfinite(vel_ned), axis=1)
        t_der = t[ok]
        y_der = np.einsum("nij,nj->ni", R_t_ned[ok], vel_ned[ok])
        w_der = np.full(t_der.size, 1.0 / sigma_vel_mps**2)
    pen_pos = 1.0 / (sigma_jerk_mps3 * knot_spacing_s**3) ** 2
    pos_spline = _pspline_fit(knots, k, t, pos_t, np.full(t.size, 1.0 / sigma_pos_m**2), t_der, y_der, w_der,
                              penalty_w=pen_pos)
    att = np.stack([ref[c].to_numpy(float) for c in S.ATT], axis=1) * DEG
    eul = R_to_euler(R_t_ned @ euler_to_R(att[:, 0], att[:, 1], att[:, 2]))
    eul[:, 2] = np.unwrap(eul[:, 2])
    pen_att = 1.0 / (sigma_ang_jerk_radps3 * knot_spacing_s**3) ** 2
    euler_spline = _pspline_fit(knots, k, t, eul, np.full(t.size, 1.0 / (sigma_att_deg * DEG) ** 2),
                                penalty_w=pen_att)
    traj = Trajectory(pos_spline, euler_spline, tuple(float(x) for x in anchor_lla),
                      info={"source": "reference fit", "knot_spacing_s": knot_spacing_s})
    res_pos = pos_spline(t) - pos_t
    traj.info["fit_pos_rms_m"] = float(np.sqrt(np.mean(np.sum(res_pos**2, axis=1))))
    if has_vel:
        res_vel = pos_spline(t_der, 1) - y_der
        traj.info["fit_vel_rms_mps"] = float(np.sqrt(np.mean(np.sum(res_vel**2, axis=1))))
    fit_R = euler_to_R(*euler_spline(t).T)
    d = np.einsum("nji,njk->nik", fit_R, euler_to_R(*eul.T))
    ang = np.arccos(np.clip((np.trace(d, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))
    traj.info["fit_att_rms_deg"] = float(np.sqrt(np.mean(ang**2)) / DEG)
    return traj
