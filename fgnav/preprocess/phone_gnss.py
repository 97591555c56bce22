"""Phone GNSS fixes → position sigmas and a horizontal velocity with sigmas (thesis §6.2.1).

A phone reports latitude, longitude, height, a horizontal accuracy and a horizontal speed (Android
``Location``: ``getAccuracy()`` is the radius of 68 % horizontal confidence; newer phones add a bearing, speed and
bearing accuracies and a vertical accuracy). The thesis turned that into an e-frame position/velocity update:

- velocity: the course made good from consecutive positions gives the direction, the reported speed the length,
  ``v_N = s cos c``, ``v_E = s sin c``, ``v_U = 0``;
- position sigmas: σ_U = 2 × horizontal accuracy; σ_N, σ_E the horizontal accuracy split along the course
  (``σ_N = hacc |cos c|``, ``σ_E = hacc |sin c|``; ``pos_sigma_model="thesis"``) — or, model ``isotropic``,
  the per-axis sigma of a circular Gaussian whose 68 % radius is hacc: ``σ = hacc / 1.5096``;
- velocity sigmas by covariance propagation (first order) of ``v = s [cos c, sin c]``::

      σ²_vN = cos²c σ_s² + s² sin²c σ_c²,   σ²_vE = sin²c σ_s² + s² cos²c σ_c²

  with the course sigma of differenced positions ``σ_c = σ_⊥ / |Δr|`` (σ_⊥² = σ_h,a² + σ_h,b², per-axis
  horizontal sigmas of the two fixes, isotropic model) and, when no speed accuracy is reported, the speed
  sigma of the same differences along the track, ``σ_s = σ_∥ / Δt``. Reported speed / bearing accuracies replace
  the propagated values. σ_vU is the propagated sigma of differenced heights, ``√(σ_U,a² + σ_U,b²) / Δt``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np
import pandas as pd

from .. import schema as S
from ..constants import DEG
from ..frames import lla_to_ned

#: optional columns a phone reader may provide beyond :mod:`fgnav.schema`
SIGMA_SPEED = "sigma_speed_mps"
SIGMA_COURSE = "sigma_course_deg"
VACC = "vert_acc_m"
#: 68 % radius of a circular 2-D Gaussian in units of its per-axis sigma: sqrt(-2 ln 0.32)
R68_PER_SIGMA = float(np.sqrt(-2.0 * np.log(0.32)))
#: thesis: vertical position sigma = 2 × horizontal accuracy
VERTICAL_FACTOR = 2.0


@dataclass(frozen=True)
class PhoneGnssReport:
    """How the velocities and sigmas were made.

    course_source : per-epoch ``made_good`` / ``reported`` counts
    pos_sigma_model : ``thesis`` or ``isotropic``
    median_sigma_vel_h_mps : median horizontal velocity sigma √(σ_vN² + σ_vE²)
    n_low_speed : epochs below ``min_speed_mps`` (course undefined: σ_c = π/√3, uniform course)
    sigma_speed_estimated_mps : the speed noise from :func:`speed_noise_sigma` (``speed_sigma="estimated"``),
        else nan
    """

    course_source: dict
    pos_sigma_model: str
    median_sigma_vel_h_mps: float
    n_low_speed: int
    sigma_speed_estimated_mps: float = float("nan")
    correlation: FixErrorCorrelation | None = None


def speed_noise_sigma(t_s: np.ndarray, speed_mps: np.ndarray, min_speed_mps: float = 0.5) -> float:
    """White-noise sigma of a reported speed series from its own roughness [m/s] (nan if too few samples).

    The second difference of three consecutive speeds on a regular grid, Δ²s_k = s_{k+1} − 2 s_k + s_{k−1}, holds
    the vehicle's jerk × Δt² plus the noise with variance 6 σ_s² (independent samples); a car's jerk is small
    most of the time, so the robust spread (1.4826 × median absolute deviation) of Δ²s over epochs at speed
    (≥ ``min_speed_mps``: no rectification of |v| near zero) and with equal spacing gives σ_s = MAD·1.4826 / √6.
    An upper bound where the vehicle's jerk contributes.
    """
    t = np.asarray(t_s, float)
    s = np.asarray(speed_mps, float)
    if t.size < 5:
        return float("nan")
    dt = np.diff(t)
    d2 = s[2:] - 2.0 * s[1:-1] + s[:-2]
    ok = (np.abs(dt[1:] - dt[:-1]) < 0.1 * np.median(dt)) & (np.minimum(np.minimum(s[2:], s[1:-1]), s[:-2])
                                                              >= min_speed_mps) & np.isfinite(d2)
    if ok.sum() < 10:
        return float("nan")
    d2 = d2[ok]
    mad = np.median(np.abs(d2 - np.median(d2)))
    return float(1.4826 * mad / np.sqrt(6.0))


@dataclass(frozen=True)
class FixErrorCorrelation:
    """Time correlation of the fix errors, fitted to the fixes themselves (:func:`fix_error_correlation`).

    tau_s : correlation time of the correlated part [s]; correlated_fraction : its share of the error variance;
    sigma_factor : k = √((1 − f) + f · 2τ/Δt), the equivalent-white-noise factor on the per-fix sigma; n_fixes,
    max_lag_s : data used; ok : False when the record was too short (k = 1 then); sigma_white_m, sigma_corr_m :
    the fitted per-axis sigmas σ_w, σ_m of the white and the Gauss-Markov part [m] (nan when not ok)
    """

    tau_s: float
    correlated_fraction: float
    sigma_factor: float
    n_fixes: int
    max_lag_s: float
    ok: bool
    sigma_white_m: float = float("nan")
    sigma_corr_m: float = float("nan")


def fix_error_correlation(t_s, ned_h_m, vel_h_mps, sigma_vel_axis_mps: float, max_lag_s: float = 180.0,
                          tau_grid_s=None) -> FixErrorCorrelation:
    """Fit the fix errors' time correlation from the fixes and their own (Doppler) velocity.

    r_k = p_k − Σ v Δt (trapezoid) removes the motion, so that r_{k+L} − r_k = e_{k+L} − e_k − (the integrated
    velocity error). For a fix error = white (σ_w²) + first-order Gauss-Markov (σ_m², τ) and a white velocity
    error of ``sigma_vel_axis_mps`` per axis, the per-axis mean square over lag L·Δt is (variogram)::

        E[(r_{k+L} − r_k)²] = 2 σ_w² + 2 σ_m² (1 − e^{−LΔt/τ}) + σ_v² (L − ½) Δt²

    (the trapezoid sum of L white velocity errors weights its two end samples by ½), fitted by linear least squares
    in (σ_w², σ_m²) on a grid of τ (lags 1 … ``max_lag_s``). A filter that treats the fixes as independent
    over-weights them: over a window long against τ the mean of N fixes has the variance
    σ² (f (1 + φ)/(1 − φ) + 1 − f) / N with φ = e^{−Δt/τ} (the sum of the AR(1) autocorrelations φ^|j|), that of
    N independent fixes of sigma k σ with k² = (1 − f) + f (1 + φ)/(1 − φ) ≈ (1 − f) + f 2τ/Δt for τ ≫ Δt
    (f = σ_m²/(σ_w² + σ_m²)): the equivalent white-noise sigma factor.

    t_s : (n,) [s]; ned_h_m : (n, 2) horizontal positions N, E [m]; vel_h_mps : (n, 2) v_N, v_E [m/s]
    """
    t = np.asarray(t_s, float)
    p = np.asarray(ned_h_m, float)
    v = np.asarray(vel_h_mps, float)
    n = t.size
    dt_med = float(np.median(np.diff(t))) if n > 1 else 1.0
    n_lag = int(round(max_lag_s / dt_med))
    if n < 3 * n_lag or n_lag < 5:
        return FixErrorCorrelation(float("nan"), float("nan"), 1.0, n, max_lag_s, False)
    dt = np.diff(t)
    r = p - np.vstack([np.zeros((1, 2)), np.cumsum(0.5 * (v[1:] + v[:-1]) * dt[:, None], axis=0)])
    lags = np.arange(1, n_lag + 1)
    msd = np.array([np.mean((r[L:] - r[:-L]) ** 2) for L in lags])          # per-axis mean square
    y = msd - sigma_vel_axis_mps**2 * (lags - 0.5) * dt_med**2
    taus = np.arange(dt_med, 2.0 * max_lag_s, dt_med) if tau_grid_s is None else np.asarray(tau_grid_s, float)
    best = None
    for tau in taus:
        A = np.column_stack([np.full(lags.size, 2.0), 2.0 * (1.0 - np.exp(-lags * dt_med / tau))])
        x, *_ = np.linalg.lstsq(A, y, rcond=None)
        x = np.maximum(x, 0.0)
        cost = float(np.sum((A @ x - y) ** 2))
        if best is None or cost < best[0]:
            best = (cost, float(tau), x)
    _, tau, (s_w2, s_m2) = best
    f = float(s_m2 / (s_w2 + s_m2)) if s_w2 + s_m2 > 0 else 0.0
    phi = np.exp(-dt_med / tau)
    k = float(np.sqrt((1.0 - f) + f * (1.0 + phi) / (1.0 - phi)))
    return FixErrorCorrelation(tau, f, k, n, max_lag_s, True, float(np.sqrt(s_w2)), float(np.sqrt(s_m2)))


def _course_made_good(t: np.ndarray, ned: np.ndarray, hacc: np.ndarray):
    """Course made good from position differences (thesis): the differencing pairs ``ia``, ``ib`` (central
    (k-1, k+1), one-sided at the ends), their Δt [s], the course [rad], the sigma across the track of the
    difference [m] and the course sigma [rad] (inf where the fixes coincide). ``ned`` (n, 3) [m], ``hacc`` (n,) [m]."""
    n = t.size
    ia = np.concatenate([[0], np.arange(0, n - 2), [n - 2]])
    ib = np.concatenate([[1], np.arange(2, n), [n - 1]])
    dN = ned[ib, 0] - ned[ia, 0]
    dE = ned[ib, 1] - ned[ia, 1]
    dt = t[ib] - t[ia]
    dist = np.hypot(dN, dE)
    c_made = np.arctan2(dE, dN)
    sig_h_axis = hacc / R68_PER_SIGMA
    sig_perp = np.sqrt(sig_h_axis[ia] ** 2 + sig_h_axis[ib] ** 2)
    sig_c_made = np.where(dist > 0, sig_perp / np.maximum(dist, 1e-9), np.inf)
    return ia, ib, dt, c_made, sig_perp, sig_c_made


def _reported_course(df: pd.DataFrame, course: str, speed: np.ndarray, min_speed_mps: float,
                     source: str) -> tuple[np.ndarray, np.ndarray]:
    """(reported course (n,) [rad], NaN where absent; which fixes use it) for the ``course`` rule of
    :func:`phone_fixes_to_gnss`."""
    n = len(df)
    rep_c = df[S.COURSE].to_numpy(float) * DEG if S.COURSE in df.columns else np.full(n, np.nan)
    if course == "made_good":
        use_rep = np.zeros(n, bool)
    elif course == "reported":
        if S.COURSE not in df.columns:
            raise S.InputError("course='reported' needs a course_deg column", source, S.COURSE)
        use_rep = np.isfinite(rep_c)
    elif course == "auto":
        use_rep = np.isfinite(rep_c) & (speed >= min_speed_mps)
    else:
        raise ValueError(f"course must be 'auto', 'made_good' or 'reported', got {course!r}")
    return rep_c, use_rep


def _position_sigmas(model: str, hacc: np.ndarray, c: np.ndarray, min_split_fraction: float,
                     correlation: Callable[[], FixErrorCorrelation]):
    """(σ_N, σ_E (n,) [m], the fitted correlation or None) of position-sigma ``model`` (module docstring) from the
    accuracy radius ``hacc`` (n,) [m] and the course ``c`` (n,) [rad]; ``correlation()`` fits the fixes' error
    correlation (only the ``correlated`` and ``white_part`` models need it)."""
    sig_h_axis = hacc / R68_PER_SIGMA
    if model == "thesis":
        floor = min_split_fraction * hacc
        return np.maximum(hacc * np.abs(np.cos(c)), floor), np.maximum(hacc * np.abs(np.sin(c)), floor), None
    if model == "isotropic":
        return sig_h_axis, sig_h_axis, None
    if model in ("correlated", "white_part"):
        corr = correlation()
        if model == "correlated":
            return sig_h_axis * corr.sigma_factor, sig_h_axis * corr.sigma_factor, corr
        # the white remainder of the isotropic per-fix variance: σ² (1 − f) (the Gauss-Markov part is modelled
        # by the backend's correlated GNSS-error states)
        f_corr = corr.correlated_fraction if corr.ok else 0.0
        return sig_h_axis * np.sqrt(1.0 - f_corr), sig_h_axis * np.sqrt(1.0 - f_corr), corr
    raise ValueError("pos_sigma_model must be 'thesis', 'isotropic', 'correlated' or 'white_part', got "
                     f"{model!r}")


def phone_fixes_to_gnss(fixes: pd.DataFrame, course: Literal["auto", "made_good", "reported"] = "auto",
                        pos_sigma_model: Literal["thesis", "isotropic", "correlated", "white_part"] = "thesis",
                        min_speed_mps: float = 0.5,
                        min_split_fraction: float = 0.1, source: str = "",
                        speed_sigma: Literal["propagated", "estimated"] = "propagated",
                        ) -> tuple[pd.DataFrame, PhoneGnssReport]:
    """GNSS DataFrame with ``vel_*`` and ``sigma_vel_*`` (and position sigmas) from phone fixes.

    Parameters
    ----------
    fixes : DataFrame with ``t_s, lat_deg, lon_deg, h_m, horiz_acc_m, speed_mps`` and optionally
        ``course_deg`` (reported bearing, clockwise from north), ``sigma_speed_mps``, ``sigma_course_deg``,
        ``vert_acc_m``
    course : ``made_good`` (thesis: from the positions k-1 → k+1; one-sided at the ends), ``reported`` (the
        bearing column), ``auto`` (the bearing where finite and the speed ≥ ``min_speed_mps``, else made good)
    pos_sigma_model : see module docstring; ``thesis`` sigmas are floored at ``min_split_fraction`` × hacc so
        that the axis across the course never gets a zero sigma
    min_speed_mps : below it the course carries no information (σ_c = π/√3) — the velocity is still s·[cos, sin]
    source : name for error messages
    speed_sigma : without a reported speed accuracy, ``propagated`` (thesis: σ_s of the differenced positions) or
        ``estimated`` (the reported speed is a Doppler measurement, not a position difference: its own white
        noise from :func:`speed_noise_sigma`; a reported Doppler bearing then gets σ_c = σ_s / s, the same
        isotropic velocity noise across the track)

    Returns
    -------
    (validated GNSS DataFrame, :class:`PhoneGnssReport`)
    """
    for col in (S.T, S.LAT, S.LON, S.H, S.HACC, S.SPEED):
        if col not in fixes.columns:
            raise S.InputError(f"phone fixes need column {col!r}", source, col)
    df = fixes.reset_index(drop=True)
    n = len(df)
    t = df[S.T].to_numpy(float)
    lat = df[S.LAT].to_numpy(float) * DEG
    lon = df[S.LON].to_numpy(float) * DEG
    h = df[S.H].to_numpy(float)
    hacc = df[S.HACC].to_numpy(float)
    speed = df[S.SPEED].to_numpy(float)
    if n < 2:
        raise S.InputError("need at least 2 fixes for a course made good", source, S.T)
    ned = lla_to_ned(lat, lon, h, (lat[0], lon[0], h[0]))
    ia, ib, dt, c_made, sig_perp, sig_c_made = _course_made_good(t, ned, hacc)

    rep_c, use_rep = _reported_course(df, course, speed, min_speed_mps, source)
    c = np.where(use_rep, rep_c, c_made)
    sig_c = sig_c_made.copy()
    has_rep_sc = np.zeros(n, bool)
    if SIGMA_COURSE in df.columns:
        rep_sc = df[SIGMA_COURSE].to_numpy(float) * DEG
        has_rep_sc = use_rep & np.isfinite(rep_sc) & (rep_sc > 0)
        sig_c = np.where(has_rep_sc, rep_sc, sig_c)
    low = speed < min_speed_mps
    sig_c = np.where(low, np.pi / np.sqrt(3.0), np.minimum(sig_c, np.pi / np.sqrt(3.0)))

    sig_s = sig_perp / np.maximum(dt, 1e-9)  # along-track sigma of the same differences (isotropic: = σ_⊥)
    sigma_speed_est = float("nan")
    if speed_sigma == "estimated":
        sigma_speed_est = speed_noise_sigma(t, speed, min_speed_mps)
        if np.isfinite(sigma_speed_est):
            sig_s = np.full(n, sigma_speed_est)
            # Doppler bearing: across-track velocity noise = the along-track one, σ_c = σ_s / s
            sig_c = np.where(use_rep & ~low & ~has_rep_sc, sigma_speed_est / np.maximum(speed, min_speed_mps),
                             sig_c)
    elif speed_sigma != "propagated":
        raise ValueError(f"speed_sigma must be 'propagated' or 'estimated', got {speed_sigma!r}")
    if SIGMA_SPEED in df.columns:
        rep_ss = df[SIGMA_SPEED].to_numpy(float)
        sig_s = np.where(np.isfinite(rep_ss) & (rep_ss > 0), rep_ss, sig_s)

    cc, sc = np.cos(c), np.sin(c)
    v_n, v_e = speed * cc, speed * sc
    # covariance propagation of v = s [cos c, sin c]
    s_vn = np.sqrt(cc**2 * sig_s**2 + speed**2 * sc**2 * sig_c**2)
    s_ve = np.sqrt(sc**2 * sig_s**2 + speed**2 * cc**2 * sig_c**2)
    sig_v_axis = float(np.median(np.hypot(s_vn, s_ve)) / np.sqrt(2.0))
    s_n, s_e, corr = _position_sigmas(pos_sigma_model, hacc, c, min_split_fraction,
                                      lambda: fix_error_correlation(t, ned[:, :2], np.column_stack([v_n, v_e]),
                                                                    sig_v_axis))
    s_u = VERTICAL_FACTOR * hacc
    if VACC in df.columns:
        va = df[VACC].to_numpy(float)
        s_u = np.where(np.isfinite(va) & (va > 0), va, s_u)
    s_vu = np.sqrt(s_u[ia] ** 2 + s_u[ib] ** 2) / np.maximum(dt, 1e-9)

    out = pd.DataFrame({S.T: t, S.LAT: df[S.LAT].to_numpy(float), S.LON: df[S.LON].to_numpy(float), S.H: h,
                        S.POS_SIGMA[0]: s_n, S.POS_SIGMA[1]: s_e, S.POS_SIGMA[2]: s_u,
                        S.VEL[0]: v_n, S.VEL[1]: v_e, S.VEL[2]: np.zeros(n),
                        S.VEL_SIGMA[0]: s_vn, S.VEL_SIGMA[1]: s_ve, S.VEL_SIGMA[2]: s_vu,
                        S.SPEED: speed, S.COURSE: np.mod(c / DEG, 360.0), S.HACC: hacc})
    for extra in (S.QUALITY, S.NSAT):
        if extra in df.columns:
            out[extra] = df[extra].to_numpy()
    out = S.validate_gnss(out, source)
    rep = PhoneGnssReport({"made_good": int(np.sum(~use_rep)), "reported": int(np.sum(use_rep))}, pos_sigma_model,
                          float(np.median(np.hypot(s_vn, s_ve))), int(np.sum(low)), sigma_speed_est,
                          corr)
    return out, rep
