"""``ekf.output = "imu"``: the state after every IMU sub-step, converted to solution rows as the drive goes.

The propagation kernel writes (t, r, v, q, P blocks) of each sub-step to row ``rows[k]`` of the store arrays it is
given (:func:`fgnav.backends.ekf.kernel._store_row`). Instead of store arrays as long as the IMU record (≈ 200 B a
row, plus the solution frame beside them at the end), :class:`ImuOutput` keeps a window of :data:`WINDOW_ROWS` IMU
rows: the segment's rows are passed relative to the window, and when a segment reaches past its end, the rows
before the segment (final: no later segment writes them again) are converted (:func:`~.output.traj_into`) into the
solution columns, and the window moves on. The solution columns are allocated once, as long as the IMU record;
only the rows written (finite time) become solution rows, in IMU-row order.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd

from ... import heap
from ...ins.error_model import Err
from .output import _TRAJ_COLUMNS, traj_into

#: IMU rows of the store window (≈ 200 B each: 8192 rows ≈ 1.6 MB; a segment longer than it grows it)
WINDOW_ROWS = 1 << 13


def _store(n: int) -> tuple[np.ndarray, ...]:
    """Store arrays of ``n`` rows, all NaN: t (n,), r (n, 3), v (n, 3), q (n, 4), P blocks (n, 3, 3, 3) float32."""
    return (np.full(n, np.nan), np.full((n, 3), np.nan), np.full((n, 3), np.nan), np.full((n, 4), np.nan),
            np.full((n, 3, 3, 3), np.nan, np.float32))


class ImuOutput:
    """The IMU-rate solution of one run (module docstring).

    ``n_imu``: rows of the IMU record; ``window``: rows of the store window (default :data:`WINDOW_ROWS`, read at
    each construction).
    Attributes: ``store`` (the window's arrays, as the kernel takes them), ``base`` (the IMU row of the window's
    first row), ``cols`` (the solution columns, (n_imu,) each), ``m`` (solution rows so far), ``flushed`` (IMU rows
    below it are converted), ``imu_row`` ((n_imu,) int: the IMU row of each solution row).
    """

    def __init__(self, n_imu: int, window: int | None = None):
        self.window = max(min(int(WINDOW_ROWS if window is None else window), int(n_imu)), 1)
        self.store = _store(self.window)
        self.base = 0
        self.cols = {c: np.empty(n_imu) for c in _TRAJ_COLUMNS}
        self.imu_row = np.empty(n_imu, np.int64)
        self.m = 0
        self.flushed = 0

    def local(self, seg):
        """``seg`` with its rows relative to the window, moving the window first if the segment reaches past it
        (the rows before the segment are final then) and growing it if the segment is longer than the window."""
        if not seg.n:
            return seg
        first, last = int(seg.rows[0]), int(seg.rows[-1])
        if last >= self.base + self.window:
            self._flush(first)
            if last - self.base >= self.window:
                self._grow(last - self.base + 1)
        return replace(seg, rows=seg.rows - self.base)

    def set_row(self, row: int, r: np.ndarray, v: np.ndarray, q: np.ndarray, P: np.ndarray) -> None:
        """Overwrite the state of IMU row ``row`` (in the window): r, v (3,), q (4,), and the pos/vel/att blocks of
        the covariance ``P`` (n, n) (its first 9 rows and columns: ``Err.POS``, ``Err.VEL``, ``Err.ATT``)."""
        j = row - self.base
        self.store[1][j], self.store[2][j], self.store[3][j] = r, v, q
        for b, sl in enumerate((Err.POS, Err.VEL, Err.ATT)):
            self.store[4][j, b] = P[sl, sl]

    def rows(self, a: int, b: int) -> pd.DataFrame:
        """Solution rows of the final IMU rows ``[a, b)`` (a new frame; rows never written are skipped)."""
        p0, p1 = np.searchsorted(self.imu_row[:self.m], [a, min(b, self.flushed)])
        parts = {c: [x[p0:p1]] for c, x in self.cols.items()}
        lo = max(a, self.base)
        if b > lo:
            ok = np.flatnonzero(np.isfinite(self.store[0][lo - self.base:b - self.base])) + (lo - self.base)
            tail = {c: np.empty(ok.size) for c in _TRAJ_COLUMNS}
            traj_into(tail, 0, *self.store, rows=ok)
            for c in parts:
                parts[c].append(tail[c])
        return pd.DataFrame({c: np.concatenate(x) for c, x in parts.items()}, copy=False)

    def finish(self) -> pd.DataFrame:
        """Convert the rest of the window; the whole solution frame (views of the columns, no copy)."""
        self._flush(self.base + self.window)
        return pd.DataFrame({c: x[:self.m] for c, x in self.cols.items()}, copy=False)

    def _flush(self, upto: int) -> None:
        """Convert the written rows below IMU row ``upto`` and move the window to start there."""
        k = min(max(upto - self.base, 0), self.window)
        ok = np.flatnonzero(np.isfinite(self.store[0][:k]))
        self.m += traj_into(self.cols, self.m, *self.store, rows=ok)
        self.imu_row[self.m - ok.size:self.m] = ok + self.base
        for x in self.store:
            x[:self.window - k] = x[k:]
            x[self.window - k:] = np.nan
        self.base += k
        self.flushed = self.base
        heap.release()                               # the conversion's temporaries

    def _grow(self, rows: int) -> None:
        """A window of at least ``rows`` rows (a segment longer than the window), keeping the rows in it."""
        new = _store(max(rows, 2 * self.window))
        for old, x in zip(self.store, new):
            x[:self.window] = old
        self.store, self.window = new, new[0].size


__all__ = ["ImuOutput", "WINDOW_ROWS"]
