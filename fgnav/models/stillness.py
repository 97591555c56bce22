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


#: rows evaluated at a time (bounds the temporaries: a few (BLOCK_ROWS, 3) arrays, no whole-record ones)
BLOCK_ROWS = 1 << 14


def row_max(x: np.ndarray) -> np.ndarray:
    """(m,) maximum of each row of ``x`` (m, k): ``x.max(axis=1)`` column by column (a reduction over a short last
    axis costs ~20× more)."""
    out = x[:, 0].copy()
    for j in range(1, x.shape[1]):
        np.maximum(out, x[:, j], out=out)
    return out


def row_norm(x: np.ndarray) -> np.ndarray:
    """(m,) Euclidean norm of each row of ``x`` (m, k): ``np.linalg.norm(x, axis=1)``, its squares summed in the same
    order (left to right), column by column."""
    s = x[:, 0] * x[:, 0]
    for j in range(1, x.shape[1]):
        s += x[:, j] * x[:, j]
    return np.sqrt(s)


def _window_mean_std(c1: np.ndarray, c2: np.ndarray | None, s: int, rows: np.ndarray,
                     n: int) -> tuple[np.ndarray, np.ndarray | None]:
    """Trailing-window mean and std over ``n`` samples (fewer at the start) ending at each of ``rows``, shapes
    (len(rows), k), from the cumulative sums ``c1`` of x and ``c2`` of x² (leading zero row: ``c[i]`` is the sum
    of rows ``< i``), of which the arrays hold rows ``s, s + 1, ...`` (k columns); ``c2`` None: the mean only
    (std None). Consecutive ``rows`` whose windows are all full are read as slices (the same values as the
    gathered rows, without the gather)."""
    if rows.size and rows[0] >= n and rows[-1] - rows[0] == rows.size - 1:
        i0, i1 = int(rows[0]) + 1 - s, int(rows[-1]) + 2 - s
        sel_hi, sel_lo = slice(i0, i1), slice(i0 - n, i1 - n)
        cnt = float(n)
    else:
        idx = rows + 1
        lo = np.maximum(idx - n, 0)
        cnt = (idx - lo)[:, None].astype(float)
        sel_hi, sel_lo = idx - s, lo - s
    mean = (c1[sel_hi] - c1[sel_lo]) / cnt
    if c2 is None:
        return mean, None
    var = np.maximum((c2[sel_hi] - c2[sel_lo]) / cnt - mean**2, 0.0)
    return mean, np.sqrt(var)


def _sensor_flags(x_cols: list[np.ndarray], n: int, std_max: float, mean_ok, change_max: float) -> np.ndarray:
    """(m,) bool: the window std of every axis below ``std_max``, ``mean_ok(window mean (b, 3))`` true, and the window
    mean changed from the window before by less than ``change_max`` on every axis (module docstring); ``x_cols``:
    the k column arrays (m,) of one sensor.

    Block by block: the cumulative sums of the block continue from the last row of those before (the same
    sequential sums as one ``np.cumsum`` over the record), and only the last 2n rows of them are kept for the next
    block's windows (a window and the window before it)."""
    m, k = x_cols[0].size, len(x_cols)
    # a constant shift before the cumulative sums avoids cancellation in var = E[x²] − E[x]²
    x0 = np.median(np.column_stack([c[: min(n, m)] for c in x_cols]), axis=0)
    ok = np.empty(m, bool)
    h1, h2, s = np.zeros((1, k)), np.zeros((1, k)), 0     # cumulative sums of rows [s, a]
    for a in range(0, m, BLOCK_ROWS):
        b = min(a + BLOCK_ROWS, m)
        d = np.column_stack([c[a:b] for c in x_cols]) - x0
        c1 = np.vstack([h1, np.cumsum(np.vstack([h1[-1:], d]), axis=0)[1:]])
        c2 = np.vstack([h2, np.cumsum(np.vstack([h2[-1:], d * d]), axis=0)[1:]])
        rows = np.arange(a, b)
        mean, std = _window_mean_std(c1, c2, s, rows, n)
        mean_before = _window_mean_std(c1, None, s, np.maximum(rows - n, 0), n)[0]
        mean += x0
        mean_before += x0
        ok[a:b] = ((row_max(std) < std_max) & mean_ok(mean)
                   & (row_max(np.abs(mean - mean_before)) < change_max))
        s_next = max(b - 2 * n, 0)
        h1, h2, s = c1[s_next - s:].copy(), c2[s_next - s:].copy(), s_next
    return ok


def _full_windows(t: np.ndarray, n: int, min_span_s: float) -> np.ndarray:
    """(m,) bool: the window of ``n`` samples ending at each row spans at least ``min_span_s`` [s]."""
    full = np.empty(t.size, bool)
    for a in range(0, t.size, BLOCK_ROWS):
        idx = np.arange(a, min(a + BLOCK_ROWS, t.size))
        full[idx] = (t[idx] - t[np.maximum(idx - n + 1, 0)]) >= min_span_s
    return full


def detect_stillness(imu, cons: ConstraintConfig, lat_rad: float = 0.0, h_m: float = 0.0) -> np.ndarray:
    """Boolean stillness flag per IMU row, shape (n,), using the causal window rule in the module docstring.

    Evaluated in blocks of :data:`BLOCK_ROWS` rows from the frame's columns: the only whole-record arrays are the
    flags.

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
                          lambda mean: row_norm(mean) < cons.zupt_gyro_std_radps,
                          cons.zupt_gyro_change_radps)
    still &= _sensor_flags(acc_cols, n, cons.zupt_acc_vibration_max_mps2,
                           lambda mean: np.abs(row_norm(mean) - g) < cons.zupt_acc_std_mps2,
                           cons.zupt_acc_change_mps2)
    still &= _full_windows(t, n, 0.5 * cons.zupt_window_s)  # a full-enough window
    return still


def still_runs(t_s: np.ndarray, still: np.ndarray) -> list[tuple[int, int]]:
    """Contiguous runs of ``still`` as (first_row, last_row_inclusive)."""
    if still.size == 0:
        return []
    d = np.diff(np.concatenate([[0], still.astype(np.int8), [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist()))
