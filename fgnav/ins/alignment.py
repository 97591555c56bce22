"""Initial alignment without hand-fed states (thesis "Alignment and calibration"), shared by every backend.

``align(dataset, cfg) -> InitialState`` at the IMU point, at an IMU sample time:

1. Alignment epoch: the first available GNSS fix whose horizontal speed exceeds ``alignment.min_speed_mps`` while the
   yaw rate (gyro projected on the gravity direction, mean over the preceding second) is below
   ``alignment.max_yaw_rate_radps`` (override: ``alignment.t_start_s`` = the first fix at or after it).
2. Static period: the last run of IMU stillness (:func:`fgnav.models.stillness.detect_stillness`) of at least
   ``alignment.static_min_s`` ending before the alignment epoch (and at most ``MAX_BRIDGE_S`` before it).
   - Coarse roll/pitch from its mean specific force: pitch = atan2(f_x, √(f_y²+f_z²)), roll = atan2(−f_y, −f_z)
     (body FRD; thesis: f_y = g sin pitch, f_x = −g sin roll in its right-forward-up frame). This levels the body
     on the plumb line of the mechanization's gravity model γ^n (J2 + centrifugal), which is deflected from the
     ellipsoidal normal by up to about 1 arcsec; the rotation from that plumb line to NED down is applied
     (:func:`_plumb_rotation`), so that a perfect IMU gives the exact tilt (a 0.9 arcsec tilt error otherwise).
   - Turn-on biases (thesis): b_g = mean(ω̃) − R_b_n ω_ie^n, b_a = mean(f̃) + R_b_n γ^n (only the component
     along gravity is observable; the horizontal part is absorbed by the tilt, whose error is then the horizontal
     bias / g, and the tilt sigma is that of the bias / g and of a residual ν instead of
     ``sigma_roll_pitch_deg``). ``InitialState.att_per_acc_bias`` carries that correlation, δθ = A δb_a + ν
     (:func:`_tilt_bias_map`), and every backend builds it into its joint initial prior of attitude and bias
     (:meth:`fgnav.types.InitialState.att_acc_bias_cov`): with independent priors the first manoeuvre separates
     tilt and bias as if both were free, and the attitude sigmas shrink faster than the errors. The residual ν
     (:func:`_static_tilt_noise`) is what the data say: the standard error of the static mean (block means, so
     that sway and vibration count), the gyros' carry to the alignment epoch, and the deflection of the vertical
     (``alignment.vertical_deflection_arcsec``). Measured on ``sim-matched`` (100 runs, ekf): time steps with
     the average attitude NEES inside the 95 % bounds 88.7 % (independent priors) → 78 % (correlated, the earlier
     fixed 0.005° residual: pessimistic while straight driving leaves the split unobserved) → 94.7 %.
   - The attitude is carried from the end of the static period to the alignment epoch by integrating the
     bias-corrected gyros in the e-frame (Earth rate removed; the NED frame's turn between the two points
     included); the heading at the static period follows from the one at the
     alignment epoch, and the Earth-rate part of the gyro bias is recomputed with it (two passes).
   Without a static period (:mod:`fgnav.ins.motion_alignment`): the heading from the courses of the fixes of a
   window around the alignment epoch, carried to it by the gyros and weighted by (v/σ_v)²; roll/pitch from the
   window's mean specific force rotated to the alignment epoch by the gyros, matched to the GNSS acceleration
   across the window minus gravity; the window length (1–20 s) minimises the predicted variance, which is the
   reported sigma (``info["tilt_sigma_parts_deg"]``, ``info["heading_sigma_parts_deg"]``). Biases zero (or
   configured) with the turn-on sigmas.
3. Kinematic heading: course of the GNSS velocity, atan2(v_E, v_N); σ_ψ = max(σ_v / v_h, ``sigma_heading_deg``),
   σ_v the reported velocity sigma, or for a velocity differenced from the fixes
   √(σ_p[k+1]² + σ_p[k−1]²) / (t[k+1] − t[k−1]) (never the default velocity sigma).
   Floors: ``sigma_heading_deg`` (default 2°) always bounds the heading sigma from below: it stands for the
   course-vs-heading model error (mounting yaw, sideslip), which no velocity noise shows. ``sigma_roll_pitch_deg``
   and ``sigma_vel_mps`` floor the in-motion tilt and a differenced velocity's sigma only when the config sets them
   (a value different from the default); a static alignment does not use them, so it is unchanged.
   Course offset (:mod:`fgnav.ins.course_offset`, ``alignment.course_offset``): the course is the heading of the
   body only up to its mounting yaw; unless the config states the mounting, the offset is estimated by matching the
   IMU specific force to the GNSS acceleration and added (σ² = σ_course² + σ_offset²) always (``estimate``, the
   ``phone-in-car`` profile) or when it contradicts the stated mounting (``assume``); see :func:`_course_offset`.
   The speed of a fix is its reported speed where it has one (step 1 too), else that of its velocity.
   Alignment quality: ``info["alignment_quality"]`` "poor" and an :class:`AlignmentWarning` when the roll/pitch
   sigma exceeds ``POOR_TILT_SIGMA_DEG`` or the heading sigma ``POOR_HEADING_SIGMA_DEG``.
4. Position and velocity moved from the antenna to the IMU with the lever arm (:func:`initial_calib`):
   p_imu = p_ant − R_n_b l_b, v_imu = v_ant − R_n_b (ω_nb × l_b), and extrapolated to the IMU sample time.

Every automatic choice goes into ``InitialState.info``; every value can be overridden in ``[alignment]``.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from dataclasses import replace as replace_dc

import numpy as np

from .. import schema as S
from ..config import Config, ConfigError
from ..constants import DEG, OMEGA_IE_RADPS
from ..frames import R_ecef_ned, ecef_to_lla, gravity_ecef, lla_to_ecef, lla_to_ned
from ..models.installation import initial_calib
from ..models.stillness import detect_stillness, still_runs
from ..models.stream import T_EPS_S, gnss_table, imu_arrays
from ..timing import timed
from ..rotations import R_to_euler, euler_to_R, exp_so3, wrap_pi
from ..types import Dataset, InitialState
from .course_offset import SIGMA_UNKNOWN_RAD, OffsetResult, contradicts, course_offset, with_speed_course
from .motion_alignment import (WINDOW_CANDIDATES_S, ImuSigmas, MotionData, WindowResult, body_rotations,
                               velocity_sigma, windowed_heading, windowed_tilt)
from .noise import to_si

#: alignment sigmas above which the alignment is reported poor (``AlignmentWarning``) [deg]
POOR_TILT_SIGMA_DEG = 3.0
POOR_HEADING_SIGMA_DEG = 10.0


class AlignmentWarning(S.InputWarning):
    """The initial attitude is poorly known (its sigma above ``POOR_TILT_SIGMA_DEG`` / ``POOR_HEADING_SIGMA_DEG``)."""


#: longest time the attitude is carried by gyro integration from a static period to the alignment epoch [s]
MAX_BRIDGE_S = 120.0
#: window before the alignment epoch for the yaw-rate check and the quasi-static tilt [s]
YAW_WINDOW_S = 1.0
#: blocks of a static period whose means give the standard error of its mean specific force when the noise is
#: not white (sway, vibration)
STATIC_BLOCKS = 10


def _omega_ie_ned(lat_rad: float) -> np.ndarray:
    return OMEGA_IE_RADPS * np.array([np.cos(lat_rad), 0.0, -np.sin(lat_rad)])


def _tilt_from_f(f_b: np.ndarray) -> tuple[float, float]:
    """(roll, pitch) [rad] from a mean specific force at rest, body FRD."""
    roll = float(np.arctan2(-f_b[1], -f_b[2]))
    pitch = float(np.arctan2(f_b[0], np.hypot(f_b[1], f_b[2])))
    return roll, pitch


def _plumb_rotation(gamma_n: np.ndarray) -> np.ndarray:
    """C (3, 3) with C e_D = γ^n / |γ^n|: from the frame whose down axis is the model's plumb line to NED.

    :func:`_tilt_from_f` levels the body on the specific force at rest, −γ: the plumb line of the mechanization's
    gravity model (J2 gravitation + centrifugal, :func:`fgnav.frames.gravity_ecef`), which is deflected from the
    ellipsoidal normal (NED down) by up to about 1 arcsec (0.92 arcsec north at 51° N, 1110 m). R_ned_b = C R'
    with R' from :func:`_tilt_from_f`; C is the smallest rotation from e_D to γ̂^n (axis e_D × γ̂^n).
    """
    g_hat = gamma_n / np.linalg.norm(gamma_n)
    axis = np.cross([0.0, 0.0, 1.0], g_hat)
    s = float(np.linalg.norm(axis))
    if s == 0.0:
        return np.eye(3)
    return exp_so3(axis / s * np.arctan2(s, g_hat[2]))


def _velocities(g) -> np.ndarray:
    """GNSS NED velocity (n, 3): reported, or central differences of the positions where absent."""
    v = g.vel_ned_mps.copy()
    missing = ~np.all(np.isfinite(v), axis=1)
    if missing.any() and g.n >= 2:
        r = lla_to_ecef(g.lat_rad, g.lon_rad, g.h_m)
        i = np.arange(g.n)
        lo, hi = np.maximum(i - 1, 0), np.minimum(i + 1, g.n - 1)
        dt = g.t_s[hi] - g.t_s[lo]
        d_ecef = (r[hi] - r[lo]) / np.where(dt > 0, dt, np.nan)[:, None]
        d_ned = np.einsum("nji,nj->ni", R_ecef_ned(g.lat_rad, g.lon_rad), d_ecef)
        v[missing] = d_ned[missing]
    return v


def _integrate(R_n_b: np.ndarray, gyro: np.ndarray, dt: np.ndarray, bias: np.ndarray, ll_start, ll_end) -> np.ndarray:
    """Carry R_ned_b through gyro samples (bias removed) from the NED at ``ll_start`` to the NED at ``ll_end``
    ((lat, lon) [rad]): in the e-frame, R_e_b ← R_e_b Exp((ω̃ − b − R_e_bᵀ ω_ie^e) Δt), then R_ned_b = R_ned_e R_e_b
    at the end point, so the turn of the NED frame between the two points (transport rate) is included."""
    w_ie_e = np.array([0.0, 0.0, OMEGA_IE_RADPS])
    R = R_ecef_ned(*ll_start) @ R_n_b
    for w, d in zip(gyro, dt):
        R = R @ exp_so3((w - bias - R.T @ w_ie_e) * d)
    return R_ecef_ned(*ll_end).T @ R


def _kinematic_tilt(t, acc, g, v_ned, k_fix, heading, grav_fn):
    """(roll, pitch) such that R_n_b(roll, pitch, heading) f̄_b = ā_n − γ_n over the second before fix ``k_fix``.

    ā_n from the GNSS velocity difference across the window, f̄_b the mean specific force (least squares in the
    two tilt angles, started from the quasi-static tilt).
    """
    from scipy.optimize import least_squares

    t_fix = g.t_s[k_fix]
    w_sel = (t > t_fix - YAW_WINDOW_S) & (t <= t_fix)
    f_b = acc[w_sel].mean(axis=0)
    k0 = int(np.searchsorted(g.t_s, t_fix - YAW_WINDOW_S - 1e-6))
    dt = g.t_s[k_fix] - g.t_s[k0]
    a_n = (v_ned[k_fix] - v_ned[k0]) / dt if dt > 0 and np.all(np.isfinite(v_ned[[k0, k_fix]])) else np.zeros(3)
    r_e = lla_to_ecef(g.lat_rad[k_fix], g.lon_rad[k_fix], g.h_m[k_fix])
    gam_n = R_ecef_ned(g.lat_rad[k_fix], g.lon_rad[k_fix]).T @ grav_fn(r_e)
    u_n = a_n - gam_n
    r0, p0 = _tilt_from_f(f_b)

    def res(x):
        return euler_to_R(x[0], x[1], heading) @ f_b - u_n

    sol = least_squares(res, [r0, p0])
    return float(sol.x[0]), float(sol.x[1])


#: an IMU still run is a standstill when its fixes' speeds or positions are within this many sigmas of not moving,
#: over at least REST_MIN_FIXES fixes (:func:`_fixes_at_rest`)
REST_SPEED_SIGMAS = 3.0
REST_MIN_FIXES = 5


@dataclass
class _Inputs:
    """What every alignment stage reads: IMU arrays, GNSS table and velocities, config, the info being filled."""

    t: np.ndarray               # (n,) IMU times [s]
    gyro: np.ndarray            # (n, 3) mean rates, body FRD [rad/s]
    acc: np.ndarray             # (n, 3) mean specific forces, body FRD [m/s²]
    g: object                   # fgnav.models.stream.GnssTable
    v_ned: np.ndarray           # (m, 3) GNSS NED velocity, reported or differenced [m/s]
    speed_h: np.ndarray         # (m,) horizontal GNSS speed [m/s]
    cfg: Config
    info: dict


@dataclass
class _Static:
    """Attitude and biases from a static period (step 2 of the module docstring)."""

    roll_pitch: tuple[float, float]   # at the alignment epoch [rad]
    bg: np.ndarray
    sig_bg: np.ndarray
    ba: np.ndarray


def _fixes_at_rest(t: np.ndarray, still: np.ndarray, g, speed_h: np.ndarray) -> np.ndarray:
    """(m,) the fixes inside a standstill: an IMU still run whose fixes do not move, by their speeds (median within
    :data:`REST_SPEED_SIGMAS` of their median velocity sigma) or by their positions (the median position of the
    run's last third within :data:`REST_SPEED_SIGMAS` × √2 median position sigmas of its first third's), over at
    least :data:`REST_MIN_FIXES` fixes. A steady drive that looks still to a vibration-free IMU moves on both.
    Their velocities are zero for the alignment: an urban receiver's Doppler at rest jumps to 8-16 m/s at 0.5 m/s
    sigma (the Nagoya error transplant), which would give a course, end the static period and start the alignment
    while the vehicle stands."""
    out = np.zeros(g.n, bool)
    sig_v = np.fmax(g.sigma_vel_ned_mps[:, 0], g.sigma_vel_ned_mps[:, 1])   # NaN without velocities, no warning
    sig_p = np.max(g.sigma_ned_m[:, :2], axis=1) if g.n else np.zeros(0)
    ne = lla_to_ned(g.lat_rad, g.lon_rad, g.h_m, (g.lat_rad[0], g.lon_rad[0], g.h_m[0]))[:, :2] if g.n \
        else np.zeros((0, 2))
    for a, b in still_runs(t, still):
        k = np.flatnonzero((g.t_s >= t[a]) & (g.t_s <= t[b]))
        if k.size < REST_MIN_FIXES:
            continue
        v, sv = speed_h[k], sig_v[k]
        slow = bool(np.isfinite(v).any() and np.isfinite(sv).any()
                    and np.nanmedian(v) <= REST_SPEED_SIGMAS * np.nanmedian(sv))
        third = max(k.size // 3, 1)
        d = float(np.linalg.norm(np.median(ne[k[-third:]], axis=0) - np.median(ne[k[:third]], axis=0)))
        still_pos = d <= REST_SPEED_SIGMAS * np.sqrt(2.0) * float(np.median(sig_p[k]))
        if slow or still_pos:
            out[k] = True
    return out


def _velocity_agrees_with_imu(x: _Inputs, still: np.ndarray):
    """``agrees(k) -> bool``: the reported velocity of fix k changes from each neighbour's by no more than the IMU
    allows, |v_k − v_j| ≤ ∫ |f − f_rest| dt + :data:`REST_SPEED_SIGMAS` ‖√(σ_k² + σ_j²)‖ (f_rest the specific force
    of the first standstill: gravity in the body; attitude changes only loosen the bound). An urban Doppler glitch
    (18 m/s in a 10 m/s drive) fails it. Always True without a standstill or reported velocities."""
    g, t = x.g, x.t
    runs = still_runs(t, still)
    if not runs or g.n < 2:
        return lambda k: True
    a, b = runs[0]
    f_rest = x.acc[a:b + 1].mean(axis=0)
    dev = np.linalg.norm(x.acc - f_rest, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(0.5 * (dev[1:] + dev[:-1]) * np.diff(t))])
    v, sv = g.vel_ned_mps, g.sigma_vel_ned_mps

    def agrees(k: int) -> bool:
        for j in (k - 1, k + 1):
            if j < 0 or j >= g.n or not (np.all(np.isfinite(v[j])) and np.all(np.isfinite(v[k]))):
                continue
            bound = abs(float(np.interp(g.t_s[j], t, cum) - np.interp(g.t_s[k], t, cum)))
            sig = float(np.linalg.norm(np.sqrt(np.nan_to_num(sv[k]) ** 2 + np.nan_to_num(sv[j]) ** 2)))
            if float(np.linalg.norm(v[k] - v[j])) > bound + REST_SPEED_SIGMAS * sig:
                return False
        return True

    return agrees


def _alignment_epoch(x: _Inputs, still: np.ndarray) -> int:
    """Index of the alignment fix (step 1): the first fix above ``min_speed_mps`` with a low yaw rate whose
    velocity agrees with the IMU (:func:`_velocity_agrees_with_imu`)."""
    ac, t, g, info = x.cfg.alignment, x.t, x.g, x.info
    in_imu = (g.t_s > t[0] + YAW_WINDOW_S) & (g.t_s <= t[-1])
    if ac.t_start_s is not None:
        cand = np.flatnonzero(in_imu & (g.t_s >= ac.t_start_s - 1e-9))
        if cand.size == 0:
            raise ConfigError(f"config key 'alignment.t_start_s': no GNSS fix at or after {ac.t_start_s}")
        info["alignment_epoch_source"] = "config t_start_s"
        return int(cand[0])
    agrees = _velocity_agrees_with_imu(x, still)
    for k in np.flatnonzero(in_imu & (x.speed_h > ac.min_speed_mps)):
        if not agrees(int(k)):
            info["alignment_fixes_disagreeing"] = info.get("alignment_fixes_disagreeing", 0) + 1
            continue
        w_sel = (t > g.t_s[k] - YAW_WINDOW_S) & (t <= g.t_s[k])
        f_m = x.acc[w_sel].mean(axis=0)
        down_b = -f_m / np.linalg.norm(f_m)
        yaw_rate = float(x.gyro[w_sel].mean(axis=0) @ down_b)
        if abs(yaw_rate) < ac.max_yaw_rate_radps:
            info["alignment_yaw_rate_radps"] = yaw_rate
            info["alignment_epoch_source"] = "first fix above min_speed_mps with low yaw rate"
            return int(k)
    if ac.heading_deg is None:
        warnings.warn(f"alignment: GNSS speed never exceeds {ac.min_speed_mps} m/s with a low yaw rate; "
                      "heading unknown (0 deg, sigma 180 deg)", stacklevel=3)
    info["alignment_epoch_source"] = "first fix (no kinematic heading possible)"
    return int(np.flatnonzero(in_imu)[0]) if in_imu.any() else 0


def _static_period(x: _Inputs, still: np.ndarray, t_fix: float) -> tuple[int, int] | None:
    """IMU rows (a, b) of the last static period before the alignment epoch, or None (step 2)."""
    cfg, t, g = x.cfg, x.t, x.g
    # a fix shows motion when its speed exceeds the ZUPT threshold and three times its own velocity sigma, and the
    # next fix agrees (a noisy fix at standstill must not end the static period)
    sv_h = np.where(np.isfinite(g.sigma_vel_ned_mps[:, 0]), g.sigma_vel_ned_mps[:, 0], 0.0)
    fast = np.isfinite(x.speed_h) & (x.speed_h > np.maximum(cfg.aiding.constraints.zupt_gnss_speed_mps, 3.0 * sv_h))
    fast = fast & np.concatenate([fast[1:], [True]])
    moving_fix_t = g.t_s[fast]
    for a, b in reversed(still_runs(t, still)):
        # end the run before the first GNSS fix that shows motion (a smooth start can look still to the IMU)
        k_mv = np.searchsorted(moving_fix_t, t[a])
        if k_mv < moving_fix_t.size:
            b = min(b, int(np.searchsorted(t, moving_fix_t[k_mv] - 1.0)))
        if b <= a:
            continue
        # the detector's flag at b describes the window ending at b: the static data start one window earlier
        a0 = int(np.searchsorted(t, t[a] - cfg.aiding.constraints.zupt_window_s))
        if t[b] <= t_fix and t[b] - t[a0] >= cfg.alignment.static_min_s and t_fix - t[b] <= MAX_BRIDGE_S:
            return a0, b
    return None


def _kinematic_heading(x: _Inputs, k_fix: int) -> tuple[float, float]:
    """(heading, sigma) [rad] at the alignment epoch: configured, GNSS course, or unknown (step 3)."""
    ac, g, info = x.cfg.alignment, x.g, x.info
    if ac.heading_deg is not None:
        info["heading_source"] = "config"
        return ac.heading_deg * DEG, ac.sigma_heading_deg * DEG
    if x.speed_h[k_fix] > ac.min_speed_mps or ac.t_start_s is not None:
        heading = float(np.arctan2(x.v_ned[k_fix, 1], x.v_ned[k_fix, 0]))
        if np.all(np.isfinite(g.vel_ned_mps[k_fix])):
            sv = g.sigma_vel_ned_mps[k_fix, :2]
            sv_h = float(np.max(sv)) if np.all(np.isfinite(sv)) else x.cfg.aiding.gnss.vel_sigma_default_mps
        else:  # differenced from the fixes: the differencing's own sigma (module motion_alignment)
            sv_h = float(np.max(velocity_sigma(_motion_data(x), k_fix)[:2]))
        info["heading_source"] = "kinematic (GNSS course)"
        return heading, max(sv_h / max(x.speed_h[k_fix], 1e-3), ac.sigma_heading_deg * DEG)
    info["heading_source"] = "unknown (0, sigma 180 deg)"
    return 0.0, np.pi


def _static_alignment(x: _Inputs, static: tuple[int, int], k_imu: int, heading: float, lever: np.ndarray,
                      noise) -> _Static:
    """Tilt and turn-on biases from the static period, carried to the alignment epoch by the gyros (step 2)."""
    t, gyro, acc, g, info, ac = x.t, x.gyro, x.acc, x.g, x.info, x.cfg.alignment
    lat0 = float(g.lat_rad[0])
    a, b = static
    f_mean = acc[a:b + 1].mean(axis=0)
    w_mean = gyro[a:b + 1].mean(axis=0)
    n_s = b + 1 - a
    roll, pitch = _tilt_from_f(f_mean)
    # gravity of the mechanization's model (J2 + centrifugal) at the IMU (antenna height + down component of
    # R_n_b l, which does not depend on the heading), so that a perfect IMU gives a zero bias
    k_g = int(np.clip(np.searchsorted(g.t_s, 0.5 * (t[a] + t[b])), 0, g.n - 1))
    h_imu = float(g.h_m[k_g]) + float(euler_to_R(roll, pitch, 0.0)[2] @ lever)
    lat_g, lon_g = float(g.lat_rad[k_g]), float(g.lon_rad[k_g])
    gamma_n = R_ecef_ned(lat_g, lon_g).T @ gravity_ecef(lla_to_ecef(lat_g, lon_g, h_imu))
    grav = float(np.linalg.norm(gamma_n))
    C_plumb = _plumb_rotation(gamma_n)
    info["static_period_s"] = (float(t[a]), float(t[b]))
    info["tilt_source"] = "static coarse alignment"
    seg = slice(b + 1, k_imu + 1)
    dt_seg = np.diff(t[b:k_imu + 1])
    w_ie_n = _omega_ie_ned(lat0)
    k_end = int(np.argmin(np.abs(g.t_s - t[k_imu])))  # the alignment fix
    ll_end = (float(g.lat_rad[k_end]), float(g.lon_rad[k_end]))
    heading_static = 0.0
    for _ in range(2):  # pass 1: vertical Earth rate only; pass 2: full Earth rate with the derived heading
        R_s = C_plumb @ euler_to_R(roll, pitch, heading_static)
        bg_s = w_mean - R_s.T @ w_ie_n
        R_a = _integrate(R_s, gyro[seg], dt_seg, bg_s, (lat_g, lon_g), ll_end)
        heading_static = float(wrap_pi(heading_static + heading - R_to_euler(R_a)[2]))
    bg, sig_bg = np.zeros(3), np.full(3, noise.gyro_turn_on_sigma_radps)
    if ac.estimate_gyro_bias_from_static:
        bg = bg_s
        # per-sample spread -> sigma of the mean (white-noise assumption), never below the Gauss-Markov sigma
        sig_bg = np.maximum(1.0 * gyro[a:b + 1].std(axis=0) / np.sqrt(n_s), noise.gyro_bias_sigma_radps)
        info["gyro_bias_source"] = "static mean minus Earth rate"
    else:
        info["gyro_bias_source"] = "zero (estimate_gyro_bias_from_static = false)"
    # at rest f = −R_b_n γ^n: the bias is what remains (along γ only, the tilt absorbs the rest)
    ba = f_mean + R_s.T @ gamma_n
    info["acc_bias_source"] = "static mean minus gravity (component along gravity only)"
    # the static tilt absorbs the horizontal accelerometer bias: tilt error = bias / g (perfectly correlated),
    # plus the noise of the mean; a backend can build the correlated initial covariance from these
    info["tilt_bias_correlated"] = {"R_ned_b_static": R_s.tolist(), "gravity_mps2": grav, "tilt_noise_sigma_rad":
                                    _static_tilt_noise(acc[a:b + 1], grav, float(t[k_imu] - t[b]), noise, sig_bg,
                                                       ac.vertical_deflection_arcsec / 3600.0 * DEG)}
    info["heading_at_static_deg"] = heading_static / DEG
    roll_a, pitch_a = R_to_euler(R_a)[:2]
    return _Static((roll_a, pitch_a), bg, sig_bg, ba)


def _static_tilt_noise(acc_static: np.ndarray, grav: float, carry_s: float, noise, sig_bg: np.ndarray,
                       deflection_rad: float) -> float:
    """Sigma [rad] of the static tilt beyond the accelerometer-bias part, at the alignment epoch: the standard
    error of the static mean specific force / g (the larger of the white-noise value σ/√n and the spread of
    ``STATIC_BLOCKS`` block means / √blocks, which also holds for correlated noise), and the gyros' carry to the
    alignment epoch over ``carry_s``: ARW·√T and σ_bg·T (random walk and bias of the horizontal axes); and the
    deflection of the vertical ``deflection_rad`` (the accelerometers level on the true plumb line, the
    mechanization's normal gravity does not know its deflection), root-sum-squared."""
    n = acc_static.shape[0]
    se = float(np.max(acc_static.std(axis=0)) / np.sqrt(n))
    if n >= 10 * STATIC_BLOCKS:
        blocks = acc_static[: n - n % STATIC_BLOCKS].reshape(STATIC_BLOCKS, -1, 3).mean(axis=1)
        se = max(se, float(np.max(blocks.std(axis=0, ddof=1)) / np.sqrt(STATIC_BLOCKS)))
    carry = np.hypot(noise.gyro_wn_radps_rthz * np.sqrt(max(carry_s, 0.0)), float(np.max(sig_bg[:2])) * carry_s)
    return float(np.sqrt((se / grav) ** 2 + carry**2 + deflection_rad**2))


def _apply_overrides(x: _Inputs, roll_a: float, pitch_a: float, bg: np.ndarray, ba: np.ndarray):
    """``[alignment]`` roll/pitch/bias overrides; returns (roll, pitch, bg, ba)."""
    ac, info = x.cfg.alignment, x.info
    if ac.roll_deg is not None:
        roll_a = ac.roll_deg * DEG
        info["tilt_source"] += "; roll from config"
    if ac.pitch_deg is not None:
        pitch_a = ac.pitch_deg * DEG
        info["tilt_source"] += "; pitch from config"
    if len(ac.gyro_bias_radps) == 3:
        bg = np.array(ac.gyro_bias_radps, float)
        info["gyro_bias_source"] = "config"
    if len(ac.acc_bias_mps2) == 3:
        ba = np.array(ac.acc_bias_mps2, float)
        info["acc_bias_source"] = "config"
    return roll_a, pitch_a, bg, ba


def _antenna_to_imu(x: _Inputs, k_fix: int, t_state: float, R_n_b: np.ndarray, bg: np.ndarray, lever: np.ndarray):
    """IMU position (lat, lon, h) and NED velocity at the IMU sample time from the alignment fix (step 4)."""
    t, g = x.t, x.g
    t_fix = float(g.t_s[k_fix])
    w_sel = (t > t_fix - 0.1) & (t <= t_fix)
    w_b = (x.gyro[w_sel].mean(axis=0) if w_sel.any() else np.zeros(3)) - bg
    w_nb_b = w_b - R_n_b.T @ _omega_ie_ned(float(g.lat_rad[k_fix]))
    v_ant = x.v_ned[k_fix] if np.all(np.isfinite(x.v_ned[k_fix])) else np.zeros(3)
    v_imu = v_ant - R_n_b @ np.cross(w_nb_b, lever)
    R_e_n = R_ecef_ned(g.lat_rad[k_fix], g.lon_rad[k_fix])
    p_ant = lla_to_ecef(g.lat_rad[k_fix], g.lon_rad[k_fix], g.h_m[k_fix])
    p_imu = p_ant - R_e_n @ (R_n_b @ lever) + R_e_n @ v_imu * (t_state - t_fix)
    return ecef_to_lla(p_imu), v_imu


def _tilt_sigma(x: _Inputs, sig_ba: np.ndarray) -> float:
    """Roll/pitch sigma [rad]: the static tilt's marginal, or the configured one."""
    ac, info = x.cfg.alignment, x.info
    tb = info.get("tilt_bias_correlated")
    if tb is not None and ac.roll_deg is None and ac.pitch_deg is None:
        # marginal of the static tilt: horizontal accelerometer bias / g and the noise of the mean
        info["tilt_sigma_source"] = "static: accelerometer turn-on sigma / g and the noise of the mean"
        return float(np.hypot(np.max(sig_ba[:2]) / tb["gravity_mps2"], tb["tilt_noise_sigma_rad"]))
    info.pop("tilt_bias_correlated", None)
    predicted = info.get("tilt_sigma_predicted_deg")
    if predicted is not None and ac.roll_deg is None and ac.pitch_deg is None:
        floor = _explicit(ac, "sigma_roll_pitch_deg")
        info["tilt_sigma_source"] = ("in-motion prediction over the tilt window" +
                                     ("" if floor is None else ", floored at the configured sigma_roll_pitch_deg"))
        return max(predicted * DEG, 0.0 if floor is None else floor * DEG)
    info["tilt_sigma_source"] = "config sigma_roll_pitch_deg"
    return ac.sigma_roll_pitch_deg * DEG


def _tilt_bias_map(info: dict) -> np.ndarray | None:
    """A (3, 3) [rad per m/s²] with δθ^n = A δb_a when the tilt came from a static period, else None.

    At rest the error model's δv̇ = −[f^n×] δθ − R_n_b δb_a (module :mod:`fgnav.ins.error_model`, f^n = (0, 0, −g))
    vanishes in the horizontal for the combination the static levelling leaves: θ_N = (R_n_b δb_a)_E / g,
    θ_E = −(R_n_b δb_a)_N / g; the heading is not involved.
    """
    tb = info.get("tilt_bias_correlated")
    if tb is None or not str(info.get("tilt_sigma_source", "")).startswith("static"):
        return None
    M = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]) / tb["gravity_mps2"]
    return M @ np.asarray(tb["R_ned_b_static"], float)


def _explicit(ac, name: str) -> float | None:
    """``ac.<name>`` when the config sets it (differs from the field default), else None."""
    value = getattr(ac, name)
    return None if value == type(ac).__dataclass_fields__[name].default else value


def _motion_data(x: _Inputs) -> MotionData:
    reported = np.all(np.isfinite(x.g.vel_ned_mps), axis=1)
    return MotionData(x.t, x.gyro, x.acc, x.g, x.v_ned, x.speed_h, reported, x.cfg.aiding.gnss.vel_sigma_default_mps)


def _in_motion(x: _Inputs, k_fix: int, k_imu: int, heading: float, sig_heading: float, noise,
               offset: tuple[float, float, float, float] | None = None):
    """Windowed heading (when kinematic) and tilt without a static period; returns (heading, σ, (roll, pitch)).
    ``offset`` (μ, σ_μ, χ, σ_χ) [rad] (:func:`_course_offset`): μ is added to the windowed course, which replaces
    the heading passed in (χ + μ) only when its sigma is smaller than σ_χ."""
    g, info = x.g, x.info
    roll_q, pitch_q = _kinematic_tilt(x.t, x.acc, g, x.v_ned, k_fix, heading, grav_fn=gravity_ecef)
    d = _motion_data(x)
    t1 = float(g.t_s[k_fix])
    R_n_b1 = euler_to_R(roll_q, pitch_q, heading)
    span = max(WINDOW_CANDIDATES_S)
    rot = body_rotations(d, (t1 - span, t1 + span), k_imu, R_n_b1, float(g.lat_rad[k_fix]))
    sig = ImuSigmas(noise.gyro_turn_on_sigma_radps, noise.acc_turn_on_sigma_mps2, noise.gyro_wn_radps_rthz)
    hw = None
    if info.get("heading_source") == "kinematic (GNSS course)":
        # the windowed course needs the body's yaw at t1 equal to the course there (ψ(t₁) = ψ_ref): heading − μ
        R_course = R_n_b1 if offset is None else euler_to_R(roll_q, pitch_q, heading - offset[0])
        hw = windowed_heading(d, k_fix, rot, R_course, sig, x.cfg.alignment.sigma_heading_deg * DEG)
    if hw is not None and offset is not None and hw.sigma_rad > _floored_course_sigma(x, offset[3]):
        hw = None
    if hw is not None:
        heading, sig_heading = hw.value[0], hw.sigma_rad
        if offset is not None:
            heading, sig_heading = float(wrap_pi(heading + offset[0])), float(np.hypot(sig_heading, offset[1]))
        info["heading_source"] = "kinematic (GNSS course of the fixes in the heading window, carried by the gyros)"
        info["heading_window_s"] = hw.window_s
        info["heading_sigma_parts_deg"] = {k: float(v / DEG) for k, v in hw.parts_rad.items()}
    hr = WindowResult((heading,), sig_heading, (t1, t1), {})
    tw = windowed_tilt(d, k_fix, rot, hr, _gamma_n(g, k_fix), sig)
    if tw is None:  # no IMU samples in any window: the quasi-static tilt of the second before the epoch
        info["tilt_source"] = "mean specific force over the second before the alignment epoch (no static period)"
        return heading, sig_heading, (roll_q, pitch_q)
    info["tilt_source"] = ("mean specific force over the tilt window rotated to the alignment epoch by the gyros, "
                           "matched to the GNSS acceleration minus gravity (no static period)")
    info["tilt_window_s"] = tw.window_s
    info["tilt_sigma_predicted_deg"] = float(tw.sigma_rad / DEG)
    info["tilt_sigma_parts_deg"] = {k: float(v / DEG) for k, v in tw.parts_rad.items()}
    return heading, sig_heading, tw.value


def _offset_result(x: _Inputs, dataset: Dataset, k_fix: int, lever: np.ndarray, noise) -> OffsetResult | None:
    """:func:`fgnav.ins.course_offset.course_offset` at the alignment fix, with the fixes' speed and course where
    they have no velocity."""
    ga = dataset.gnss_available()
    speed = ga[S.SPEED].to_numpy(float) if S.SPEED in ga.columns else None
    course = ga[S.COURSE].to_numpy(float) * DEG if S.COURSE in ga.columns else None
    d, free = with_speed_course(_motion_data(x), speed, course)
    return course_offset(d, k_fix, _gamma_n(x.g, k_fix), lever, noise.acc_sf_sigma, free)


def _floored_course_sigma(x: _Inputs, sigma_rad: float) -> float:
    """A course sigma floored at ``sigma_heading_deg`` (the course-vs-heading model error, step 3)."""
    return max(float(sigma_rad), x.cfg.alignment.sigma_heading_deg * DEG)


def _offset_heading(x: _Inputs, heading: float, sig: float, offset: tuple) -> tuple[float, float]:
    """Heading and sigma [rad] with the course offset: (course, σ) of the kinematic heading, or of the epoch fix's
    velocity with its speed and course (:func:`fgnav.ins.course_offset._epoch_course`) when its sigma is smaller,
    plus μ: σ² = σ_course² + σ_μ²."""
    mu, sig_mu, chi, sig_chi = offset
    if np.isfinite(chi) and _floored_course_sigma(x, sig_chi) < sig:
        heading, sig = chi, _floored_course_sigma(x, sig_chi)
        x.info["heading_source"] = "kinematic (GNSS course)"
        x.info["heading_course_source"] = "the alignment fix's speed and course (sigma scaled by the residuals)"
    return float(wrap_pi(heading + mu)), float(np.hypot(sig, sig_mu))


#: entries of the course offset's sigma parts that are scales, not angles
_DIMENSIONLESS = ("residual_scale", "excitation_noise_share")


def _course_offset(x: _Inputs, dataset: Dataset, k_fix: int, lever: np.ndarray, noise) -> tuple | None:
    """(μ, σ_μ, χ, σ_χ) [rad]: the offset to add to the kinematic heading and the course of the alignment fix
    (NaN, inf: none), or None to keep the course plus the stated mounting.

    Only for a heading from the GNSS course, a mounting the config does not state and a vehicle with the NHC
    (``aiding.constraints.nhc``; not the ``pedestrian`` profile). ``alignment.course_offset``
    ``estimate``: always the acceleration-matching offset (unknown, σ = π, without usable intervals); ``assume``:
    only when it contradicts the stated mounting yaw (dataset R_v_b, else 0) by more than
    :data:`fgnav.ins.course_offset.CONTRADICTION_K` sigmas with the mounting's own sigma
    (``aiding.constraints.mounting_sigma_deg``). When used, its mounting R_P_b goes into
    ``info["mounting_from_alignment"]`` (the NHC's initial mounting, :func:`fgnav.models.installation.initial_calib`).
    """
    ac, cc, info = x.cfg.alignment, x.cfg.aiding.constraints, x.info
    # the offset is that of a body in a non-holonomic vehicle (course = the vehicle's heading); a walker's course
    # is not his body's heading (no NHC: the pedestrian profile)
    if (not str(info.get("heading_source", "")).startswith("kinematic") or info.get("mounting_source") == "config"
            or not cc.nhc):
        return None
    res = _offset_result(x, dataset, k_fix, lever, noise)
    assumed = float(np.radians(info.get("mounting_initial_rpy_deg", [0.0, 0.0, 0.0])[2]))
    out = {"mode": ac.course_offset, "assumed_deg": float(assumed / DEG)}
    if res is not None:
        out.update(offset_deg=float(res.offset_rad / DEG), sigma_deg=float(res.sigma_rad / DEG),
                   window_s=res.window_s, n_intervals=res.n_intervals, excitation_snr=res.excitation_snr,
                   imu_ahead_of_nhc_point_m=res.imu_ahead_m, gnss_time_offset_s=res.time_offset_s,
                   sigma_parts_deg={k: float(v if k in _DIMENSIONLESS else v / DEG) for k, v in res.parts_rad.items()},
                   contradicts_assumed=contradicts(res, assumed, cc.mounting_sigma_deg * DEG))
    use = ac.course_offset == "estimate" or bool(out.get("contradicts_assumed"))
    out["used"] = use
    info["course_offset"] = out
    if not use:
        return None
    if res is None:
        info["heading_offset_source"] = "unknown mounting yaw (no fix intervals to match accelerations)"
        return 0.0, SIGMA_UNKNOWN_RAD, np.nan, np.inf
    info["heading_offset_source"] = "course offset by acceleration matching (fgnav.ins.course_offset)"
    tilt = max(res.tilt_sigma_rad, cc.mounting_sigma_deg * DEG)
    info["mounting_from_alignment"] = {"rpy_deg": (R_to_euler(res.R_P_b) / DEG).tolist(),
                                       "sigma_rpy_deg": [tilt / DEG, tilt / DEG,
                                                         max(res.sigma_rad, cc.mounting_sigma_deg * DEG) / DEG]}
    if ac.course_offset == "assume":
        warnings.warn(f"alignment: the course offset from acceleration matching, {res.offset_rad / DEG:.1f} ± "
                      f"{res.sigma_rad / DEG:.1f} deg, contradicts the assumed mounting yaw {assumed / DEG:.1f} deg: "
                      "the heading and the NHC mounting take the estimate", AlignmentWarning, stacklevel=4)
    return res.offset_rad, res.sigma_rad, res.course_rad, res.course_sigma_rad


def _gamma_n(g, k: int) -> np.ndarray:
    """Gravity of the mechanization's model in NED at fix ``k`` [m/s²]."""
    r_e = lla_to_ecef(g.lat_rad[k], g.lon_rad[k], g.h_m[k])
    return R_ecef_ned(g.lat_rad[k], g.lon_rad[k]).T @ gravity_ecef(r_e)


def _velocity_sigma(x: _Inputs, k_fix: int) -> np.ndarray:
    """Initial velocity sigma (3,): ``sigma_vel_mps`` for a reported velocity; for one differenced from the fixes
    the differencing's own sigma (floored at ``sigma_vel_mps`` only where the config sets it)."""
    ac = x.cfg.alignment
    if np.all(np.isfinite(x.g.vel_ned_mps[k_fix])):
        return np.full(3, ac.sigma_vel_mps)
    floor = _explicit(ac, "sigma_vel_mps")
    sv = velocity_sigma(_motion_data(x), k_fix)
    x.info["sigma_vel_source"] = "differenced fixes: sqrt(sigma_p[k+1]^2 + sigma_p[k-1]^2) / (t[k+1] - t[k-1])"
    return np.maximum(sv, 0.0 if floor is None else floor)


def _quality_warning(info: dict) -> None:
    """``info["alignment_quality"]`` and an :class:`AlignmentWarning` when the initial attitude is poorly known."""
    sig_t, sig_h = info["sigma_roll_pitch_deg"], info["sigma_heading_deg"]
    poor = []
    if sig_t > POOR_TILT_SIGMA_DEG:
        poor.append(f"roll/pitch sigma {sig_t:.1f} deg")
    if sig_h > POOR_HEADING_SIGMA_DEG:
        poor.append(f"heading sigma {sig_h:.1f} deg")
    info["alignment_quality"] = "poor" if poor else "good"
    if poor:
        warnings.warn(f"alignment at t = {info['state_time_s']:.2f} s is poor ({', '.join(poor)}): start the "
                      "recording with a standstill of [alignment] static_min_s or more, give GNSS velocities or "
                      "fix sigmas that match the data, or set [alignment] roll_deg / pitch_deg / heading_deg",
                      AlignmentWarning, stacklevel=3)


@timed("align")
def align(dataset: Dataset, cfg: Config) -> InitialState:
    """Initial state at the IMU from the data alone (see module docstring); overrides from ``cfg.alignment``."""
    ac = cfg.alignment
    noise = to_si(cfg.imu)
    info: dict = {}
    t, gyro, acc = imu_arrays(dataset)
    g = gnss_table(dataset, cfg)
    if g.n == 0:
        raise ValueError("alignment needs at least one GNSS fix")
    calib, cinfo = initial_calib(dataset, cfg)
    info.update(cinfo)
    lever = calib.lever_arm_b_m
    still = detect_stillness(dataset.imu, cfg.aiding.constraints, float(g.lat_rad[0]), float(g.h_m[0]))
    v_ned = _velocities(g)
    info["velocity_source"] = "reported" if np.all(np.isfinite(g.vel_ned_mps)) else "reported/differenced"
    # the reported speed where the fixes have one (a phone's Doppler speed), else that of the velocities: speeds
    # differenced from 7-m phone fixes exceed min_speed_mps at a standstill
    speed_h = np.where(np.isfinite(g.speed_mps), g.speed_mps, np.hypot(v_ned[:, 0], v_ned[:, 1]))
    at_rest = _fixes_at_rest(t, still, g, speed_h)
    if at_rest.any():
        v_ned[at_rest], speed_h[at_rest] = 0.0, 0.0
        info["fixes_at_rest"] = int(at_rest.sum())
    x = _Inputs(t, gyro, acc, g, v_ned, speed_h, cfg, info)
    if ac.mode == "given" and (ac.roll_deg is None or ac.pitch_deg is None or ac.heading_deg is None):
        raise ConfigError("config key 'alignment.mode': 'given' needs roll_deg, pitch_deg and heading_deg")

    k_fix = _alignment_epoch(x, still)
    t_fix = float(g.t_s[k_fix])
    info["alignment_fix_time_s"] = t_fix
    info["alignment_speed_mps"] = float(x.speed_h[k_fix])
    k_imu = int(np.clip(np.searchsorted(t, t_fix), 0, t.size - 1))
    t_state = float(t[k_imu])
    static = _static_period(x, still, t_fix)
    heading, sig_heading = _kinematic_heading(x, k_fix)
    sig_heading = min(sig_heading, SIGMA_UNKNOWN_RAD)   # beyond 180 deg a heading sigma means "unknown"
    offset = _course_offset(x, dataset, k_fix, lever, noise)
    if offset is not None:
        heading, sig_heading = _offset_heading(x, heading, sig_heading, offset)
    sig_ba = np.full(3, noise.acc_turn_on_sigma_mps2)
    if static is not None:
        st = _static_alignment(x, static, k_imu, heading, lever, noise)
        (roll_a, pitch_a), bg, sig_bg, ba = st.roll_pitch, st.bg, st.sig_bg, st.ba
    else:
        bg, ba, sig_bg = np.zeros(3), np.zeros(3), np.full(3, noise.gyro_turn_on_sigma_radps)
        heading, sig_heading, (roll_a, pitch_a) = _in_motion(x, k_fix, k_imu, heading, sig_heading, noise,
                                                             offset)
        info["gyro_bias_source"] = "zero (no static period)"
        info["acc_bias_source"] = "zero (no static period)"
    roll_a, pitch_a, bg, ba = _apply_overrides(x, roll_a, pitch_a, bg, ba)
    R_n_b = euler_to_R(roll_a, pitch_a, heading)
    (lat, lon, h), v_imu = _antenna_to_imu(x, k_fix, t_state, R_n_b, bg, lever)
    info["state_time_s"] = t_state
    info["roll_pitch_heading_deg"] = [float(roll_a / DEG), float(pitch_a / DEG), float(heading / DEG)]
    info["gyro_bias_deg_per_h"] = (bg / (DEG / 3600.0)).tolist()
    info["acc_bias_mg"] = (ba / 9.80665e-3).tolist()
    sig_pos = np.maximum(ac.sigma_pos_m, g.sigma_ned_m[k_fix])
    sig_tilt = _tilt_sigma(x, sig_ba)
    sig_att = np.array([sig_tilt, sig_tilt, sig_heading])
    info["sigma_heading_deg"] = float(sig_heading / DEG)
    info["sigma_roll_pitch_deg"] = float(sig_tilt / DEG)
    _quality_warning(info)
    return InitialState(t_s=t_state, lat_rad=float(lat), lon_rad=float(lon), h_m=float(h), vel_ned_mps=v_imu,
                        R_ned_b=R_n_b, gyro_bias_radps=bg, acc_bias_mps2=ba, sigma_pos_ned_m=sig_pos,
                        sigma_vel_ned_mps=_velocity_sigma(x, k_fix), sigma_att_rad=sig_att,
                        sigma_gyro_bias_radps=sig_bg, sigma_acc_bias_mps2=sig_ba, info=info,
                        att_per_acc_bias=_tilt_bias_map(info))


@timed("align")
def realign_after(dataset: Dataset, cfg: Config, t_s: float) -> InitialState:
    """A new alignment from the data after ``t_s`` only, for re-initialisation after a divergence (used by the EKF
    and the graph). Automatic mode: a configured start time or attitude belongs to the start of the drive."""
    t_i = dataset.imu[S.T].to_numpy()
    t_g = dataset.gnss[S.T].to_numpy()
    sub = replace_dc(dataset, imu=dataset.imu.loc[t_i > t_s - T_EPS_S].reset_index(drop=True),
                     gnss=dataset.gnss.loc[t_g > t_s + T_EPS_S].reset_index(drop=True))
    ac = replace_dc(cfg.alignment, mode="auto", t_start_s=None, roll_deg=None, pitch_deg=None, heading_deg=None)
    return align(sub, replace_dc(cfg, alignment=ac))
