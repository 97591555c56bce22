"""In-motion alignment (no static period): tilt and heading over a window of fixes, with sigmas from the data's noise.

Noise of a GNSS velocity (:func:`velocity_terms`): a reported velocity carries its own sigma; a velocity differenced
from the fixes, v_k = (p[k+1] − p[k−1]) / (t[k+1] − t[k−1]), is a linear combination of two positions, so
σ_v = √(σ_p[k+1]² + σ_p[k−1]²) / (t[k+1] − t[k−1]) per axis. Any linear functional of several velocities
(an acceleration, a weighted course) gets its exact variance by collecting the coefficients per noise source
(:func:`functional_variance`): velocities differenced from neighbouring fixes share positions.

Window of length T around the alignment epoch t₁ (fixes with a velocity inside the IMU data, before t₁ first, then
after; no per-fix speed test, see :func:`_run_bounds`):

- the body rotation R_b1_b(t) from t to t₁ by the gyros (bias unknown: zero; Earth rate removed);
- tilt: R_n_b(roll, pitch, ψ) f̄_b1 = Δv_n / T − γ_n with f̄_b1 = mean of R_b1_b f̃_b over the window and Δv_n the
  GNSS velocity difference across it (Coriolis and transport rate neglected: < 0.01° at road speeds);
  predicted variance (tilt error = horizontal specific-force error / g):
  (σ_a(T)/g)² + (σ_ba/g)² + (σ_bg m)² + (N_g √m)² + (σ_vib/√n / g)² + (σ_ψ |ā_h| / g)²,
  m = mean |t − t₁| over the window (T/2 for a window ending at t₁), σ_bg, σ_ba the IMU turn-on sigmas,
  N_g the gyro white-noise density, σ_vib the sample-to-sample specific-force noise of the window;
- heading: courses χ_k = atan2(v_E, v_N) of the window's fixes, each carried to t₁ by the gyro heading change,
  weighted by 1 / ((σ_v,cross,k / v_k)² + (|ω_yaw,k| L / v_k)²), the second term the course-vs-heading error of a
  turning vehicle (lateral velocity ω_yaw L at an IMU L = :data:`SIDESLIP_ARM_M` from the non-holonomic point);
  σ² = var(weighted course noise) + (Σŵ_k |ω_yaw,k| L / v_k)² + (σ_bg Σŵ_k |t_k − t₁|)² (the turn term taken as
  fully correlated between fixes).
T is the candidate of :data:`WINDOW_CANDIDATES_S` with the smallest predicted variance. A window that reaches past
t₁ uses fixes the estimator processes again (a small correlation between the initial attitude and those fixes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import OMEGA_IE_RADPS
from ..rotations import R_to_euler, euler_to_R, exp_so3, wrap_pi

#: distance from the IMU to the vehicle's non-holonomic point assumed for the course-vs-heading error in turns
#: (not known at alignment: a car's IMU is at most about 3 m from its rear axle) [m]
SIDESLIP_ARM_M = 3.0
#: window lengths tried for the in-motion tilt and heading [s]
WINDOW_CANDIDATES_S = (1.0, 2.0, 4.0, 8.0, 12.0, 16.0, 20.0)


@dataclass
class MotionData:
    """What the in-motion stages read (arrays as in ``alignment._Inputs``)."""

    t: np.ndarray              # (n,) IMU times [s]
    gyro: np.ndarray           # (n, 3) body FRD [rad/s]
    acc: np.ndarray            # (n, 3) body FRD [m/s²]
    g: object                  # fgnav.models.stream.GnssTable
    v_ned: np.ndarray          # (m, 3) GNSS NED velocity [m/s]
    speed_h: np.ndarray        # (m,) [m/s]
    reported: np.ndarray       # (m,) bool: velocity reported (else differenced from positions)
    vel_sigma_default_mps: float


@dataclass
class WindowResult:
    """One in-motion estimate: value [rad], predicted sigma [rad], window (t_start, t_end) [s], its parts."""

    value: tuple[float, ...]
    sigma_rad: float
    window_s: tuple[float, float]
    parts_rad: dict


def velocity_terms(d: MotionData, k: int) -> list[tuple[tuple[str, int], float, np.ndarray]]:
    """Noise sources of GNSS velocity ``k``: [(source key, coefficient, sigma NED (3,))]."""
    g = d.g
    if d.reported[k]:
        sv = g.sigma_vel_ned_mps[k]
        sv = np.where(np.isfinite(sv), sv, d.vel_sigma_default_mps)
        return [(("v", k), 1.0, sv)]
    lo, hi = max(k - 1, 0), min(k + 1, g.n - 1)
    dt = float(g.t_s[hi] - g.t_s[lo])
    if not dt > 0.0:
        raise ValueError(f"{g.n} GNSS fix(es) from t = {g.t_s[lo]:.3f} s: a velocity needs two fixes to difference")
    return [(("p", hi), 1.0 / dt, g.sigma_ned_m[hi]), (("p", lo), -1.0 / dt, g.sigma_ned_m[lo])]


def functional_variance(d: MotionData, weights: dict[int, np.ndarray]) -> float:
    """Variance of Σ_k a_k · v_k for NED weight vectors a_k (3,) keyed by fix index, shared sources combined."""
    acc: dict = {}
    for k, a in weights.items():
        for key, c, sig in velocity_terms(d, k):
            coef, _ = acc.get(key, (np.zeros(3), sig))
            acc[key] = (coef + c * np.asarray(a, float), sig)
    return float(sum(np.sum(coef**2 * sig**2) for coef, sig in acc.values()))


def velocity_sigma(d: MotionData, k: int) -> np.ndarray:
    """Per-axis NED sigma (3,) of GNSS velocity ``k`` [m/s]."""
    return np.sqrt([functional_variance(d, {k: e}) for e in np.eye(3)])


def _run_bounds(d: MotionData, k1: int) -> tuple[int, int]:
    """First and last fix of the run of usable fixes (finite velocity, inside the IMU) around k1.

    No speed test per fix: on noisy differenced velocities single fixes cross ``min_speed_mps`` at random; the
    heading's (v/σ_v)² weights make slow fixes irrelevant and the tilt does not need speed.
    """
    g = d.g
    ok = np.all(np.isfinite(d.v_ned), axis=1) & (g.t_s >= d.t[0]) & (g.t_s <= d.t[-1])
    ok[k1] = True
    kb = k1
    while kb - 1 >= 0 and ok[kb - 1] and g.t_s[k1] - g.t_s[kb - 1] <= max(WINDOW_CANDIDATES_S) + 1e-6:
        kb -= 1
    ka = k1
    while ka + 1 < g.n and ok[ka + 1] and g.t_s[ka + 1] - g.t_s[k1] <= max(WINDOW_CANDIDATES_S) + 1e-6:
        ka += 1
    return kb, ka


def _windows(d: MotionData, k1: int) -> list[tuple[int, int]]:
    """Candidate (k0, k_end) fix windows: length T from the candidates, data before t₁ first, then after."""
    t_g, kb, ka = d.g.t_s, *_run_bounds(d, k1)
    t1, out = float(t_g[k1]), []
    for T in WINDOW_CANDIDATES_S:
        tb = min(T, t1 - t_g[kb])
        ta = min(T - tb, t_g[ka] - t1)
        k0 = int(np.searchsorted(t_g, t1 - tb - 1e-6))
        ke = int(np.searchsorted(t_g, t1 + ta + 1e-6) - 1)
        if t_g[ke] - t_g[k0] > 0.5 and (k0, ke) not in out:
            out.append((k0, ke))
    return out


@dataclass
class _BodyRotations:
    """R_b1_b (n, 3, 3) for IMU rows i0..i1 (body at t to body at the alignment epoch row i_ep)."""

    i0: int
    R_b1_b: np.ndarray

    def at(self, rows: np.ndarray) -> np.ndarray:
        return self.R_b1_b[rows - self.i0]


def body_rotations(d: MotionData, t_span: tuple[float, float], i_ep: int, R_n_b1: np.ndarray,
                   lat_rad: float) -> _BodyRotations:
    """Gyro-integrated R_b1_b over the IMU rows covering ``t_span`` (zero bias, Earth rate removed with R_n_b1)."""
    i0 = min(int(np.searchsorted(d.t, t_span[0])), i_ep)
    i1 = max(int(np.searchsorted(d.t, t_span[1], side="right")) - 1, i_ep)
    w_ie_n = OMEGA_IE_RADPS * np.array([np.cos(lat_rad), 0.0, -np.sin(lat_rad)])
    w_ie_b = R_n_b1.T @ w_ie_n  # the attitude changes by a turn at most: Earth-rate error < 0.1 deg over 40 s
    R = np.empty((i1 - i0 + 1, 3, 3))
    R[0] = np.eye(3)
    dts = np.diff(d.t[i0:i1 + 1])
    for j, (w, dt) in enumerate(zip(d.gyro[i0:i1], dts)):
        R[j + 1] = R[j] @ exp_so3((w - w_ie_b) * dt)  # R_b0_b(t_{j+1}) = R_b0_b(t_j) Exp(ω dt)
    R_b1_b = np.einsum("ji,njk->nik", R[i_ep - i0], R)
    return _BodyRotations(i0, R_b1_b)


@dataclass
class ImuSigmas:
    """Turn-on sigmas and white-noise density used in the predictions."""

    bg_radps: float
    ba_mps2: float
    gyro_wn_radps_rthz: float


def _imu_rows(d: MotionData, t0: float, t1: float) -> np.ndarray:
    return np.flatnonzero((d.t > t0) & (d.t <= t1))


def _yaw_rates(d: MotionData, rot: _BodyRotations, R_n_b1: np.ndarray, t_s: np.ndarray) -> np.ndarray:
    """Yaw rate [rad/s] at times ``t_s``: gyro mean over ±0.5 s projected on the down axis of the body."""
    out = np.zeros(len(t_s))
    for j, tk in enumerate(t_s):
        rows = np.flatnonzero((d.t > tk - 0.5) & (d.t <= tk + 0.5))
        rows = rows[(rows >= rot.i0) & (rows < rot.i0 + len(rot.R_b1_b))]
        if rows.size:
            down_b = (R_n_b1 @ rot.at(rows[rows.size // 2:rows.size // 2 + 1])[0]).T @ np.array([0.0, 0.0, 1.0])
            out[j] = float(d.gyro[rows].mean(axis=0) @ down_b)
    return out


def windowed_heading(d: MotionData, k1: int, rot: _BodyRotations, R_n_b1: np.ndarray, s: ImuSigmas,
                     floor_rad: float) -> WindowResult | None:
    """Course of several fixes carried to t₁ by the gyros, weighted by (v/σ_v,cross)² (module docstring)."""
    g, t1 = d.g, float(d.g.t_s[k1])
    psi_ref = float(np.arctan2(d.v_ned[k1, 1], d.v_ned[k1, 0]))
    best = None
    for k0, ke in _windows(d, k1):
        ks = np.arange(k0, ke + 1)
        rows = np.clip(np.searchsorted(d.t, g.t_s[ks]), rot.i0, rot.i0 + len(rot.R_b1_b) - 1)
        yaw_k = np.array([R_to_euler(R_n_b1 @ R)[2] for R in rot.at(rows)])
        chi = np.arctan2(d.v_ned[ks, 1], d.v_ned[ks, 0])
        carried = wrap_pi(chi - yaw_k)  # χ_k + (ψ(t₁) − ψ(t_k)) − ψ_ref, ψ(t₁) = ψ_ref
        cross = np.stack([-np.sin(chi), np.cos(chi), np.zeros_like(chi)], axis=1)
        sv_cross = np.array([np.sqrt(functional_variance(d, {k: c})) for k, c in zip(ks, cross)])
        v = np.maximum(d.speed_h[ks], 1e-3)
        # course-vs-heading model error of a turning vehicle: lateral velocity ω_yaw · L at the IMU [rad]
        model = np.abs(_yaw_rates(d, rot, R_n_b1, g.t_s[ks])) * SIDESLIP_ARM_M / v
        w = 1.0 / ((sv_cross / v) ** 2 + model**2)
        w_hat = w / w.sum()
        var_noise = functional_variance(d, {int(k): wh * c / vk for k, wh, c, vk in zip(ks, w_hat, cross, v)})
        m = float(np.sum(w_hat * np.abs(g.t_s[ks] - t1)))
        parts = {"noise": float(np.sqrt(var_noise)), "turn_sideslip": float(np.sum(w_hat * model)),
                 "gyro_bias": s.bg_radps * m, "gyro_noise": s.gyro_wn_radps_rthz * float(np.sqrt(m))}
        sig = float(np.sqrt(sum(p**2 for p in parts.values())))
        if best is None or sig < best.sigma_rad:
            best = WindowResult((float(wrap_pi(psi_ref + np.sum(w_hat * carried))),), sig,
                                (float(g.t_s[k0]), float(g.t_s[ke])), parts)
    if best is None:
        return None
    best.sigma_rad = max(best.sigma_rad, floor_rad)
    return best


def windowed_tilt(d: MotionData, k1: int, rot: _BodyRotations, heading: WindowResult, gam_n: np.ndarray,
                  s: ImuSigmas) -> WindowResult | None:
    """(roll, pitch) from the window's mean specific force at t₁ and GNSS acceleration (module docstring)."""
    from scipy.optimize import least_squares  # deferred: scipy is heavy and needed only here

    g, t1, psi = d.g, float(d.g.t_s[k1]), heading.value[0]
    grav = float(np.linalg.norm(gam_n))
    best = None
    for k0, ke in _windows(d, k1):
        ta, tb = float(g.t_s[k0]), float(g.t_s[ke])
        T = tb - ta
        rows = _imu_rows(d, ta, tb)
        rows = rows[(rows >= rot.i0) & (rows < rot.i0 + len(rot.R_b1_b))]
        if rows.size < 2:
            continue
        f_b1 = np.einsum("nij,nj->i", rot.at(rows), d.acc[rows]) / rows.size
        a_n = (d.v_ned[ke] - d.v_ned[k0]) / T
        u_n = a_n - gam_n
        sig_a = np.sqrt([functional_variance(d, {ke: e / T, k0: -e / T}) for e in np.eye(3)[:2]])
        vib = float(np.max(np.std(np.diff(d.acc[rows, :2], axis=0), axis=0)) / np.sqrt(2.0 * rows.size))
        m = float(np.mean(np.abs(d.t[rows] - t1)))
        parts = {"gnss_acceleration": float(np.max(sig_a)) / grav, "acc_bias": s.ba_mps2 / grav,
                 "gyro_bias": s.bg_radps * m, "gyro_noise": s.gyro_wn_radps_rthz * np.sqrt(m),
                 "vibration": vib / grav, "heading": heading.sigma_rad * float(np.hypot(a_n[0], a_n[1])) / grav}
        sig = float(np.sqrt(sum(p**2 for p in parts.values())))
        if best is not None and sig >= best.sigma_rad:
            continue
        r0 = float(np.arctan2(-f_b1[1], -f_b1[2]))
        p0 = float(np.arctan2(f_b1[0], np.hypot(f_b1[1], f_b1[2])))
        sol = least_squares(lambda x: euler_to_R(x[0], x[1], psi) @ f_b1 - u_n, [r0, p0])
        best = WindowResult((float(sol.x[0]), float(sol.x[1])), sig, (ta, tb), parts)
    return best
