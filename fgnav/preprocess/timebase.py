"""Phone IMU time base: Δt regularisation, jitter and dropped samples, IMU–GNSS clock offset.

Phone sensor time stamps jitter by milliseconds around a nominal interval and samples are sometimes dropped
(the thesis's "fastest" Android rate created gaps). Two regularisations are offered:

``constant`` (thesis §6.2.3)
    The Δt series is denoised by its wavelet approximation at the level where the approximation's std stops
    falling; its mean is the constant interval (0.0392 s for the Moto-X) and the rows are re-stamped
    ``t_k = t_0 + k Δt``. Correct only without dropped samples (each drop shifts all later rows by Δt).
``fit`` (default)
    Each sample gets an integer sample index ``i_k = i_{k-1} + round(Δt_k / Δt_nominal)`` (a drop makes a step
    of 2 or more); the time stamps are fitted by a robust (Huber IRLS) line ``t = t_0 + Δt i``, which absorbs the
    sampling-clock rate error; the rows are re-stamped on that line and the dropped samples are filled on the
    uniform grid by linear interpolation of the rates. The jitter (fit residuals) is reported.

The IMU–GNSS clock offset is estimated by cross-correlating a GNSS-derived signal with the same quantity from
the IMU (:func:`estimate_clock_offset`): the turn rate (course rate of the GNSS velocity vs the gyro rate about
the mean gravity direction) or the horizontal acceleration magnitude; both need no mounting knowledge.
Caveat of ``turn_rate``: the course of a point ahead of the rear axle leads the heading (sideslip β ≈ L ψ̇ / v, so
the course rate ≈ ψ̇(t + L/v)); the estimate is then biased by about -L/v. Measured on ``hguide-motox`` against the
EXACT truth trajectory (true offset 0): turn_rate -0.36 s (100 Hz truth), -0.51 s (1 Hz); acc_h -0.01 s.
Use ``acc_h`` for a car unless the IMU sits at the rear axle.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pandas as pd

from .. import schema as S
from ..frames import lla_to_ned
from ..constants import DEG
from .wavelet import approximation, select_level_std

#: Huber tuning constant (95 % efficiency for Gaussian residuals)
HUBER_K = 1.345


@dataclass(frozen=True)
class TimeBaseReport:
    """What a Δt regularisation did.

    Attributes
    ----------
    method : ``constant`` or ``fit``
    dt_s : the regular sampling interval [s]
    t0_s : time of sample index 0 [s]
    n_in, n_out : rows before / after (``n_out - n_in`` = dropped samples filled)
    n_dropped : dropped samples detected (index steps > 1)
    n_duplicate : samples whose Δt rounds to 0 intervals (removed)
    jitter_rms_s, jitter_max_s : RMS and max |residual| of the stamps about the regular grid [s]
    wavelet_level : level used for the Δt series (``constant`` method), -1 otherwise
    drop_rows : output rows that were filled (dropped samples)
    """

    method: str
    dt_s: float
    t0_s: float
    n_in: int
    n_out: int
    n_dropped: int
    n_duplicate: int
    jitter_rms_s: float
    jitter_max_s: float
    wavelet_level: int = -1
    drop_rows: np.ndarray | None = None


def sample_indices(t_s, dt_nominal_s: float | None = None) -> tuple[np.ndarray, float]:
    """Integer sample index of every stamp: ``i_k = i_{k-1} + round(Δt_k / Δt_nominal)``.

    ``dt_nominal_s`` defaults to the median Δt. Returns (indices (n,) int, Δt_nominal).
    """
    t = np.asarray(t_s, float)
    d = np.diff(t)
    dt0 = float(dt_nominal_s or np.median(d))
    steps = np.rint(d / dt0).astype(np.int64)
    return np.concatenate([[0], np.cumsum(steps)]), dt0


def robust_line(x, y, k: float = HUBER_K, iterations: int = 20) -> tuple[float, float, np.ndarray]:
    """Huber IRLS fit ``y = a + b x``; returns (a, b, residuals). Scale by the MAD of the residuals."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    xm = x.mean()
    A = np.column_stack([np.ones_like(x), x - xm])
    w = np.ones_like(x)
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    for _ in range(iterations):
        r = y - A @ coef
        s = 1.4826 * np.median(np.abs(r - np.median(r)))
        if s <= 0:
            break
        u = np.abs(r) / (k * s)
        w = np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-12))
        sw = np.sqrt(w)
        new = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)[0]
        if np.allclose(new, coef, rtol=0, atol=1e-15 * max(1.0, abs(coef[0]))):
            coef = new
            break
        coef = new
    a = coef[0] - coef[1] * xm
    return float(a), float(coef[1]), y - (a + coef[1] * x)


def constant_dt(t_s, level: int | None = None) -> tuple[float, int]:
    """The thesis's constant interval: mean of the wavelet approximation of the Δt series (std-rule level).

    Returns (Δt [s], level used).
    """
    d = np.diff(np.asarray(t_s, float))
    lvl = select_level_std(d).level if level is None else int(level)
    return float(np.mean(approximation(d, lvl))), lvl


def regularize_imu(imu: pd.DataFrame, method: Literal["fit", "constant"] = "fit",
                   dt_nominal_s: float | None = None) -> tuple[pd.DataFrame, TimeBaseReport]:
    """Re-stamp an IMU DataFrame on a regular grid (see module docstring for the two methods).

    Parameters
    ----------
    imu : schema'd IMU DataFrame (``t_s``, ``gyro_*_radps``, ``acc_*_mps2``, optional ``mag_*_ut``)
    method : ``fit`` (robust line through the stamps, drops filled) or ``constant`` (thesis)
    dt_nominal_s : nominal interval for the sample-index rounding (default: median Δt)

    Returns
    -------
    (IMU DataFrame on the regular grid, :class:`TimeBaseReport`)
    """
    t = imu[S.T].to_numpy(float)
    if t.size < 3:
        raise ValueError("regularize_imu needs at least 3 samples")
    cols = [c for c in imu.columns if c != S.T]
    if method == "constant":
        dt, lvl = constant_dt(t)
        t_new = t[0] + dt * np.arange(t.size)
        resid = t - t_new
        out = imu.copy()
        out[S.T] = t_new
        return out.reset_index(drop=True), TimeBaseReport(
            "constant", dt, float(t[0]), t.size, t.size, 0, 0, float(np.sqrt(np.mean(resid**2))),
            float(np.max(np.abs(resid))), lvl, np.zeros(0, int))
    if method != "fit":
        raise ValueError(f"method must be 'fit' or 'constant', got {method!r}")
    idx, dt0 = sample_indices(t, dt_nominal_s)
    steps = np.diff(idx)
    keep = np.concatenate([[True], steps > 0])
    n_dup = int(np.sum(~keep))
    t_k, idx_k = t[keep], idx[keep]
    t0, dt, resid = robust_line(idx_k, t_k)
    # a refined nominal interval can change the rounding of long series: redo once with the fitted one
    idx2, _ = sample_indices(t_k, dt)
    if not np.array_equal(idx2, idx_k - idx_k[0]):
        idx_k = idx2
        t0, dt, resid = robust_line(idx_k, t_k)
    grid = np.arange(idx_k[0], idx_k[-1] + 1)
    data = imu.loc[keep, cols].to_numpy(float)
    filled = np.empty((grid.size, len(cols)))
    for j in range(len(cols)):
        filled[:, j] = np.interp(grid, idx_k, data[:, j])
    out = pd.DataFrame(filled, columns=cols)
    out.insert(0, S.T, t0 + dt * grid)
    drop_rows = np.setdiff1d(grid, idx_k) - grid[0]
    return out[list(imu.columns)], TimeBaseReport(
        "fit", dt, t0, t.size, grid.size, int(drop_rows.size), n_dup, float(np.sqrt(np.mean(resid**2))),
        float(np.max(np.abs(resid))), -1, drop_rows)


def resample_imu(imu: pd.DataFrame, t_new_s) -> pd.DataFrame:
    """Resample an IMU DataFrame onto new stamps preserving the increments (fgnav row convention).

    Rows hold mean rates over ``(t[k-1], t[k]]``; the cumulative integrals ∫ω dt, ∫f dt are interpolated
    linearly at ``t_new_s`` and differenced, so angles and velocity changes are conserved. Magnetometer
    columns (instantaneous) are interpolated directly. ``t_new_s`` must lie inside the original span.
    """
    t = imu[S.T].to_numpy(float)
    tn = np.asarray(t_new_s, float)
    if tn[0] < t[0] or tn[-1] > t[-1]:
        raise ValueError("resample_imu: new stamps must lie within the original time span")
    out = {S.T: tn}
    dtk = np.diff(t)
    for c in [c for c in S.GYRO + S.ACC if c in imu.columns]:
        cum = np.concatenate([[0.0], np.cumsum(imu[c].to_numpy(float)[1:] * dtk)])
        ci = np.interp(tn, t, cum)
        rate = np.empty_like(tn)
        rate[1:] = np.diff(ci) / np.diff(tn)
        rate[0] = np.interp(tn[0], t, imu[c].to_numpy(float))
        out[c] = rate
    for c in [c for c in S.MAG if c in imu.columns]:
        out[c] = np.interp(tn, t, imu[c].to_numpy(float))
    return pd.DataFrame(out)


# ------------------------------------------------------------------------------------------------ clock offset


@dataclass(frozen=True)
class ClockOffset:
    """IMU–GNSS clock offset estimate.

    ``offset_s`` is to be ADDED to the IMU stamps to put them on the GNSS clock (an IMU whose stamps run late by
    d seconds gives ``offset_s = -d``). ``correlation`` is the peak normalised correlation, ``signal`` the
    quantity correlated, ``lags_s``/``correlations`` the scanned curve.
    """

    offset_s: float
    correlation: float
    signal: str
    n_samples: int
    lags_s: np.ndarray
    correlations: np.ndarray


def _gnss_velocity_ne(gnss: pd.DataFrame, use_velocity: bool = True) -> np.ndarray:
    """(n, 2) north/east velocity [m/s]: the velocity columns, else central differences of positions."""
    if use_velocity and all(c in gnss.columns for c in S.VEL[:2]) and \
            np.isfinite(gnss[S.VEL[:2]].to_numpy(float)).all():
        return gnss[S.VEL[:2]].to_numpy(float)
    lat = gnss[S.LAT].to_numpy(float) * DEG
    lon = gnss[S.LON].to_numpy(float) * DEG
    h = gnss[S.H].to_numpy(float)
    ned = lla_to_ned(lat, lon, h, (lat[0], lon[0], h[0]))
    t = gnss[S.T].to_numpy(float)
    return np.column_stack([np.gradient(ned[:, 0], t), np.gradient(ned[:, 1], t)])


def _boxcar(t, x, width_s):
    """Centred moving average of ``x`` over ``width_s`` (uniformly-sampled ``t`` assumed, odd window)."""
    dt = np.median(np.diff(t))
    n = max(1, int(round(width_s / dt)))
    n += 1 - n % 2
    k = np.ones(n) / n
    xp = np.pad(x, n // 2, mode="edge")
    return np.convolve(xp, k, mode="valid")


def estimate_clock_offset(imu: pd.DataFrame, gnss: pd.DataFrame, signal: Literal["turn_rate", "acc_h"] = "turn_rate",
                          max_offset_s: float = 1.0, step_s: float = 0.002, min_speed_mps: float = 2.0,
                          use_velocity: bool = True) -> ClockOffset:
    """Estimate the IMU–GNSS clock offset by cross-correlation.

    Parameters
    ----------
    imu : schema'd IMU DataFrame (gyro, accel in body FRD; mounting need not be known)
    gnss : schema'd GNSS DataFrame with ``vel_north_mps``/``vel_east_mps`` or positions
    signal : ``turn_rate`` — GNSS course rate d/dt atan2(v_E, v_N) (central differences) vs the gyro rate about
        the down direction ``-ω·f̄/|f̄|`` (f̄: mean specific force, i.e. "up" in the body); ``acc_h`` —
        |dv_NE/dt| vs the horizontal part of the specific force ``|f - (f·u)u|``
    max_offset_s, step_s : scanned offsets ±max and resolution (refined by a parabola through the peak)
    min_speed_mps : GNSS epochs slower than this are ignored (course undefined)
    use_velocity : use the GNSS velocity columns when present; False differentiates the positions (immune to a
        receiver whose velocity output is filtered or time-tagged differently from its positions)

    The IMU signal is averaged over the GNSS differencing window (two GNSS intervals) so that both sides are the
    same mean over the same interval; the correlation is scanned over ``offset`` by interpolating the IMU
    signal at ``t_gnss - offset``.
    """
    t_i = imu[S.T].to_numpy(float)
    w = imu[S.GYRO].to_numpy(float)
    f = imu[S.ACC].to_numpy(float)
    up_b = f.mean(axis=0)
    up_b /= np.linalg.norm(up_b)
    t_g = gnss[S.T].to_numpy(float)
    v = _gnss_velocity_ne(gnss, use_velocity)
    dt_g = float(np.median(np.diff(t_g)))
    speed = np.hypot(v[:, 0], v[:, 1])
    if signal == "turn_rate":
        course = np.unwrap(np.arctan2(v[:, 1], v[:, 0]))
        g_sig = np.gradient(course, t_g)
        i_sig = -(w @ up_b)
        valid = speed > min_speed_mps
        valid[1:-1] &= (speed[:-2] > min_speed_mps) & (speed[2:] > min_speed_mps)
    elif signal == "acc_h":
        a = np.column_stack([np.gradient(v[:, 0], t_g), np.gradient(v[:, 1], t_g)])
        g_sig = np.hypot(a[:, 0], a[:, 1])
        fh = f - np.outer(f @ up_b, up_b)
        i_sig = np.linalg.norm(fh, axis=1)
        valid = np.ones(t_g.size, bool)
    else:
        raise ValueError(f"signal must be 'turn_rate' or 'acc_h', got {signal!r}")
    # IMU rows are means over (t[k-1], t[k]]: their centre is half an interval earlier
    t_c = t_i - 0.5 * np.concatenate([[np.median(np.diff(t_i))], np.diff(t_i)])
    i_smooth = _boxcar(t_c, i_sig, 2.0 * dt_g)
    valid[[0, -1]] = False
    valid &= (t_g - max_offset_s > t_c[0] + dt_g) & (t_g + max_offset_s < t_c[-1] - dt_g)
    if valid.sum() < 10:
        raise ValueError(f"estimate_clock_offset: only {int(valid.sum())} usable GNSS epochs")
    tg, gs = t_g[valid], g_sig[valid]
    gs = (gs - gs.mean()) / (gs.std() + 1e-300)
    lags = np.arange(-max_offset_s, max_offset_s + 0.5 * step_s, step_s)
    rho = np.empty(lags.size)
    for j, tau in enumerate(lags):
        s = np.interp(tg - tau, t_c, i_smooth)
        s = (s - s.mean()) / (s.std() + 1e-300)
        rho[j] = float(np.mean(s * gs))
    k = int(np.argmax(rho))
    best = lags[k]
    if 0 < k < lags.size - 1:
        den = rho[k - 1] - 2 * rho[k] + rho[k + 1]
        if den < 0:
            best = lags[k] + 0.5 * step_s * (rho[k - 1] - rho[k + 1]) / den
    return ClockOffset(float(best), float(rho[k]), signal, int(valid.sum()), lags, rho)
