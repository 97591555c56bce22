"""Adaptive IMU process-noise scale from the GNSS innovation sequence (one rule for every backend).

A stated or grade-preset IMU noise is often too small for the data at hand (vibration, timing jitter, dropped
samples, an IMU worse than its class): the estimator then trusts its own propagation over the fixes, its
innovations grow and stay correlated, the gate rejects the fixes that would correct it, and it drifts. The
classic remedy is innovation-based adaptive estimation (Mehra 1970; Mohamed & Schwarz 1999, "Adaptive Kalman
filtering for INS/GPS", J. Geodesy 73): match the process noise to the observed innovation covariance. Here the
continuous-time IMU noise (white noise and bias random walk densities) is multiplied by one scale ``s ≥ 1``:

- GNSS innovations (position and velocity, before the gate) are collected in a window of the last ``block``
  position epochs, tested at every fix;
- a window whose innovations are both too large and correlated in time is evidence that the propagation, not the
  fixes, is wrong: the robust size ρ = median(NIS / median χ²(dim)) (1 when consistent; the median ignores up to
  half the window of outliers) exceeds :data:`RHO_HIGH`, and the pooled lag-1 autocorrelation of the normalised
  innovations exceeds :data:`LAG1_MIN` (white innovations, i.e. fix sigmas too small, leave it near 0 ± 1/√n),
  and the fixes' displacement between consecutive fixes disagrees with the INS-propagated displacement over the
  same interval (δᵀ (R_k + R_{k−1})⁻¹ δ per degree of freedom, 1 when consistent, averaged over the window without
  its largest :data:`TRIM_FRACTION` — the jumps onto and off a plateau — above :data:`RHO_INTERVAL`; a multipath
  plateau moves the fixes with the car, leaving δ at the fix noise: the fixes are wrong then, not the IMU);
  then ``s ← s · min(ρ, GROWTH_MAX)`` — under S ≈ H P Hᵀ with P ∝ s, the NIS scales as 1/s;
- a window with ρ < :data:`RHO_LOW` lets ``s`` relax towards 1 (``s ← max(1, s · max(ρ, 1/GROWTH_MAX))``): the
  stated noise is the floor, never undercut.

False alarms (``tests/test_noise_scale.py``): on a pure fix plateau with exactly stated fix sigmas the three tests
pass together in about 2 % of 10-s windows (12 % of 60-s plateaus see at least one); receivers' sigmas are
usually pessimistic, which lowers it (on the HGuide, Boulder and Nagoya-phone drives the scale stays 1; on
nagoya-ln200 it reaches 7.5 for a while and relaxes back to 1).
``s > 1`` also enables the aiding policy's drift re-admission (:meth:`fgnav.aiding.policy.AidingPolicy._run_drifts`).

The EKF multiplies the IMU part of its Q by ``s`` (:class:`fgnav.backends.ekf.filter._Filter`), the factor graph its
preintegration covariances; both record the history in the run's metadata.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

#: robust NIS ratio above which a window says "the state is over-confident"
RHO_HIGH = 2.0
#: robust NIS ratio below which a window says "the state is over-pessimistic" (between the two: keep the scale)
RHO_LOW = 0.5
#: lag-1 autocorrelation of the normalised innovations above which they are "correlated in time" (≈ 3/√n for a
#: window of 10 three-axis fixes: white innovations exceed it with probability ~0.1 %)
LAG1_MIN = 0.3
#: trimmed-mean interval-test ratio above which the fixes' displacement between consecutive fixes disagrees with
#: the INS-propagated one beyond the fix noise (1 when consistent): the propagation, not a fix bias, is wrong
RHO_INTERVAL = 1.5
#: fraction of a window's largest interval-test values left out of its mean (jumps onto and off a plateau)
TRIM_FRACTION = 0.2
#: longest interval between two fixes for the interval test [s]
MAX_INTERVAL_S = 2.0
#: largest factor of one change of the scale
GROWTH_MAX = 10.0
#: largest scale (noise densities × 1000: a phone IMU declared industrial-grade is 860× off in ARW)
SCALE_MAX = 1e6


class ImuNoiseScale:
    """The adaptive IMU noise scale ``s`` (module docstring). ``block``: GNSS position epochs per window (0: off).

    The window slides by one position epoch: the test runs at every fix once the window is full, and the window
    starts afresh after a change of the scale (its evidence is used once)."""

    def __init__(self, block: int):
        self.block = int(block)
        self.scale = 1.0
        self.history: list[tuple[float, float]] = []     # (t_s, s) after every change
        from .policy import chi2_quantile  # noqa: PLC0415 (policy owns the scale: imported here, not at the top)

        self._median_chi2 = {d: chi2_quantile(0.5, d) for d in range(1, 7)}
        self.restart()

    @property
    def enabled(self) -> bool:
        return self.block > 0

    def observe(self, t_s: float, kind: str, z: np.ndarray, nis: float, dim: int,
                interval_nis: float | None = None) -> bool:
        """One GNSS innovation at ``t_s`` (``kind`` gnss_pos / gnss_vel; ``z`` (dim,) innovation divided by its
        predicted sigma per axis, ``nis`` = νᵀ S⁻¹ ν; ``interval_nis``: a position fix's interval test
        (:func:`interval_nis`) or None); returns True when the scale changed."""
        if not self.enabled or not math.isfinite(nis) or not np.isfinite(z).all():
            return False
        self._pending_nis.append(nis / self._median_chi2[dim])
        if kind != "gnss_pos":
            return False
        ok = interval_nis is not None and np.isfinite(interval_nis)
        # one window entry per position epoch: its NIS ratios (velocity ones since the last fix included), the
        # normalised position innovation and the interval-test ratio per degree of freedom
        self._window.append((self._pending_nis, np.asarray(z, float), interval_nis / dim if ok else None))
        self._pending_nis = []
        if len(self._window) < self.block:
            return False
        if self._test(t_s):
            self.restart()
            return True
        self._window.pop(0)
        return False

    def _test(self, t_s: float) -> bool:
        """The window's three tests (module docstring) and the scale update; True when the scale changed."""
        rho = _median([x for e in self._window for x in e[0]])
        old = self.scale
        if rho > RHO_HIGH and self._lag1() > LAG1_MIN and self._rho_interval() > RHO_INTERVAL:
            self.scale = min(SCALE_MAX, self.scale * min(rho, GROWTH_MAX))
        elif rho < RHO_LOW and self.scale > 1.0:
            self.scale = max(1.0, self.scale * max(rho, 1.0 / GROWTH_MAX))
        if self.scale != old:
            self.history.append((float(t_s), self.scale))
            return True
        return False

    def _lag1(self) -> float:
        """Pooled lag-1 autocorrelation of the window's normalised position innovations (module docstring)."""
        Z = np.vstack([e[1] for e in self._window])
        den = float(np.sum(Z**2))
        return float(np.sum(Z[1:] * Z[:-1]) / den) if den > 0 else 0.0

    def _rho_interval(self) -> float:
        """Trimmed mean of the window's interval-test ratios (0 with fewer than half a window of them)."""
        d = [e[2] for e in self._window if e[2] is not None]
        return _trimmed_mean(d, TRIM_FRACTION) if len(d) >= self.block // 2 else 0.0

    def restart(self) -> None:
        """Forget the current window (after a change of the scale: its evidence is used once). A re-initialisation
        keeps both the window and the scale: a divergence is itself evidence of an IMU worse than stated."""
        self._window: list[tuple[list[float], np.ndarray, float | None]] = []
        self._pending_nis: list[float] = []

    def summary(self) -> dict:
        """``{"final", "max", "changes", "block"}`` for the run's metadata."""
        return {"final": self.scale, "max": max([1.0] + [s for _, s in self.history]),
                "changes": len(self.history), "block": self.block}


def _median(x: list[float]) -> float:
    """Median of the finite values ``x`` (as ``np.median``: the mean of the two middle values of an even count)."""
    v = sorted(x)
    m = len(v) // 2
    return float(v[m]) if len(v) % 2 else float((v[m - 1] + v[m]) / 2.0)


def _trimmed_mean(x: list[float], trim: float) -> float:
    """Mean of ``x`` without its largest ``trim`` fraction (at least one value kept)."""
    v = np.sort(np.asarray(x, float))
    return float(np.mean(v[:max(1, int(np.ceil(len(v) * (1.0 - trim))))]))


def interval_nis(prev: tuple | None, t_s: float, nu: np.ndarray, R: np.ndarray) -> float | None:
    """The interval test's NIS δᵀ (R_k + R_{k−1})⁻¹ δ, δ = ν_k − r⁺_{k−1} = (z_k − z_{k−1}) − (ĥ⁻_k − ĥ⁺_{k−1}):
    the fixes' displacement since the previous fix minus the one the INS propagated (both at the antenna).

    ``prev``: (t [s], post-fit residual r⁺ (m,), R (m, m)) of the previous position fix, or None; ``nu`` (m,) and
    ``R`` (m, m): this fix's innovation and covariance. None without a previous fix within MAX_INTERVAL_S."""
    if prev is None or not 0.0 < t_s - prev[0] <= MAX_INTERVAL_S or prev[1].shape != nu.shape:
        return None
    d = nu - prev[1]
    try:
        return float(d @ np.linalg.solve(R + prev[2], d))
    except np.linalg.LinAlgError:
        return None


def scaled_process_noise(noise, scale: float):
    """``noise`` (:class:`fgnav.ins.noise.ImuNoiseSI`) with its process-noise densities × ``scale``: white-noise
    densities and the steady-state bias / scale-factor sigmas × √scale (their random-walk densities 2σ²/τ × scale);
    the turn-on sigmas (initial uncertainty) unchanged."""
    if scale == 1.0:
        return noise
    r = float(np.sqrt(scale))
    return replace(noise, gyro_wn_radps_rthz=noise.gyro_wn_radps_rthz * r, acc_wn_mps2_rthz=noise.acc_wn_mps2_rthz * r,
                   gyro_bias_sigma_radps=noise.gyro_bias_sigma_radps * r,
                   acc_bias_sigma_mps2=noise.acc_bias_sigma_mps2 * r,
                   gyro_sf_sigma=noise.gyro_sf_sigma * r, acc_sf_sigma=noise.acc_sf_sigma * r)
