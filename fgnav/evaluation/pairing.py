"""Checks of a solution/reference pair before ``fgnav evaluate`` scores it (silent garbage otherwise).

- only part of the solution overlaps the reference in time (an offset clock): a warning naming the overlap;
- a heading column that looks like radians (every value within ±2π while the other file's reach beyond 10°): an
  error naming the file and column;
- heights of one file about 3.28× the other's (feet given as metres, or the reverse): an error naming the file.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from .. import schema as S

#: warn when the reference covers less than this fraction of the solution's time span
OVERLAP_WARN_FRACTION = 0.9
#: metres per international foot
M_PER_FT = 0.3048
#: heights need this median magnitude before a ratio means anything [m]
HEIGHT_RATIO_MIN_M = 10.0
#: a height ratio within this relative band of 1/0.3048 is taken for feet
FEET_RATIO_TOLERANCE = 0.08
#: a heading spanning more than this is certainly in degrees [deg]
HEADING_DEG_EVIDENCE = 10.0


def check_overlap(t_sol_s: np.ndarray, t_ref_s: np.ndarray, solution_source: str) -> None:
    """Warn when the reference covers under :data:`OVERLAP_WARN_FRACTION` of the solution's span."""
    lo, hi = max(t_sol_s[0], t_ref_s[0]), min(t_sol_s[-1], t_ref_s[-1])
    span = t_sol_s[-1] - t_sol_s[0]
    if span > 0 and (hi - lo) < OVERLAP_WARN_FRACTION * span:
        warnings.warn(f"file {solution_source}: only {100 * (hi - lo) / span:.0f} % of the solution "
                      f"({t_sol_s[0]:.3f} .. {t_sol_s[-1]:.3f} s) overlaps the reference ({t_ref_s[0]:.3f} .. "
                      f"{t_ref_s[-1]:.3f} s): scored over {lo:.3f} .. {hi:.3f} s only (an offset clock?)",
                      S.InputWarning, stacklevel=3)


def _heading_looks_radian(x: np.ndarray) -> bool:
    x = x[np.isfinite(x)]
    return x.size > 0 and float(np.abs(x).max()) <= 2 * np.pi + 1e-6


def check_heading_units(sol: pd.DataFrame, ref: pd.DataFrame, solution_source: str, reference_source: str) -> None:
    """InputError for a heading column in radians (judged against the other file's heading)."""
    col = S.ATT[2]
    if col not in sol.columns or col not in ref.columns:
        return
    hs, hr = sol[col].to_numpy(float), ref[col].to_numpy(float)
    for h, other, src in ((hs, hr, solution_source), (hr, hs, reference_source)):
        o = other[np.isfinite(other)]
        if _heading_looks_radian(h) and o.size and np.ptp(o) > HEADING_DEG_EVIDENCE:
            raise S.InputError(f"every heading is within ±2π ({np.nanmin(h):.3f} .. {np.nanmax(h):.3f}) while the "
                               f"other file's span {np.ptp(o):.1f}°: radians given as degrees?", src, col)


def check_height_units(t_sol_s: np.ndarray, h_sol_m: np.ndarray, ref: pd.DataFrame, solution_source: str,
                       reference_source: str) -> None:
    """InputError when one file's heights are about 1/0.3048 times the other's (feet given as metres)."""
    t_ref = ref[S.T].to_numpy(float)
    inside = (t_sol_s >= t_ref[0]) & (t_sol_s <= t_ref[-1]) & np.isfinite(h_sol_m)
    if inside.sum() < 2:
        return
    h_ref = np.interp(t_sol_s[inside], t_ref, ref[S.H].to_numpy(float))
    h_sol = h_sol_m[inside]
    if np.median(np.abs(h_sol)) < HEIGHT_RATIO_MIN_M or np.median(np.abs(h_ref)) < HEIGHT_RATIO_MIN_M:
        return
    ratio = float(np.median(h_ref / h_sol))
    for r, src in ((ratio, reference_source), (1.0 / ratio, solution_source)):
        if abs(r * M_PER_FT - 1.0) < FEET_RATIO_TOLERANCE:
            raise S.InputError(f"heights are {r:.2f}× the other file's (median): feet given as metres?", src, S.H)
