"""Wavelet denoising of IMU signals with automatic level-of-decomposition (LOD) selection.

The thesis (chapter 6.2.3, after Nassar 2003) replaces each raw phone signal by its discrete-wavelet
approximation (db8) at a level chosen per signal:

- kinematic signals (``select_level_spectrum``): FFT of the raw signal → a threshold frequency between the
  motion and the noise (≈ 0.5 Hz for the Moto-X x accelerometer) → the level whose approximation holds nothing
  above the threshold. The approximation of level ``L`` keeps the band ``[0, fs / 2^(L+1)]`` (each level halves the
  Nyquist band), so the thesis rule is the smallest ``L`` with ``fs / 2^(L+1) <= f_threshold`` (LOD 5 at 25.5 Hz
  and 0.5 Hz). The threshold is found automatically from the spectrum (:func:`motion_threshold_hz`) unless given.
- static signals and the Δt series (``select_level_std``): the standard deviation of the approximation falls with
  the level while it removes noise; the level after which it stops falling (first minimum or levelling off) is
  used (LOD 11 for the Moto-X Δt).

Offline the approximation is the inverse DWT with all detail coefficients zeroed (``approximation``), boundary
handled by a PyWavelets signal-extension ``mode`` plus optional reflective padding. Online replay cannot look
ahead: :class:`CausalWaveletFilter` applies the equivalent undecimated (à trous) low-pass cascade of the level as
a causal FIR filter and states its delay in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pandas as pd
import pywt
from scipy import signal as sps

DEFAULT_WAVELET = "db8"
#: PyWavelets signal-extension mode used at the boundaries (mirror without repeating the edge sample)
DEFAULT_MODE = "symmetric"
#: spectrum threshold: the motion band ends where the smoothed PSD falls below this multiple of the noise floor
DEFAULT_SNR_FACTOR = 10.0
#: highest frequency taken for vehicle motion by the automatic threshold [Hz] (car dynamics: a few Hz)
MAX_MOTION_HZ = 5.0
#: the std-of-approximation curve "stops falling" when one more level lowers it by less than this fraction
DEFAULT_STD_TOL = 0.05


def cutoff_hz(level: int, fs_hz: float) -> float:
    """Nominal upper band edge [Hz] of the level-``level`` approximation: ``fs / 2^(level+1)``."""
    return float(fs_hz) / 2.0 ** (level + 1)


def max_level(n: int, wavelet: str = DEFAULT_WAVELET) -> int:
    """Deepest useful level for ``n`` samples (PyWavelets ``dwt_max_level``), at least 1."""
    return max(1, pywt.dwt_max_level(n, pywt.Wavelet(wavelet).dec_len))


def approximation(x, level: int, wavelet: str = DEFAULT_WAVELET, mode: str = DEFAULT_MODE,
                  pad: int = 0) -> np.ndarray:
    """Level-``level`` DWT approximation of ``x`` (details zeroed, inverse transform), same length as ``x``.

    Parameters
    ----------
    x : (n,) array, the signal
    level : level of decomposition (>= 0; 0 returns a copy)
    wavelet, mode : PyWavelets wavelet name and signal-extension mode at the boundaries
    pad : samples of reflective (``numpy.pad`` 'reflect') padding added at each end before the transform and
        removed afterwards; reduces end effects beyond what ``mode`` does for signals with a trend.
    """
    x = np.array(x, dtype=float)  # a writable copy: PyWavelets rejects read-only (pandas copy-on-write) buffers
    if x.ndim != 1:
        raise ValueError(f"approximation expects a 1-D signal, got shape {x.shape}")
    if level <= 0:
        return x.copy()
    pad = int(min(max(pad, 0), x.size - 1))
    xp = np.pad(x, pad, mode="reflect") if pad else x
    coeffs = pywt.wavedec(xp, wavelet, mode=mode, level=level)
    coeffs = [coeffs[0]] + [np.zeros_like(c) for c in coeffs[1:]]
    rec = pywt.waverec(coeffs, wavelet, mode=mode)[: xp.size]
    return rec[pad: pad + x.size] if pad else rec


def amplitude_spectrum(x, fs_hz: float, nperseg: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Welch power spectral density of the de-meaned signal: (frequencies [Hz], PSD [unit²/Hz])."""
    x = np.asarray(x, float)
    n = x.size
    nperseg = int(nperseg or min(n, max(256, 2 ** int(np.floor(np.log2(max(n // 8, 2)))))))
    f, p = sps.welch(x - x.mean(), fs=fs_hz, nperseg=min(nperseg, n), detrend="linear")
    return f, p


def motion_threshold_hz(x, fs_hz: float, snr_factor: float = DEFAULT_SNR_FACTOR,
                        max_motion_hz: float = MAX_MOTION_HZ, nperseg: int | None = None) -> float:
    """Frequency [Hz] separating motion (low frequencies) from the noise floor, found from the spectrum.

    The noise floor is the median PSD over the upper half of the band (fs/4 .. fs/2), where a vehicle's motion
    has no power. On the PSD smoothed over 5 bins, the threshold is the first frequency (from DC up) where it
    falls below ``snr_factor`` × floor (10 = 10 dB above the noise) and stays below for a full octave — the end of
    the motion band (thesis step 2, done by eye there: ≈ 0.5 Hz). Requiring an octave skips dips between motion
    components; starting from DC keeps narrow-band vibration peaks (engine, road) on the noise side. Only
    frequencies up to ``max_motion_hz`` (the vehicle-dynamics bandwidth) count as motion; when nothing below it
    stands out from the noise (e.g. a car's pitch rate under engine vibration), ``max_motion_hz`` itself is
    returned — the conservative choice that cuts no possible motion.
    """
    f, p = amplitude_spectrum(x, fs_hz, nperseg)
    floor = float(np.median(p[f >= fs_hz / 4.0]))
    ps = np.convolve(p, np.ones(5) / 5.0, mode="same")
    top = min(max_motion_hz, fs_hz / 4.0)
    above = (ps > snr_factor * floor) & (f > 0) & (f <= top)
    for i in np.flatnonzero(above[:-1] & ~above[1:]):
        octave = (f > f[i]) & (f <= 2.0 * f[i])
        if not above[octave].any():
            return float(f[i])
    return float(top)


@dataclass(frozen=True)
class LevelChoice:
    """A chosen level of decomposition and the evidence for it.

    Attributes
    ----------
    level : chosen level
    method : ``spectrum`` (kinematic), ``std`` (static / Δt) or ``fixed``
    fs_hz : sampling rate used
    cutoff_hz : nominal upper band edge of the approximation, ``fs / 2^(level+1)``
    threshold_hz : motion/noise threshold (spectrum method), NaN otherwise
    threshold_source : ``auto`` or ``given``
    std_by_level : std of the approximation for levels 1..len (std method), empty otherwise
    residual_power_above_threshold : fraction of the raw signal's power above the threshold left in the
        approximation (spectrum method), NaN otherwise
    """

    level: int
    method: str
    fs_hz: float
    cutoff_hz: float
    threshold_hz: float = float("nan")
    threshold_source: str = ""
    std_by_level: np.ndarray = field(default_factory=lambda: np.zeros(0))
    residual_power_above_threshold: float = float("nan")


def select_level_spectrum(x, fs_hz: float, threshold_hz: float | None = None, wavelet: str = DEFAULT_WAVELET,
                          mode: str = DEFAULT_MODE, rule: Literal["auto", "thesis", "keep_motion"] = "auto",
                          snr_factor: float = DEFAULT_SNR_FACTOR, max_lod: int | None = None,
                          max_motion_hz: float = MAX_MOTION_HZ) -> LevelChoice:
    """Level for a kinematic signal from its spectrum (thesis §6.2.3 steps 1-3).

    Parameters
    ----------
    x : (n,) raw signal
    fs_hz : sampling rate [Hz]
    threshold_hz : motion/noise threshold; None = :func:`motion_threshold_hz`
    rule : ``thesis`` — smallest level whose approximation band ``fs/2^(L+1)`` lies at or below the threshold
        ("nothing above the threshold"; right when the threshold marks where the noise begins, as the thesis's
        hand-picked 0.5 Hz did); ``keep_motion`` — deepest level whose band still reaches the threshold (one
        level less when the threshold falls between two dyadic edges; right when the threshold marks where the
        motion ends, as the automatic one does); ``auto`` — ``thesis`` for a given threshold, ``keep_motion``
        for the automatic one.
    max_lod : cap on the level (default: :func:`max_level`)
    snr_factor, max_motion_hz : parameters of :func:`motion_threshold_hz`
    """
    x = np.asarray(x, float)
    source = "given"
    if threshold_hz is None:
        threshold_hz = motion_threshold_hz(x, fs_hz, snr_factor, max_motion_hz)
        source = "auto"
    if rule == "auto":
        rule = "thesis" if source == "given" else "keep_motion"
    if threshold_hz <= 0:
        raise ValueError(f"threshold_hz must be > 0, got {threshold_hz!r}")
    top = int(max_lod or max_level(x.size, wavelet))
    # thesis rule: fs / 2^(L+1) <= f_thr  <=>  L >= log2(fs / f_thr) - 1
    lvl = int(np.ceil(np.log2(fs_hz / threshold_hz) - 1.0 - 1e-12))
    if rule == "keep_motion" and cutoff_hz(lvl, fs_hz) < threshold_hz * (1 - 1e-12):
        lvl -= 1
    elif rule not in ("thesis", "keep_motion"):
        raise ValueError(f"rule must be 'thesis' or 'keep_motion', got {rule!r}")
    lvl = int(np.clip(lvl, 1, top))
    a = approximation(x, lvl, wavelet, mode)
    f, p_raw = amplitude_spectrum(x, fs_hz)
    _, p_apx = amplitude_spectrum(a, fs_hz)
    hi = f > threshold_hz
    resid = float(p_apx[hi].sum() / max(p_raw[hi].sum(), 1e-300))
    return LevelChoice(lvl, "spectrum", float(fs_hz), cutoff_hz(lvl, fs_hz), float(threshold_hz), source,
                       residual_power_above_threshold=resid)


def select_level_std(x, fs_hz: float = 1.0, wavelet: str = DEFAULT_WAVELET, mode: str = DEFAULT_MODE,
                     tol: float = DEFAULT_STD_TOL, max_lod: int | None = None) -> LevelChoice:
    """Level for a static signal or the Δt series: where the approximation's std stops falling (thesis §6.2.3).

    The std of the level-L approximation is computed for L = 1..max; the chosen level is the first ``L`` after
    which one more level lowers the std by less than ``tol`` (relative) or raises it (the thesis's "first
    minimum before it increases again"); if it keeps falling, the deepest level.
    """
    x = np.asarray(x, float)
    top = int(max_lod or max_level(x.size, wavelet))
    std = np.array([np.std(approximation(x, lvl, wavelet, mode)) for lvl in range(1, top + 1)])
    lvl = top
    for i in range(std.size - 1):
        if std[i + 1] >= std[i] * (1.0 - tol):
            lvl = i + 1
            break
    return LevelChoice(lvl, "std", float(fs_hz), cutoff_hz(lvl, fs_hz), std_by_level=std)


@dataclass(frozen=True)
class DenoiseResult:
    """Denoised signal and the parameters that produced it."""

    signal: np.ndarray
    choice: LevelChoice
    wavelet: str
    mode: str
    pad: int


def denoise(x, fs_hz: float, kind: Literal["kinematic", "static"] = "kinematic", level: int | None = None,
            threshold_hz: float | None = None, wavelet: str = DEFAULT_WAVELET, mode: str = DEFAULT_MODE,
            pad: int | None = None, rule: Literal["auto", "thesis", "keep_motion"] = "auto") -> DenoiseResult:
    """Denoise one signal by its wavelet approximation at an automatically chosen (or given) level.

    Parameters
    ----------
    x : (n,) raw signal
    fs_hz : sampling rate [Hz]
    kind : ``kinematic`` (spectrum rule) or ``static`` (std rule; also for the Δt series)
    level : fixed level (skips the selection)
    threshold_hz : override of the automatic motion/noise threshold (kinematic)
    rule : level rule of :func:`select_level_spectrum`
    pad : reflective padding [samples] at each end; default = one filter support of the level,
        ``(2^L - 1)(filter length - 1)``, capped at n - 1
    """
    x = np.asarray(x, float)
    if level is not None:
        choice = LevelChoice(int(level), "fixed", float(fs_hz), cutoff_hz(int(level), fs_hz))
    elif kind == "kinematic":
        choice = select_level_spectrum(x, fs_hz, threshold_hz, wavelet, mode, rule)
    elif kind == "static":
        choice = select_level_std(x, fs_hz, wavelet, mode)
    else:
        raise ValueError(f"kind must be 'kinematic' or 'static', got {kind!r}")
    if pad is None:
        pad = (2 ** choice.level - 1) * (pywt.Wavelet(wavelet).dec_len - 1)
    pad = int(min(pad, x.size - 1))
    return DenoiseResult(approximation(x, choice.level, wavelet, mode, pad), choice, wavelet, mode, pad)


def denoise_frame(df: pd.DataFrame, columns, fs_hz: float | None = None, kind: str = "kinematic",
                  levels: dict[str, int] | None = None, threshold_hz: float | dict[str, float] | None = None,
                  wavelet: str = DEFAULT_WAVELET, mode: str = DEFAULT_MODE,
                  rule: Literal["auto", "thesis", "keep_motion"] = "auto",
                  ) -> tuple[pd.DataFrame, dict[str, LevelChoice]]:
    """Denoise the given columns of a schema'd DataFrame (e.g. IMU ``gyro_*``/``acc_*``), each with its own level.

    ``fs_hz`` defaults to 1 / median Δt of ``t_s``. Returns a copy of ``df`` with the columns replaced and the
    per-column :class:`LevelChoice` (the reported levels).
    """
    out = df.copy()
    if fs_hz is None:
        fs_hz = float(1.0 / np.median(np.diff(df["t_s"].to_numpy(float))))
    choices = {}
    for col in columns:
        thr = threshold_hz.get(col) if isinstance(threshold_hz, dict) else threshold_hz
        lvl = (levels or {}).get(col)
        res = denoise(df[col].to_numpy(float), fs_hz, kind, lvl, thr, wavelet, mode, rule=rule)
        out[col] = res.signal
        choices[col] = res.choice
    return out, choices


def _upsample(h: np.ndarray, factor: int) -> np.ndarray:
    """Insert ``factor - 1`` zeros between taps (à trous)."""
    out = np.zeros((h.size - 1) * factor + 1)
    out[::factor] = h
    return out


def equivalent_lowpass(level: int, wavelet: str = DEFAULT_WAVELET,
                       phase: Literal["minimum", "linear"] = "minimum") -> np.ndarray:
    """Causal FIR taps (unit DC gain) of the undecimated level-``level`` approximation.

    ``minimum``: the à-trous cascade h ⊛ h↑2 ⊛ … ⊛ h↑2^(L-1) of the (extremal-phase, so low-delay) Daubechies
    scaling filter; ``linear``: that cascade convolved with its time reverse (analysis + synthesis, the
    zero-phase response of the offline stationary-wavelet approximation) — symmetric, delay (len - 1) / 2.
    """
    h = np.array(pywt.Wavelet(wavelet).rec_lo, float)
    g = np.array([1.0])
    for j in range(level):
        g = np.convolve(g, _upsample(h, 2 ** j))
    if phase == "linear":
        g = np.convolve(g, g[::-1])
    elif phase != "minimum":
        raise ValueError(f"phase must be 'minimum' or 'linear', got {phase!r}")
    return g / g.sum()


class CausalWaveletFilter:
    """Streaming (causal) wavelet low-pass for online replay.

    Output ``y[k]`` depends on ``x[0..k]`` only. For slowly varying signals it equals the input delayed by
    :attr:`delay_s` (exactly so for a ramp: the delay is the first moment of the unit-DC-gain taps,
    Σ j g_j); the first ``len(taps)`` outputs are a warm-up started from ``x[0]``.

    Parameters
    ----------
    level : level of decomposition (e.g. from :func:`select_level_spectrum` on a calibration drive)
    fs_hz : sampling rate [Hz]
    n_channels : number of columns processed together
    phase : see :func:`equivalent_lowpass`
    """

    def __init__(self, level: int, fs_hz: float, n_channels: int = 1, wavelet: str = DEFAULT_WAVELET,
                 phase: Literal["minimum", "linear"] = "minimum"):
        self.level = int(level)
        self.fs_hz = float(fs_hz)
        self.wavelet = wavelet
        self.phase = phase
        self.taps = equivalent_lowpass(self.level, wavelet, phase)
        self.n_channels = int(n_channels)
        self._zi = None

    @property
    def delay_samples(self) -> float:
        """Low-frequency group delay [samples] = Σ j g_j (taps normalised to unit sum)."""
        return float(np.sum(np.arange(self.taps.size) * self.taps))

    @property
    def delay_s(self) -> float:
        """Low-frequency group delay [s]; subtract it from the output time stamps to re-align."""
        return self.delay_samples / self.fs_hz

    def reset(self) -> None:
        self._zi = None

    def process(self, x) -> np.ndarray:
        """Filter the next chunk, shape (m,) or (m, n_channels); keeps the state between calls."""
        x = np.asarray(x, float)
        one_d = x.ndim == 1
        xx = x[:, None] if one_d else x
        if xx.shape[1] != self.n_channels:
            raise ValueError(f"expected {self.n_channels} channel(s), got shape {x.shape}")
        if xx.shape[0] == 0:
            return x.copy()
        if self._zi is None:
            zi1 = sps.lfilter_zi(self.taps, [1.0])
            self._zi = zi1[:, None] * xx[0][None, :]
        y, self._zi = sps.lfilter(self.taps, [1.0], xx, axis=0, zi=self._zi)
        return y[:, 0] if one_d else y
