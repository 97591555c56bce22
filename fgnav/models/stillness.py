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


#: rows evaluated at a time (bounds the temporaries: a few (BLOCK_ROWS, 3) arrays, not whole-record ones)
BLOCK_ROWS = 1 << 15


def _shifted_cumsums(x_cols: list[np.ndarray], x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative sums of ``x - x0`` and ``(x - x0)²`` with a leading zero row, each (m + 1, k), from the k column
    arrays ``x_cols`` (m,) and the shift ``x0`` (k,). Summed block by block, each block continuing from the last
    row of the one before: the same sequential sums as one ``np.cumsum`` over the whole record."""
    m, k = x_cols[0].size, len(x_cols)
    c1, c2 = np.empty((m + 1, k)), np.empty((m + 1, k))
    c1[0] = c2[0] = 0.0
    for a in range(0, m, BLOCK_ROWS):
        b = min(a + BLOCK_ROWS, m)
        d = np.column_stack([c[a:b] for c in x_cols]) - x0
        c1[a + 1:b + 1] = np.cumsum(np.vstack([c1[a:a + 1], d]), axis=0)[1:]
        c2[a + 1:b + 1] = np.cumsum(np.vstack([c2[a:a + 1], d * d]), axis=0)[1:]
    return c1, c2


def _window_mean_std(c1: np.ndarray, c2: np.ndarray, rows: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Trailing-window mean and std over ``n`` samples (fewer at the start) ending at each of ``rows``, from the
    cumulative sums of :func:`_shifted_cumsums`; shapes (len(rows), k)."""
    idx = rows + 1
    lo = np.maximum(idx - n, 0)
    cnt = (idx - lo)[:, None].astype(float)
    mean = (c1[idx] - c1[lo]) / cnt
    var = np.maximum((c2[idx] - c2[lo]) / cnt - mean**2, 0.0)
    return mean, np.sqrt(var)


def _sensor_flags(x_cols: list[np.ndarray], n: int, std_max: float, mean_ok, change_max: float) -> np.ndarray:
    """(m,) bool: the window std of every axis below ``std_max``, ``mean_ok(window mean (b, 3))`` true, and the window
    mean changed from the window before by less than ``change_max`` on every axis (module docstring)."""
    m = x_cols[0].size
    # a constant shift before the cumulative sums avoids cancellation in var = E[x²] − E[x]²
    x0 = np.median(np.column_stack([c[: min(n, m)] for c in x_cols]), axis=0)
    c1, c2 = _shifted_cumsums(x_cols, x0)
    ok = np.empty(m, bool)
    for a in range(0, m, BLOCK_ROWS):
        rows = np.arange(a, min(a + BLOCK_ROWS, m))
        mean, std = _window_mean_std(c1, c2, rows, n)
        mean_before = _window_mean_std(c1, c2, np.maximum(rows - n, 0), n)[0]
        mean += x0
        mean_before += x0
        ok[rows] = ((std.max(axis=1) < std_max) & mean_ok(mean)
                    & (np.abs(mean - mean_before).max(axis=1) < change_max))
    return ok


def detect_stillness(imu, cons: ConstraintConfig, lat_rad: float = 0.0, h_m: float = 0.0) -> np.ndarray:
    """Boolean stillness flag per IMU row, shape (n,), using the causal window rule in the module docstring.

    Evaluated in blocks of :data:`BLOCK_ROWS` rows from the frame's columns: besides the flags, the only
    whole-record arrays are the two (n + 1, 3) cumulative sums of one sensor at a time.

    Parameters
    ----------
    imu : IMU DataFrame (:data:`fgnav.schema.IMU_REQUIRED`)
    cons : thresholds (``zupt_window_s``, ``zupt_gyro_std_radps``, ``zupt_acc_std_mps2``)
    lat_rad, h_m : approximate position for normal gravity
    """
    t = imu[S.T].to_numpy(float)
    if t.size < 2:
        return np.zeros(t.size, bool)
    dt = float(np.median(np.diff(t)))
    n = max(int(round(cons.zupt_window_s / dt)), 2)
    g = float(normal_gravity(lat_rad, h_m))
    gyro_cols = [imu[c].to_numpy(float) for c in S.GYRO]
    acc_cols = [imu[c].to_numpy(float) for c in S.ACC]
    still = _sensor_flags(gyro_cols, n, cons.zupt_gyro_std_radps,
                          lambda mean: np.linalg.norm(mean, axis=1) < cons.zupt_gyro_std_radps,
                          cons.zupt_gyro_change_radps)
    still &= _sensor_flags(acc_cols, n, cons.zupt_acc_vibration_max_mps2,
                           lambda mean: np.abs(np.linalg.norm(mean, axis=1) - g) < cons.zupt_acc_std_mps2,
                           cons.zupt_acc_change_mps2)
    idx = np.arange(t.size)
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
