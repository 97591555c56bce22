"""Static calibration of an IMU: static periods, turn-on biases, noise densities, Gauss-Markov parameters.

- :func:`detect_static` — windows whose gyro and accel moving standard deviations are at the sensor-noise level
  (thresholds found from the quietest windows of the record unless given), optionally gated by GNSS speed
  (the thesis's ZUPT rule: < 5 cm/s).
- :func:`turn_on_biases` — thesis eqs. 4.16-4.17 (Kong 2000): ``b_a = mean(f^b) - R_b_n f_0^n`` with the
  at-rest specific force ``f_0^n = (0, 0, -γ)`` (NED) and ``R_b_n`` from the given or the coarse roll/pitch;
  ``b_g = mean(ω^b) - R_b_n ω_ie^n`` when the full attitude is known, else ``mean(ω^b)``. With the coarse
  attitude from the same data only the bias component along gravity is observable (the horizontal components
  are absorbed into roll/pitch); :func:`acc_bias_multi_position` recovers all three from ≥ 4 static poses.
- :func:`noise_density_1s` — thesis eq. 4.8 (Gao 2007): mean of the variances of 1-s blocks → white-noise
  density ``q = σ² / (2 BW)`` (two-sided, BW = fs/2 by default, so ``q = σ² Δt`` and ``N = √q``).
- :func:`allan_deviation` and :func:`allan_noise` — overlapping Allan deviation; white-noise density N from the
  −½-slope part (``σ_A(τ) = N / √τ``, N read at τ = 1 s) and bias instability from the flat part
  (``B = min σ_A / 0.664``, IEEE Std 952).
- :func:`fit_gauss_markov` — thesis eqs. 4.9-4.10: wavelet approximation of long static data (std-rule level),
  autocorrelation fit ``R(τ) = σ² e^{-β|τ|}``, driving-noise density ``q = 2σ²β``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pywt
from scipy.optimize import curve_fit

from .. import schema as S
from ..constants import OMEGA_IE_RADPS
from ..frames import normal_gravity
from ..rotations import euler_to_R
from .wavelet import approximation, select_level_std

#: GNSS speed below which the vehicle is taken to be at rest (thesis ZUPT rule)
ZUPT_SPEED_MPS = 0.05
#: Allan deviation at its minimum over the bias instability (IEEE Std 952-1997, sqrt(2 ln 2 / π))
BIAS_INSTABILITY_FACTOR = 0.664


def _moving_std(x: np.ndarray, n: int) -> np.ndarray:
    """Centred moving standard deviation over ``n`` samples (edges padded), shape of ``x``."""
    n = max(2, int(n))
    k = np.ones(n) / n
    xp = np.pad(x, (n // 2, n - 1 - n // 2), mode="edge")
    m1 = np.convolve(xp, k, mode="valid")
    m2 = np.convolve(xp * xp, k, mode="valid")
    return np.sqrt(np.maximum(m2 - m1 * m1, 0.0))


@dataclass(frozen=True)
class StaticDetection:
    """Static periods of an IMU record.

    mask : (n,) bool, True where static; intervals : list of (t_start_s, t_end_s);
    gyro_std_threshold_radps, acc_std_threshold_mps2 : thresholds on the moving std of |ω| and |f|
    window_s : moving-window length
    """

    mask: np.ndarray
    intervals: list[tuple[float, float]]
    gyro_std_threshold_radps: float
    acc_std_threshold_mps2: float
    window_s: float


def detect_static(imu: pd.DataFrame, window_s: float = 1.0, min_duration_s: float = 5.0,
                  gyro_std_threshold_radps: float | None = None, acc_std_threshold_mps2: float | None = None,
                  threshold_factor: float = 3.0, quiet_percentile: float = 5.0,
                  gnss: pd.DataFrame | None = None, zupt_speed_mps: float = ZUPT_SPEED_MPS) -> StaticDetection:
    """Find static periods from the IMU (and GNSS speed if given).

    A sample is static when the moving std over ``window_s`` of |ω| and of |f| are both below their thresholds.
    Default thresholds: ``threshold_factor`` × the ``quiet_percentile`` percentile of the moving std (the
    quietest windows are the sensor noise; a record that is static throughout still works). With ``gnss``
    (``speed_mps`` or velocity columns), epochs faster than ``zupt_speed_mps`` veto the surrounding interval.
    Runs shorter than ``min_duration_s`` are dropped.
    """
    t = imu[S.T].to_numpy(float)
    fs = 1.0 / float(np.median(np.diff(t)))
    n = int(round(window_s * fs))
    wn = _moving_std(np.linalg.norm(imu[S.GYRO].to_numpy(float), axis=1), n)
    fn = _moving_std(np.linalg.norm(imu[S.ACC].to_numpy(float), axis=1), n)
    thr_g = gyro_std_threshold_radps or threshold_factor * float(np.percentile(wn, quiet_percentile))
    thr_a = acc_std_threshold_mps2 or threshold_factor * float(np.percentile(fn, quiet_percentile))
    mask = (wn <= thr_g) & (fn <= thr_a)
    if gnss is not None and len(gnss):
        tg = gnss[S.T].to_numpy(float)
        if S.SPEED in gnss.columns:
            sp = gnss[S.SPEED].to_numpy(float)
        else:
            sp = np.hypot(gnss[S.VEL[0]].to_numpy(float), gnss[S.VEL[1]].to_numpy(float))
        moving_g = np.interp(t, tg, (sp > zupt_speed_mps).astype(float), left=0.0, right=0.0) > 0
        mask &= ~moving_g
    intervals = []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(int), [0]])))
    for a, b in zip(edges[::2], edges[1::2]):
        if t[b - 1] - t[a] >= min_duration_s:
            intervals.append((float(t[a]), float(t[b - 1])))
        else:
            mask[a:b] = False
    return StaticDetection(mask, intervals, float(thr_g), float(thr_a), float(window_s))


def hold_static(imu: pd.DataFrame, intervals, margin_s: float) -> tuple[pd.DataFrame, list]:
    """Replace ``gyro_*``/``acc_*`` inside each static interval by the interval's mean (a new DataFrame).

    During a standstill the true angular rate and specific force are constant, so the period mean is their best
    estimate (plus the biases, which the backends keep estimating); the samples' white noise, which a backend
    would otherwise integrate into attitude and velocity (heading random walk N √T), is removed. Each interval
    (t_start, t_end) [s] is shrunk by ``margin_s`` at both ends (the detector's centred window reaches that far
    into the motion). Returns (DataFrame, the held intervals as [t_start, t_end] lists).
    """
    out = imu.copy()
    t = imu[S.T].to_numpy(float)
    cols = S.GYRO + S.ACC
    x = imu[cols].to_numpy(float, copy=True)
    held = []
    for a, b in intervals:
        a, b = a + margin_s, b - margin_s
        sel = (t >= a) & (t <= b)
        if b <= a or sel.sum() < 2:
            continue
        x[sel] = x[sel].mean(axis=0)
        held.append([float(a), float(b)])
    out[cols] = x
    return out, held


def coarse_level(f_b) -> tuple[float, float]:
    """Roll, pitch [rad] from the mean specific force in body FRD (Groves 2013 eq. 5.101 / 14.x)."""
    f = np.asarray(f_b, float)
    roll = float(np.arctan2(-f[1], -f[2]))
    pitch = float(np.arctan2(f[0], np.hypot(f[1], f[2])))
    return roll, pitch


@dataclass(frozen=True)
class TurnOnBiases:
    """Turn-on biases from a static period.

    acc_bias_mps2, gyro_bias_radps : (3,) body FRD
    roll_rad, pitch_rad : attitude used (given or coarse)
    attitude_source : ``given`` or ``coarse`` (coarse: only the bias along gravity is observable)
    earth_rate_removed : whether R_b_n ω_ie^n was subtracted (needs the heading)
    acc_bias_sigma_mps2, gyro_bias_sigma_radps : (3,) standard errors of the means (std / √n)
    n_samples, t_start_s, t_end_s : data used
    """

    acc_bias_mps2: np.ndarray
    gyro_bias_radps: np.ndarray
    roll_rad: float
    pitch_rad: float
    attitude_source: str
    earth_rate_removed: bool
    acc_bias_sigma_mps2: np.ndarray
    gyro_bias_sigma_radps: np.ndarray
    n_samples: int
    t_start_s: float
    t_end_s: float


def turn_on_biases(imu: pd.DataFrame, lat_rad: float, h_m: float = 0.0, interval: tuple[float, float] | None = None,
                   roll_rad: float | None = None, pitch_rad: float | None = None,
                   heading_rad: float | None = None) -> TurnOnBiases:
    """Turn-on biases from a static period (thesis eqs. 4.16-4.17).

    Parameters
    ----------
    imu : schema'd IMU DataFrame (body FRD)
    lat_rad, h_m : position (normal gravity γ and Earth rate)
    interval : (t_start_s, t_end_s) of the static period; None = the whole frame
    roll_rad, pitch_rad : known attitude; None = coarse levelling from the mean specific force
    heading_rad : known heading; with roll/pitch it lets the Earth rate be removed from the gyro bias
    """
    t = imu[S.T].to_numpy(float)
    sel = np.ones(t.size, bool) if interval is None else (t >= interval[0]) & (t <= interval[1])
    if sel.sum() < 2:
        raise ValueError("turn_on_biases: fewer than 2 samples in the static interval")
    f = imu.loc[sel, S.ACC].to_numpy(float)
    w = imu.loc[sel, S.GYRO].to_numpy(float)
    f_mean, w_mean = f.mean(axis=0), w.mean(axis=0)
    source = "given"
    if roll_rad is None or pitch_rad is None:
        roll_rad, pitch_rad = coarse_level(f_mean)
        source = "coarse"
    psi = 0.0 if heading_rad is None else heading_rad
    R_ned_b = euler_to_R(roll_rad, pitch_rad, psi)
    gamma = float(normal_gravity(lat_rad, h_m))
    f0_b = R_ned_b.T @ np.array([0.0, 0.0, -gamma])  # at rest the specific force is -g
    b_a = f_mean - f0_b
    earth = heading_rad is not None and source == "given"
    if earth:
        w_ie_n = OMEGA_IE_RADPS * np.array([np.cos(lat_rad), 0.0, -np.sin(lat_rad)])
        b_g = w_mean - R_ned_b.T @ w_ie_n
    else:
        b_g = w_mean
    n = int(sel.sum())
    return TurnOnBiases(b_a, b_g, float(roll_rad), float(pitch_rad), source, bool(earth),
                        f.std(axis=0, ddof=1) / np.sqrt(n), w.std(axis=0, ddof=1) / np.sqrt(n), n,
                        float(t[sel][0]), float(t[sel][-1]))


def acc_bias_multi_position(f_means_b, gamma_mps2: float) -> tuple[np.ndarray, float]:
    """Accelerometer bias from the mean specific forces of ≥ 4 static poses: ``|f_i - b| = γ`` (sphere centre).

    Linear least squares on ``|f_i|² - 2 f_i·b + |b|² = γ²``; returns (b (3,) [m/s²], RMS residual of |f_i - b| - γ).
    """
    F = np.asarray(f_means_b, float)
    if F.shape[0] < 4:
        raise ValueError(f"acc_bias_multi_position needs >= 4 poses, got {F.shape[0]}")
    A = np.column_stack([2.0 * F, np.ones(F.shape[0])])
    y = np.sum(F * F, axis=1)
    sol = np.linalg.lstsq(A, y, rcond=None)[0]
    b = sol[:3]
    resid = np.linalg.norm(F - b, axis=1) - gamma_mps2
    return b, float(np.sqrt(np.mean(resid**2)))


@dataclass(frozen=True)
class NoiseDensity:
    """White-noise densities per axis: ``density`` = √q [unit/√Hz], ``variance`` the mean 1-s variance [unit²]."""

    density: np.ndarray
    variance: np.ndarray
    bandwidth_hz: float
    block_s: float
    n_blocks: int


def noise_density_1s(x, fs_hz: float, bandwidth_hz: float | None = None, block_s: float = 1.0) -> NoiseDensity:
    """Thesis eq. 4.8: mean variance of ``block_s`` blocks → ``q = σ² / (2 BW)``, density ``√q``.

    Parameters
    ----------
    x : (n,) or (n, m) static samples (one column per axis)
    fs_hz : sampling rate; ``bandwidth_hz`` defaults to fs/2 (then ``q = σ²/fs``, matching a per-sample sigma
        ``N/√Δt`` of a white noise of density N)
    """
    x = np.asarray(x, float)
    x2 = x[:, None] if x.ndim == 1 else x
    m = int(round(block_s * fs_hz))
    nb = x2.shape[0] // m
    if nb < 1 or m < 2:
        raise ValueError("noise_density_1s: not enough samples for one block")
    blocks = x2[: nb * m].reshape(nb, m, x2.shape[1])
    var = blocks.var(axis=1, ddof=1).mean(axis=0)
    bw = fs_hz / 2.0 if bandwidth_hz is None else bandwidth_hz
    dens = np.sqrt(var / (2.0 * bw))
    if x.ndim == 1:
        dens, var = dens[:1], var[:1]
    return NoiseDensity(dens, var, float(bw), float(block_s), int(nb))


def allan_deviation(x, fs_hz: float, n_taus: int = 40, max_fraction: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan deviation of a rate signal (IEEE Std 952), log-spaced cluster times.

    Parameters
    ----------
    x : (n,) rate samples (e.g. rad/s); fs_hz : sampling rate
    max_fraction : largest τ as a fraction of the record length (the estimate degrades beyond ~10 %)

    Returns
    -------
    (tau_s (k,), adev (k,)) in the unit of ``x``
    """
    x = np.asarray(x, float)
    n = x.size
    tau0 = 1.0 / fs_hz
    theta = np.concatenate([[0.0], np.cumsum(x)]) * tau0
    m_max = max(1, int(n * max_fraction))
    ms = np.unique(np.round(np.logspace(0, np.log10(m_max), n_taus)).astype(int))
    adev = np.empty(ms.size)
    for j, m in enumerate(ms):
        d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[: -2 * m]
        adev[j] = np.sqrt(np.sum(d * d) / (2.0 * (m * tau0) ** 2 * d.size))
    return ms * tau0, adev


@dataclass(frozen=True)
class AllanNoise:
    """Allan-deviation noise terms of one axis.

    white_density : N [unit/√Hz] (= σ_A at τ = 1 s on the −½ line); white_slope : fitted log-log slope of the
    white-noise region; bias_instability : B = min σ_A / 0.664; tau_min_s : τ of the minimum;
    tau_s, adev : the curve
    """

    white_density: float
    white_slope: float
    bias_instability: float
    tau_min_s: float
    tau_s: np.ndarray
    adev: np.ndarray


def allan_noise(x, fs_hz: float, white_tau_max_s: float | None = None, n_taus: int = 40) -> AllanNoise:
    """White-noise density and bias instability from the Allan deviation.

    The white-noise region is the part of the curve from the shortest τ up to ``white_tau_max_s`` (default: a
    decade below the minimum of the curve, at least 3 points); its slope is fitted freely (reported) and N is
    the −½-slope line's value at τ = 1 s: ``log N = mean(log σ_A + ½ log τ)``.
    """
    tau, ad = allan_deviation(x, fs_hz, n_taus)
    k_min = int(np.argmin(ad))
    lim = white_tau_max_s if white_tau_max_s is not None else max(tau[k_min] / 10.0, tau[min(2, tau.size - 1)])
    sel = tau <= lim
    if sel.sum() < 3:
        sel = np.zeros(tau.size, bool)
        sel[: min(3, tau.size)] = True
    lt, la = np.log10(tau[sel]), np.log10(ad[sel])
    slope = float(np.polyfit(lt, la, 1)[0])
    n_wn = float(10 ** np.mean(la + 0.5 * lt))
    return AllanNoise(n_wn, slope, float(ad[k_min] / BIAS_INSTABILITY_FACTOR), float(tau[k_min]), tau, ad)


@dataclass(frozen=True)
class GaussMarkovFit:
    """First-order Gauss-Markov fit ``R(τ) = σ² e^{-β|τ|}`` (thesis eqs. 4.9-4.10).

    sigma : steady-state σ [unit]; beta_per_s : β [1/s]; tau_s : 1/β; q : driving-noise density 2σ²β
    [unit²/s]; level : wavelet level of the smoothing; lags_s, autocorr : the fitted curve
    """

    sigma: float
    beta_per_s: float
    tau_s: float
    q: float
    level: int
    lags_s: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    autocorr: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))


def autocorrelation(x, max_lag: int) -> np.ndarray:
    """Biased autocorrelation estimate R(k) = Σ x_i x_{i+k} / n of the de-meaned signal, k = 0..max_lag (FFT)."""
    x = np.asarray(x, float) - np.mean(x)
    n = x.size
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    fx = np.fft.rfft(x, nfft)
    r = np.fft.irfft(fx * np.conj(fx), nfft)[: max_lag + 1] / n
    return r


def fit_gauss_markov(x, fs_hz: float, level: int | None = None, max_lag_s: float | None = None,
                     wavelet: str = "db8") -> GaussMarkovFit:
    """Gauss-Markov σ², β from static data: wavelet approximation → autocorrelation → least squares.

    Parameters
    ----------
    x : (n,) static samples of one axis
    fs_hz : sampling rate [Hz]
    level : wavelet level; None = the std rule (:func:`fgnav.preprocess.wavelet.select_level_std`), capped so
        that the smoothing filter's support S = (2^L - 1)(filter length - 1) samples stays below half the
        correlation time seen in the raw autocorrelation (a longer smoother would distort the exponential)
    max_lag_s : longest lag fitted; default: 3 × the lag where R first falls below R(1)/e (capped at n/10)

    Smoothing convolves R with the filter's own autocorrelation (support ±S): for lags > S the shape
    σ² e^{-βτ} is unchanged (amplitude × ∫cosh(βu)ρ_h(u)du ≈ 1 for βS ≪ 1), so only lags ≥ max(S, 1) are
    fitted; lag 0 always carries the white noise and is never used.
    """
    x = np.asarray(x, float)
    n = x.size
    r_raw = autocorrelation(x, n // 10)
    below = np.flatnonzero(r_raw[1:] < r_raw[1] / np.e)
    k_e = int(below[0]) + 1 if below.size else n // 10
    taps = pywt.Wavelet(wavelet).dec_len - 1
    if level is None:
        lvl = select_level_std(x, fs_hz, wavelet).level
        while lvl > 0 and (2 ** lvl - 1) * taps > k_e / 2:
            lvl -= 1
    else:
        lvl = int(level)
    a = approximation(x, lvl, wavelet, pad=0)
    r = autocorrelation(a, n // 10)
    k_max = int(min(n // 10, round(max_lag_s * fs_hz) if max_lag_s else 3 * k_e))
    k_min = int(max(1, min((2 ** lvl - 1) * taps, k_max // 4)))
    lags = np.arange(k_min, k_max + 1) / fs_hz
    rr = r[k_min: k_max + 1]

    def model(tau, s2, beta):
        return s2 * np.exp(-beta * tau)

    p0 = (max(r_raw[1], 1e-300), fs_hz / max(k_e, 1))
    (s2, beta), _ = curve_fit(model, lags, rr, p0=p0, bounds=([0.0, 0.0], [np.inf, np.inf]), maxfev=10000)
    sigma = float(np.sqrt(s2))
    beta = float(beta)
    return GaussMarkovFit(sigma, beta, 1.0 / beta if beta > 0 else np.inf, 2.0 * s2 * beta, lvl,
                          np.arange(r.size) / fs_hz, r)
