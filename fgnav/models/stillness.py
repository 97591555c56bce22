"""IMU stillness detector (for ZUPT inside GNSS outages and for the turn-on bias at standstill).

A sample is *still* when, over the trailing window of ``zupt_window_s`` ending at it (causal),
- every gyro axis has standard deviation < ``zupt_gyro_std_radps`` and the mean rate norm is below the same value
  (a steady turn has a small spread but a large mean);
- the mean specific-force norm is within ``zupt_acc_std_mps2`` of normal gravity (rules out a steady
  acceleration of more than ≈ √(2 g · threshold)), and no accelerometer axis spreads more than
  ``zupt_acc_vibration_max_mps2`` (engine vibration at idle is allowed: on the HGuide drive it is 0.17-0.32 m/s²,
  as large as while driving, so the spread alone does not separate standstill from motion);
- the window means differ from those of the window before by less than ``zupt_gyro_change_radps`` and
  ``zupt_acc_change_mps2`` (any manoeuvre changes them; HGuide standstill: 99 % below 0.0009 rad/s and
  0.012 m/s², driving: 99 % above 0.0022 rad/s and 0.043 m/s²).
Steady straight driving without vibration (a simulator) passes these tests: backends gate IMU ZUPTs with their
own speed (``zupt_imu_max_speed_mps``).
"""

from __future__ import annotations

import numpy as np

from .. import schema as S
from ..config.sensors import ConstraintConfig
from ..frames import normal_gravity


def _trailing_mean_std(x: np.ndarray, n: int):
    """Trailing-window mean and std of each column of x (m, k) over n samples (shorter at the start)."""
    c1 = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    c2 = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x * x]), axis=0)
    idx = np.arange(1, x.shape[0] + 1)
    lo = np.maximum(idx - n, 0)
    cnt = (idx - lo)[:, None].astype(float)
    mean = (c1[idx] - c1[lo]) / cnt
    var = np.maximum((c2[idx] - c2[lo]) / cnt - mean**2, 0.0)
    return mean, np.sqrt(var)


def detect_stillness(imu, cons: ConstraintConfig, lat_rad: float = 0.0, h_m: float = 0.0) -> np.ndarray:
    """Boolean stillness flag per IMU row, shape (n,), using the causal window rule in the module docstring.

    Parameters
    ----------
    imu : IMU DataFrame (:data:`fgnav.schema.IMU_REQUIRED`)
    cons : thresholds (``zupt_window_s``, ``zupt_gyro_std_radps``, ``zupt_acc_std_mps2``)
    lat_rad, h_m : approximate position for normal gravity
    """
    t = imu[S.T].to_numpy(float)
    w = imu[S.GYRO].to_numpy(float)
    f = imu[S.ACC].to_numpy(float)
    if t.size < 2:
        return np.zeros(t.size, bool)
    dt = float(np.median(np.diff(t)))
    n = max(int(round(cons.zupt_window_s / dt)), 2)
    # a constant shift before the cumulative sums avoids cancellation in var = E[x²] − E[x]²
    w0 = np.median(w[: min(n, w.shape[0])], axis=0)
    f0 = np.median(f[: min(n, f.shape[0])], axis=0)
    w_mean, w_std = _trailing_mean_std(w - w0, n)
    f_mean, f_std = _trailing_mean_std(f - f0, n)
    w_mean += w0
    f_mean += f0
    idx = np.arange(t.size)
    before = np.maximum(idx - n, 0)
    g = float(normal_gravity(lat_rad, h_m))
    still = ((w_std.max(axis=1) < cons.zupt_gyro_std_radps)
             & (np.linalg.norm(w_mean, axis=1) < cons.zupt_gyro_std_radps)
             & (f_std.max(axis=1) < cons.zupt_acc_vibration_max_mps2)
             & (np.abs(np.linalg.norm(f_mean, axis=1) - g) < cons.zupt_acc_std_mps2)
             & (np.abs(w_mean - w_mean[before]).max(axis=1) < cons.zupt_gyro_change_radps)
             & (np.abs(f_mean - f_mean[before]).max(axis=1) < cons.zupt_acc_change_mps2))
    still &= (t - t[np.maximum(idx - n + 1, 0)]) >= 0.5 * cons.zupt_window_s  # a full-enough window
    return still


def still_runs(t_s: np.ndarray, still: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs of ``still`` as (first_row, last_row_inclusive)."""
    if still.size == 0:
        return []
    d = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))
