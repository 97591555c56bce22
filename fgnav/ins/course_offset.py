"""Course offset by acceleration matching: the IMU heading minus the GNSS course for an unknown mounting.

A body mounted at an unknown yaw μ (a phone in a car) has a heading ψ = χ + μ, χ the GNSS course; the kinematic
alignment's ψ = χ is then μ off. The mounting is rigid, so μ is one constant over a window, found by matching the
IMU specific force with the GNSS acceleration, fix interval by fix interval, in the path frame P of the interval
(R_n_P = R_z(χ) R_y(θ_p), χ and θ_p = atan2(−v_D, v_h) of the interval's mean GNSS velocity v̄):

- GNSS side (antenna), interval j between fixes k and k+1 of length Δt:
  y_j = R_P_n (ā_n − γ_n + 2 ω_ie^n × v̄),  ā_n = (v_{k+1} − v_k) / Δt  (the NED velocity equation v̇ = R_n_b f + γ − 2 ω_ie × v
  averaged over the interval; the transport rate, < 2e-4 m/s², neglected);
- IMU side: u_j = mean over the interval of R_bm_b(t) f̃_b(t) (body at the interval's middle, gyros integrated
  over ±Δt/2 only, so a gyro bias of 1 deg/s tilts u_j by < 0.01 deg on average) plus the lever-arm term
  [R_bm_b (ω × l_b)]_{t_k}^{t_{k+1}} / Δt (the antenna's velocity is v_imu + R_n_b (ω × l_b));
- model: y_j + L (ω_z,j / v_h,j) (e_z × y_j) = M u_j + c_z e_z + r_j, M = R_P_b constant (the mounting,
  relative to the path), c_z a vertical offset (the accelerometer bias along gravity; its horizontal part is
  absorbed by M's tilt as in a static alignment), L the IMU's distance ahead of the non-holonomic point: in a turn
  at yaw rate ω_z the IMU's course leads the body's heading by ε = ω_z L / v_h (rigid body, no sideslip at that
  point), so the path frame is turned back by ε; prior L ~ N(0, SIDESLIP_ARM_M²). And a time offset τ
  between the GNSS velocities and the IMU (a receiver's velocity latency, a stamp offset): u_j is the IMU over the
  interval shifted by −τ, u_j + τ ∂u_j/∂τ (numerical derivative over ±:data:`TIME_STEP_S`); prior
  τ ~ N(0, :data:`TIME_OFFSET_SIGMA_S`²).

M is solved as a weighted Wahba problem (SVD, Markley 1988) and refined by Gauss-Newton with the full residual
covariance C_j = C_gnss + C_rot + C_imu per interval:

- C_gnss: the GNSS acceleration, (σ_v,k² + σ_v,k+1²) / Δt² per NED axis (reported or differenced velocities,
  :func:`fgnav.ins.motion_alignment.velocity_sigma`);
- C_rot = [y_j]× diag(0, σ_θ², σ_χ²) [y_j]×ᵀ: the path frame's own error (course σ_χ = σ_v,cross(v̄) / v_h,
  path pitch σ_θ = σ_v,D(v̄) / v_h);
- C_imu = σ_f² / n I, σ_f the interval's sample-to-sample specific-force spread (vibration, sensor noise).
The accelerometer's calibration (u → (I + E) u, each entry of E with the grade's scale-factor sigma: scale factor
and cross-axis sensitivity are one datasheet class) is common to all intervals and enters the sigma only.

The offset's sigma is linear error propagation through the Gauss-Newton step: the GNSS part exactly over the
velocities (shared fixes of neighbouring intervals combined, :func:`~fgnav.ins.motion_alignment.functional_variance`),
the other parts per interval, all scaled by √max(1, χ²_h / (2n − 3)) with χ²_h the horizontal residuals'
normalised sum (the data's own misfit; never below the predicted noise where the velocities state their sigma;
where they do not, speed and course only, the covariances are first scaled per path-frame axis by variance-
component estimation, :func:`_axis_scales`), and by √(Q / (Q − N)), the share of the IMU's own noise in the
excitation the linearisation uses (:func:`excitation`). Without horizontal acceleration (a straight drive at
constant speed) the yaw is unobservable: above :data:`MAX_LINEAR_SIGMA_RAD` the sigma is π. Intervals whose
χ² exceeds :data:`OUTLIER_CHI2` (scaled by the residuals' median) are removed (GNSS outliers, jumps), unless
more than :data:`MAX_OUTLIER_SHARE` of them do (then the model, not the data, is wrong: the residual scale says so).
Windows: :data:`WINDOWS_S` around the alignment epoch over the usable intervals (those before it first, as
:func:`fgnav.ins.motion_alignment._windows`; a standstill has none); the first whose sigma is below
:data:`SIGMA_ENOUGH_RAD` is taken, else the one with the smallest sigma. A window reaching past the epoch uses fixes the estimator processes again.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..constants import DEG, OMEGA_IE_RADPS
from ..rotations import R_to_euler, cross3, euler_to_R, exp_so3, skew, wrap_pi
from .motion_alignment import SIDESLIP_ARM_M, MotionData, functional_variance, velocity_sigma

#: total window lengths tried for the course offset [s] (the offset is constant: long windows are allowed)
WINDOWS_S = (10.0, 20.0, 40.0, 60.0, 90.0, 120.0)
#: the first window whose offset sigma is below this is taken: beyond it the course's own sigma dominates [rad]
SIGMA_ENOUGH_RAD = 1.0 * DEG
#: longest fix interval used for a GNSS acceleration (longer: an outage) [s]
MAX_INTERVAL_S = 2.5
#: largest course sigma of an interval's mean velocity for the small-angle path-frame model [rad]
MAX_COURSE_SIGMA_RAD = 0.2
#: χ² (3 dof, p = 1e-4) above which an interval is an outlier (scaled by median χ² / 2.37, the χ²₃ median)
OUTLIER_CHI2 = 21.1
CHI2_3_MEDIAN = 2.366
#: prior sigma of the GNSS-to-IMU time offset τ (a receiver's velocity latency, a stamp offset) [s]
TIME_OFFSET_SIGMA_S = 0.5
#: step of the numerical derivative ∂u/∂τ [s]
TIME_STEP_S = 0.1
#: at most this share of the intervals is removed as outliers (more: the model is wrong, the residuals say so)
MAX_OUTLIER_SHARE = 0.2
#: fewest intervals for an estimate
MIN_INTERVALS = 5
#: the offset sigma reported when the yaw is unobservable [rad]
SIGMA_UNKNOWN_RAD = np.pi
#: the linearised yaw sigma is trusted up to this; above it (or without significant excitation) the yaw is
#: reported unknown (:data:`SIGMA_UNKNOWN_RAD`) [rad]
MAX_LINEAR_SIGMA_RAD = 0.5
#: sigma of the path pitch where the fixes have no vertical velocity (speed and course only): a main road's grade
#: stays within about ±10 % [rad]
ROAD_GRADE_SIGMA_RAD = 0.1
#: data contradict an assumed mounting yaw when the offset differs from it by more than this many combined sigmas
CONTRADICTION_K = 4.0


@dataclass
class Intervals:
    """Fix intervals of the offset problem (J of them); frames as in the module docstring."""

    k: np.ndarray          # (J,) first fix index of each interval
    t_mid: np.ndarray      # (J,) middle time [s]
    dt: np.ndarray         # (J,) length [s]
    y: np.ndarray          # (J, 3) GNSS specific force, path frame [m/s²]
    u: np.ndarray          # (J, 3) IMU mean specific force, body at the middle [m/s²]
    R_n_P: np.ndarray      # (J, 3, 3) path frame -> NED
    C_gnss: np.ndarray     # (J, 3, 3) covariance of y from the GNSS acceleration [m²/s⁴]
    C_rot: np.ndarray      # (J, 3, 3) covariance from the path frame's course and pitch error [m²/s⁴]
    C_imu: np.ndarray      # (J, 3, 3) covariance of u [m²/s⁴]
    w_over_v: np.ndarray   # (J,) yaw rate / horizontal speed [1/m]
    du_dtau: np.ndarray    # (J, 3) ∂u/∂τ: the IMU interval shifted earlier by τ (GNSS stamps late by τ) [m/s³]
    free: np.ndarray       # (J,) bool: a velocity of the interval has no stated sigma (scale from the residuals)


@dataclass
class OffsetResult:
    """Course offset μ = heading − course [rad] with its sigma [rad], mounting M = R_P_b, tilt sigma of M [rad],
    window (first, last interval middle) [s], intervals used, excitation (RMS horizontal signal-to-noise ratio per
    interval, √((Q − N) / n) of :func:`excitation`, dimensionless), the IMU's distance ahead of the non-holonomic
    point L [m], the GNSS time offset τ [s], the yaw sigma's parts [rad], the course of the epoch's fix and its
    sigma [rad] (:func:`_epoch_course`)."""

    offset_rad: float
    sigma_rad: float
    R_P_b: np.ndarray
    tilt_sigma_rad: float
    window_s: tuple[float, float]
    n_intervals: int
    excitation_snr: float
    imu_ahead_m: float
    time_offset_s: float
    parts_rad: dict
    course_rad: float = np.nan
    course_sigma_rad: float = np.inf


def with_speed_course(d: MotionData, speed_mps: np.ndarray | None, course_rad: np.ndarray | None):
    """(MotionData, scale_free (n,) bool): fixes without a velocity but with a reported speed and course get
    v = speed (cos χ, sin χ, 0) as a reported velocity. Their sigma is not stated: the horizontal one is the
    config's default velocity sigma for the weights only (``scale_free``: the offset's sigma then takes its scale
    from the residuals alone); the vertical one is a road grade, :data:`ROAD_GRADE_SIGMA_RAD` × speed."""
    n = d.g.n
    free = np.zeros(n, bool)
    if speed_mps is None or course_rad is None:
        return d, free
    free = ~d.reported & np.isfinite(speed_mps) & np.isfinite(course_rad)
    if not free.any():
        return d, free
    v = d.v_ned.copy()
    v[free] = np.stack([speed_mps * np.cos(course_rad), speed_mps * np.sin(course_rad), np.zeros(n)], axis=1)[free]
    sv = d.g.sigma_vel_ned_mps.copy()
    sv[free] = np.stack([np.full(n, d.vel_sigma_default_mps), np.full(n, d.vel_sigma_default_mps),
                         ROAD_GRADE_SIGMA_RAD * np.maximum(speed_mps, 1.0)], axis=1)[free]
    g = replace(d.g, vel_ned_mps=np.where(free[:, None], v, d.g.vel_ned_mps), sigma_vel_ned_mps=sv)
    return replace(d, g=g, v_ned=v, speed_h=np.hypot(v[:, 0], v[:, 1]), reported=d.reported | free), free


def _body_mean_force(d: MotionData, ta: float, tb: float, lever_b: np.ndarray):
    """(u (3,), σ_f² / n, yaw rate [rad/s]) over the IMU rows of (ta, tb], body at the middle (module docstring)."""
    rows = np.flatnonzero((d.t > ta) & (d.t <= tb))
    if rows.size < 2 or rows[0] == 0:
        return None
    dts = d.t[rows] - d.t[rows - 1]
    steps = exp_so3(d.gyro[rows] * dts[:, None])                 # R_b(i-1)_b(i), row i's mean rate
    half = exp_so3(d.gyro[rows] * (0.5 * dts)[:, None])
    R = _chain(steps)                                             # R_b(ta)_b(t_i)
    m = rows.size // 2
    R_m = R[m].T                                                  # R_bm_b(ta)
    R_mid = np.einsum("ij,njk,nkl->nil", R_m, R[:-1], half)     # body at each row's middle
    u = np.einsum("nij,nj,n->i", R_mid, d.acc[rows], dts) / dts.sum()
    # antenna velocity v_imu + R_n_b (ω × l_b): its change over the interval, body-middle axes
    w0, w1 = d.gyro[rows[0]], d.gyro[rows[-1]]
    u = u + (R_m @ R[-1] @ cross3(w1, lever_b) - R_m @ cross3(w0, lever_b)) / (tb - ta)
    var_f = float(np.max(np.var(np.diff(d.acc[rows], axis=0), axis=0)) / 2.0) / rows.size if rows.size > 2 else 0.0
    down_b = -u / max(np.linalg.norm(u), 1e-9)
    return u, var_f, float(d.gyro[rows].mean(axis=0) @ down_b)


def _chain(steps: np.ndarray) -> np.ndarray:
    """The running products of the rotations ``steps`` (m, 3, 3): R (m + 1, 3, 3), R[0] = I, R[i + 1] = R[i] steps[i].

    As a prefix scan (Hillis & Steele 1986): log₂ m batched 3 × 3 products, each row's earlier factors on the left
    (a Python loop of single products costs ~2 µs a row; the two orders of the products agree to rounding)."""
    P = np.array(steps, float)
    k = 1
    while k < len(P):
        P[k:] = P[:-k] @ P[k:]
        k *= 2
    R = np.empty((len(P) + 1, 3, 3))
    R[0] = np.eye(3)
    R[1:] = P
    return R


def _path_frame(v: np.ndarray) -> np.ndarray:
    """R_n_P (3, 3) of a mean NED velocity ``v``: R_z(χ) R_y(θ_p), χ = atan2(v_E, v_N), θ_p = atan2(−v_D, v_h)."""
    return euler_to_R(0.0, float(np.arctan2(-v[2], np.hypot(v[0], v[1]))), float(np.arctan2(v[1], v[0])))


def intervals(d: MotionData, k_lo: int, k_hi: int, gam_n: np.ndarray, lat_rad: float,
              lever_b: np.ndarray, free: np.ndarray) -> Intervals | None:
    """The usable fix intervals (k, k+1) for k_lo ≤ k < k_hi (module docstring): both velocities finite, inside
    the IMU data, at most :data:`MAX_INTERVAL_S` long, mean velocity's course sigma ≤ :data:`MAX_COURSE_SIGMA_RAD`."""
    g = d.g
    w_ie = OMEGA_IE_RADPS * np.array([np.cos(lat_rad), 0.0, -np.sin(lat_rad)])
    sig_v = {}
    rows: list = []
    for k in range(max(k_lo, 0), min(k_hi, g.n - 1)):
        dt = float(g.t_s[k + 1] - g.t_s[k])
        v0, v1 = d.v_ned[k], d.v_ned[k + 1]
        if not (0.0 < dt <= MAX_INTERVAL_S) or not np.all(np.isfinite(np.r_[v0, v1])):
            continue
        vm = 0.5 * (v0 + v1)
        vh = float(np.hypot(vm[0], vm[1]))
        for kk in (k, k + 1):
            if kk not in sig_v:
                sig_v[kk] = velocity_sigma(d, kk)
        s0, s1 = sig_v[k], sig_v[k + 1]
        chi = np.arctan2(vm[1], vm[0])
        c = np.array([-np.sin(chi), np.cos(chi), 0.0])
        sig_chi = 0.5 * float(np.sqrt(np.sum(c**2 * (s0**2 + s1**2)))) / max(vh, 1e-9)
        if sig_chi > MAX_COURSE_SIGMA_RAD:
            continue
        ta, tb = float(g.t_s[k]), float(g.t_s[k + 1])
        imu = _body_mean_force(d, ta, tb, lever_b)
        early = _body_mean_force(d, ta - TIME_STEP_S, tb - TIME_STEP_S, lever_b)
        late = _body_mean_force(d, ta + TIME_STEP_S, tb + TIME_STEP_S, lever_b)
        if imu is None or early is None or late is None:
            continue
        u, var_f, yaw_rate = imu
        du = (early[0] - late[0]) / (2.0 * TIME_STEP_S)
        R_n_P = _path_frame(vm)
        y = R_n_P.T @ ((v1 - v0) / dt - gam_n + 2.0 * cross3(w_ie, vm))
        sig_th = 0.5 * float(np.hypot(s0[2], s1[2])) / max(vh, 1e-9)
        Y = skew(y)
        rows.append((k, float(g.t_s[k]) + 0.5 * dt, dt, y, u, R_n_P,
                     R_n_P.T @ np.diag((s0**2 + s1**2) / dt**2) @ R_n_P,
                     Y @ np.diag([0.0, sig_th**2, sig_chi**2]) @ Y.T, var_f * np.eye(3), yaw_rate / max(vh, 1e-9), du,
                     bool(free[k] or free[k + 1])))
    if len(rows) < MIN_INTERVALS:
        return None
    cols = list(zip(*rows))
    return Intervals(*(np.array(c, dtype=int if i == 0 else bool if i == len(cols) - 1 else float)
                       for i, c in enumerate(cols)))


def _wahba(y: np.ndarray, u: np.ndarray, w: np.ndarray) -> np.ndarray:
    """M (3, 3) minimising Σ w_j |y_j − M u_j|² (SVD solution, Markley 1988: B = Σ w y uᵀ = U S Vᵀ,
    M = U diag(1, 1, det U det V) Vᵀ)."""
    U, _, Vt = np.linalg.svd(np.einsum("n,ni,nj->ij", w, y, u))
    return U @ np.diag([1.0, 1.0, np.linalg.det(U) * np.linalg.det(Vt)]) @ Vt


def _residuals(iv: Intervals, sel: np.ndarray, M: np.ndarray, p: np.ndarray) -> np.ndarray:
    """(J_sel, 3) r_j = y_j + L (ω_j / v_j) (e_z × y_j) − M (u_j + τ ∂u_j/∂τ) − c_z e_z for p = (c_z, L, τ)
    (module docstring)."""
    y = iv.y[sel]
    ez_y = np.stack([-y[:, 1], y[:, 0], np.zeros(len(y))], axis=1)
    return (y + p[1] * iv.w_over_v[sel, None] * ez_y - (iv.u[sel] + p[2] * iv.du_dtau[sel]) @ M.T
            - p[0] * np.array([0.0, 0.0, 1.0]))


def _jacobians(iv: Intervals, sel: np.ndarray, M: np.ndarray) -> np.ndarray:
    """(J_sel, 3, 6) ∂r/∂(δ, c_z, L, τ) at δ = 0 for M → Exp(δ) M: [[M u]×, −e_z, (ω/v) e_z × y, −M ∂u/∂τ]."""
    y, u = iv.y[sel], iv.u[sel]
    J = np.zeros((len(y), 3, 6))
    J[:, :, :3] = skew(u @ M.T)
    J[:, 2, 3] = -1.0
    J[:, :, 4] = iv.w_over_v[sel, None] * np.stack([-y[:, 1], y[:, 0], np.zeros(len(y))], axis=1)
    J[:, :, 5] = -iv.du_dtau[sel] @ M.T
    return J


#: prior information of (δ, c_z, L, τ): the rotation update uninformative at π (without excitation the yaw's sigma
#: is then π), none on c_z, L and τ as in the module docstring
PRIOR_INFO = np.diag([np.pi**-2] * 3 + [0.0, 1.0 / SIDESLIP_ARM_M**2, 1.0 / TIME_OFFSET_SIGMA_S**2])


def solve(iv: Intervals, sel: np.ndarray, iterations: int = 4):
    """(M, (c_z, L, τ), H⁻¹ (6, 6), residuals (J_sel, 3), gains G (J_sel, 6, 3)) on the intervals ``sel``
    (bool (J,)): SVD start, then Gauss-Newton with the weights C_j⁻¹ and the priors L ~ N(0, SIDESLIP_ARM_M²),
    τ ~ N(0, TIME_OFFSET_SIGMA_S²) (module docstring) and σ = π on each rotation update (no information). G_j = −H⁻¹ J_jᵀ C_j⁻¹ maps the residual noise of
    interval j onto (δ, c_z, L, τ)."""
    C = iv.C_gnss[sel] + iv.C_rot[sel] + iv.C_imu[sel]
    W = np.linalg.inv(C)
    M = _wahba(iv.y[sel], iv.u[sel], 3.0 / np.trace(C, axis1=1, axis2=2))
    p = np.zeros(3)
    prior = PRIOR_INFO
    for it in range(iterations + 1):
        r = _residuals(iv, sel, M, p)
        J = _jacobians(iv, sel, M)
        Hinv = np.linalg.inv(np.einsum("nji,njk,nkl->il", J, W, J) + prior)
        if it == iterations:
            break
        step = -Hinv @ (np.einsum("nji,njk,nk->i", J, W, r) + prior[:, 3:] @ p)
        M = exp_so3(step[:3]) @ M
        p = p + step[3:]
    G = -np.einsum("ij,nkj,nkl->nil", Hinv, J, W)
    return M, p, Hinv, r, G


def _chi2(iv: Intervals, sel: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Per-interval r_jᵀ C_j⁻¹ r_j (3 dof)."""
    C = iv.C_gnss[sel] + iv.C_rot[sel] + iv.C_imu[sel]
    return np.einsum("ni,nij,nj->n", r, np.linalg.inv(C), r)


def yaw_sigma(d: MotionData, iv: Intervals, sel: np.ndarray, r: np.ndarray, G: np.ndarray, M: np.ndarray,
              acc_cal_sigma: float, gnss_ratio: float = 1.0) -> dict:
    """Sigma parts [rad] of the yaw δ_z (module docstring): ``gnss_velocity`` (exact over the shared velocities),
    ``course_and_turns``, ``imu``, and ``residual_scale`` (dimensionless) applied to all of them: ≥ 1 when every
    velocity has a stated sigma, the residuals' own scale when one has not (``Intervals.free``). ``gnss_ratio``
    multiplies the GNSS variance (the per-axis scales of :func:`_axis_scales`)."""
    g_z = G[:, 2, :]                                   # (J_sel, 3): δ_z = Σ g_j · r_j
    weights: dict = {}
    for gj, k, dt, R in zip(g_z, iv.k[sel], iv.dt[sel], iv.R_n_P[sel]):
        a = R @ gj / dt                                # y_j ∝ R_P_n (v_{k+1} − v_k) / Δt
        weights[int(k) + 1] = weights.get(int(k) + 1, 0.0) + a
        weights[int(k)] = weights.get(int(k), 0.0) - a
    var_gnss = functional_variance(d, weights) * gnss_ratio
    var_rot = float(np.einsum("ni,nij,nj->", g_z, iv.C_rot[sel], g_z))
    var_imu = float(np.einsum("ni,nij,nj->", g_z, iv.C_imu[sel], g_z))
    # accelerometer calibration u -> (I + E) u, every entry of E of sigma acc_cal_sigma (scale factor and
    # cross-axis sensitivity, one datasheet class), the same for all intervals: ∂δ_z/∂E_ab = −Σ_j (Mᵀ g_j)_a u_j,b
    dE = np.einsum("ia,ni,nb->ab", M, g_z, iv.u[sel])
    var_cal = float(acc_cal_sigma**2 * np.sum(dE**2))
    Ch = (iv.C_gnss[sel] + iv.C_rot[sel] + iv.C_imu[sel])[:, :2, :2]
    chi2_h = float(np.einsum("ni,nij,nj->", r[:, :2], np.linalg.inv(Ch), r[:, :2]))
    dof = max(2 * int(sel.sum()) - 3, 1)
    s = float(np.sqrt(chi2_h / dof if iv.free[sel].any() else max(1.0, chi2_h / dof)))
    return {"gnss_velocity": s * np.sqrt(var_gnss), "course_and_turns": s * np.sqrt(var_rot),
            "imu": s * np.sqrt(var_imu), "acc_calibration": float(np.sqrt(var_cal)), "residual_scale": s}


def excitation(iv: Intervals, sel: np.ndarray, M: np.ndarray) -> tuple[float, float]:
    """(Q, N): the horizontal IMU specific force's energy in units of the residual noise,
    Q = Σ (M u_j)_hᵀ C_hh,j⁻¹ (M u_j)_h, and the share of it that is the IMU's own noise, N = Σ tr(C_hh,j⁻¹ (M C_imu,j
    Mᵀ)_hh) (dimensionless). The linearised yaw information uses u_j as the excitation: scaling the variance by
    Q / (Q − N) removes the noise's share (nothing on a clean IMU, the vibration's share on a real one)."""
    C = (iv.C_gnss[sel] + iv.C_rot[sel] + iv.C_imu[sel])[:, :2, :2]
    Ci = np.linalg.inv(C)
    uh = (iv.u[sel] @ M.T)[:, :2]
    Cu = (M @ iv.C_imu[sel] @ M.T)[:, :2, :2]
    return (float(np.einsum("ni,nij,nj->", uh, Ci, uh)), float(np.einsum("nij,nji->", Ci, Cu)))


def _scaled(iv: Intervals, S: np.ndarray) -> Intervals:
    """``iv`` with every covariance scaled per path-frame axis: S C S, S = diag(S) (3,)."""
    D = np.diag(S)
    return replace(iv, C_gnss=D @ iv.C_gnss @ D, C_rot=D @ iv.C_rot @ D, C_imu=D @ iv.C_imu @ D)


def _axis_scales(iv: Intervals, sel: np.ndarray, iterations: int = 4) -> np.ndarray:
    """Per-axis scales S (3,) of the residual covariance (forward, lateral, vertical of the path frame) for
    velocities without a stated sigma: variance-component estimation, S_a² ← S_a² mean_j(r_ja² / C_j,aa) n / (n − 2)
    (a speed's noise and a course's noise differ, and the road-grade prior of the vertical is an upper bound)."""
    S = np.ones(3)
    n = int(sel.sum())
    for _ in range(iterations):
        ivs = _scaled(iv, S)
        r = solve(ivs, sel)[3]
        C = (ivs.C_gnss + ivs.C_rot + ivs.C_imu)[sel]
        S = S * np.sqrt(np.mean(r**2 / np.diagonal(C, axis1=1, axis2=2), axis=0) * n / max(n - 2, 1))
    return S


def _estimate(d: MotionData, iv: Intervals, sel: np.ndarray, theta_p1: float,
              acc_cal_sigma: float) -> OffsetResult | None:
    """Offset over the intervals ``sel`` with outliers removed (module docstring), or None (too few intervals).
    Velocities without a stated sigma: the covariances scaled per axis first (:func:`_axis_scales`)."""
    sel = sel.copy()
    iv0 = iv
    if iv.free[sel].any() and sel.sum() >= MIN_INTERVALS:
        iv = _scaled(iv, _axis_scales(iv, sel))
    for it in range(4):
        if sel.sum() < MIN_INTERVALS:
            return None
        M, p, Hinv, r, G = solve(iv, sel)
        chi2 = _chi2(iv, sel, r)
        bad = chi2 > OUTLIER_CHI2 * max(1.0, float(np.median(chi2)) / CHI2_3_MEDIAN)
        if not bad.any() or bad.sum() > MAX_OUTLIER_SHARE * bad.size or it == 3:
            break   # the last pass keeps its intervals: M, r, G belong to this selection
        sel[np.flatnonzero(sel)[bad]] = False
    g_z = G[:, 2, :]
    ratio = float(np.einsum("ni,nij,nj->", g_z, iv.C_gnss[sel], g_z) /
                  np.einsum("ni,nij,nj->", g_z, iv0.C_gnss[sel], g_z))
    parts = yaw_sigma(d, iv, sel, r, G, M, acc_cal_sigma, ratio)
    # the priors' share of the posterior (H⁻¹ P H⁻¹): π without excitation, the L and τ priors through their
    # correlation with the yaw otherwise
    parts["priors"] = float(np.sqrt((Hinv @ PRIOR_INFO @ Hinv)[2, 2]))
    q, noise = excitation(iv, sel, M)
    e = q - noise
    sig = float(np.sqrt(sum(v**2 for k, v in parts.items() if k != "residual_scale")))
    parts["excitation_noise_share"] = float(np.sqrt(q / e)) if e > 0 else np.inf
    sig *= parts["excitation_noise_share"]
    if not sig <= MAX_LINEAR_SIGMA_RAD:
        sig = SIGMA_UNKNOWN_RAD
    # heading of the IMU at the epoch minus the course there: yaw of R_y(θ_p) M (R_z(χ) adds χ to the yaw)
    mu = float(R_to_euler(euler_to_R(0.0, theta_p1, 0.0) @ M)[2])
    tilt = float(parts["residual_scale"] * np.sqrt(max(Hinv[0, 0], Hinv[1, 1])))
    t_sel = iv.t_mid[sel]
    return OffsetResult(mu, sig, M, tilt, (float(t_sel[0]), float(t_sel[-1])), int(sel.sum()),
                        float(np.sqrt(max(e, 0.0) / max(int(sel.sum()), 1))), float(p[1]), float(p[2]),
                        {k: float(v) for k, v in parts.items()})


def _window_bounds(d: MotionData, k1: int, T: float, iv: Intervals | None = None) -> tuple[float, float]:
    """(t_a, t_b) of a window of length T containing the epoch: data before it first, then after; with ``iv``,
    "data" are its usable intervals (a standstill before the epoch has none)."""
    t_g = d.g.t_s
    t1 = float(t_g[k1])
    t_lo, t_hi = max(float(t_g[0]), float(d.t[0])), min(float(t_g[-1]), float(d.t[-1]))
    if iv is not None:
        t_lo, t_hi = max(t_lo, float(iv.t_mid.min())), min(t_hi, float(iv.t_mid.max()))
    tb = min(T, t1 - t_lo)
    return t1 - tb, min(t1 + T - tb, t_hi)


def course_offset(d: MotionData, k1: int, gam_n: np.ndarray, lever_b: np.ndarray, acc_cal_sigma: float,
                  free: np.ndarray | None = None) -> OffsetResult | None:
    """The course offset at fix ``k1`` (module docstring): the first window of :data:`WINDOWS_S` whose sigma is
    below :data:`SIGMA_ENOUGH_RAD`, else the smallest sigma; None without :data:`MIN_INTERVALS` intervals.
    ``acc_cal_sigma``: the accelerometer scale-factor sigma [-], taken for every entry of its calibration
    matrix; ``free`` (n,) bool: fixes whose velocity sigma is not stated (:func:`with_speed_course`)."""
    g = d.g
    span = max(WINDOWS_S)
    k_lo = int(np.searchsorted(g.t_s, g.t_s[k1] - span - 1e-6))
    k_hi = int(np.searchsorted(g.t_s, g.t_s[k1] + span + 1e-6))
    free = np.zeros(g.n, bool) if free is None else free
    iv = intervals(d, k_lo, k_hi, gam_n, float(g.lat_rad[k1]), np.asarray(lever_b, float), free)
    if iv is None:
        return None
    v1 = d.v_ned[k1]
    theta_p1 = float(np.arctan2(-v1[2], np.hypot(v1[0], v1[1]))) if np.all(np.isfinite(v1)) else 0.0
    best = None
    for T in WINDOWS_S:
        wa, wb = _window_bounds(d, k1, T, iv)
        res = _estimate(d, iv, (iv.t_mid >= wa) & (iv.t_mid <= wb), theta_p1, acc_cal_sigma)
        if res is not None and (best is None or res.sigma_rad < best.sigma_rad):
            best = res
        if best is not None and best.sigma_rad <= SIGMA_ENOUGH_RAD:
            break
    if best is not None:
        best.course_rad, best.course_sigma_rad = _epoch_course(d, k1, best, free)
    return best


def _epoch_course(d: MotionData, k1: int, res: OffsetResult, free: np.ndarray) -> tuple[float, float]:
    """(χ, σ_χ) [rad] of fix ``k1``'s velocity in ``d`` (with the speed-and-course velocities): σ_χ = σ_v,cross / v_h,
    σ_v,cross scaled by the residual scale where the velocity has no stated sigma (``free``)."""
    v = d.v_ned[k1]
    if not np.all(np.isfinite(v)):
        return np.nan, np.inf
    chi = float(np.arctan2(v[1], v[0]))
    cross = np.array([-np.sin(chi), np.cos(chi), 0.0])
    sig = float(np.sqrt(functional_variance(d, {k1: cross}))) / max(float(np.hypot(v[0], v[1])), 1e-9)
    return chi, sig * (res.parts_rad["residual_scale"] if free[k1] else 1.0)


def contradicts(res: OffsetResult, assumed_rad: float, assumed_sigma_rad: float) -> bool:
    """True when the offset differs from the assumed mounting yaw by more than :data:`CONTRADICTION_K` combined
    sigmas: |wrap(μ̂ − μ₀)| > K √(σ_μ² + σ₀²)."""
    diff = abs(float(wrap_pi(res.offset_rad - assumed_rad)))
    return res.sigma_rad < SIGMA_UNKNOWN_RAD and diff > CONTRADICTION_K * float(np.hypot(res.sigma_rad,
                                                                                           assumed_sigma_rad))
