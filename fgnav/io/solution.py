"""The solution CSV every run writes, and the reference files ``fgnav evaluate`` accepts.

The solution file has one header line with the :data:`fgnav.schema.SOLUTION_COLUMNS` names (``t_s``, ``lat_deg``,
``lon_deg``, ``h_m``, ``vel_north_mps`` ... ``heading_deg`` and their ``sigma_*`` columns), comma separated, one row
per epoch. Floats are written in the shortest round-trip representation (as Python's ``repr``, positional;
:func:`fgnav.io.textout.write_text_table`), every column alike, so every value survives a write/read cycle bit for
bit and ``fgnav evaluate`` on the file scores exactly what the run scored (no fixed precision would: 1e-9 deg of
latitude ≈ 0.1 mm needs 11 significant digits, and velocities and sigmas near zero have no fixed decimal count that
keeps their bits). Unknown values (e.g. the attitude of the ``gnss`` baseline) are empty fields. A last column
``valid`` (1 / 0) follows when the solution has one (every navigation backend: 0 on rows inside a divergence's
invalid interval); reading accepts 1/0 and true/false.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..schema import InputError
from ..types import Solution
from ..util import atomic_open
from .textout import write_text_table

#: columns a solution file must have (the rest of SOLUTION_COLUMNS is optional and read as NaN when absent)
SOLUTION_REQUIRED = [S.T, S.LAT, S.LON, S.H]
_SIGMAS = [*S.POS_SIGMA, *S.VEL_SIGMA, *S.ATT_SIGMA]


def write_solution_csv(solution: Solution | pd.DataFrame, path: str | Path) -> Path:
    """Write the trajectory of ``solution`` (a :class:`Solution` or its ``traj`` frame) to ``path`` atomically.

    :data:`fgnav.schema.SOLUTION_COLUMNS` are written (missing ones as empty fields), in that order, then
    ``valid`` (1 / 0) if the trajectory has it; heading is written in [0, 360) deg. Returns the path.
    """
    traj = solution.traj if isinstance(solution, Solution) else solution
    n = len(traj)
    columns = [traj[c].to_numpy(float) if c in traj.columns else np.full(n, np.nan) for c in S.SOLUTION_COLUMNS]
    k_heading = S.SOLUTION_COLUMNS.index(S.ATT[2])
    columns[k_heading] = np.mod(columns[k_heading], 360.0)
    header = list(S.SOLUTION_COLUMNS)
    if S.VALID in traj.columns:
        columns.append(traj[S.VALID].to_numpy(bool))
        header.append(S.VALID)
    path = Path(path)
    with atomic_open(path, "w", newline="") as f:
        write_text_table(f, columns, ",", header)
    return path


def write_solution_parquet(solution: Solution | pd.DataFrame, path: str | Path) -> Path:
    """:func:`write_solution_csv`'s table as a Parquet file (pyarrow; float64 columns, ``valid`` as bool, NaN
    where unknown), atomically. Returns the path."""
    import pyarrow as pa  # noqa: PLC0415 (deferred: only for Parquet output)
    import pyarrow.parquet as pq  # noqa: PLC0415 (as above)

    traj = solution.traj if isinstance(solution, Solution) else solution
    n = len(traj)
    cols = {c: traj[c].to_numpy(float) if c in traj.columns else np.full(n, np.nan) for c in S.SOLUTION_COLUMNS}
    cols[S.ATT[2]] = np.mod(cols[S.ATT[2]], 360.0)
    if S.VALID in traj.columns:
        cols[S.VALID] = traj[S.VALID].to_numpy(bool)
    path = Path(path)
    with atomic_open(path, "wb") as f:
        pq.write_table(pa.table(cols), f)
    return path


def write_solution(solution: Solution | pd.DataFrame, out_dir: str | Path, stem: str = "solution",
                   fmt: str = "csv") -> Path:
    """``<stem>.csv`` or ``<stem>.parquet`` (``fmt``, config ``evaluation.solution_format``) in ``out_dir``."""
    if fmt == "parquet":
        return write_solution_parquet(solution, Path(out_dir) / f"{stem}.parquet")
    return write_solution_csv(solution, Path(out_dir) / f"{stem}.csv")


def _read_csv(path: str | Path) -> tuple[pd.DataFrame, str]:
    path = Path(path)
    src = str(path)
    if not path.is_file():
        raise InputError("file does not exist", src)
    try:
        if path.suffix.lower() == ".parquet":
            df = pd.read_parquet(path)  # a solution written with evaluation.solution_format = "parquet"
        else:
            df = pd.read_csv(path, skipinitialspace=True)
    except pd.errors.EmptyDataError:
        raise InputError("empty file", src) from None
    except (pd.errors.ParserError, UnicodeDecodeError) as e:
        raise InputError(f"not a readable CSV file: {e}", src) from None
    df.columns = [str(c).strip() for c in df.columns]
    if len(df) == 0:
        raise InputError("no data rows", src, S.T)
    return df, src


def _validate_extra_numeric(df: pd.DataFrame, cols, src: str) -> None:
    """Optional numeric columns (sigmas): numbers or empty, never text or infinity, positive when given."""
    for col in cols:
        if col not in df.columns:
            continue
        s = df[col]
        num = pd.to_numeric(s, errors="coerce")
        bad = np.flatnonzero(num.isna().to_numpy() & s.notna().to_numpy())
        if bad.size:
            raise InputError(f"non-numeric value {s.iloc[bad[0]]!r}", src, col, int(bad[0]))
        v = num.to_numpy(float)
        bad = np.flatnonzero(np.isinf(v))
        if bad.size:
            raise InputError("infinite value", src, col, int(bad[0]))
        bad = np.flatnonzero(np.isfinite(v) & (v <= 0))
        if bad.size:
            raise InputError(f"standard deviation must be > 0, got {v[bad[0]]!r}", src, col, int(bad[0]))
        df[col] = v


_VALID_VALUES = {"1": True, "0": False, "true": True, "false": False, "1.0": True, "0.0": False}


def _read_valid(col: pd.Series, src: str) -> np.ndarray:
    """Column ``valid`` as bool (1/0 or true/false, any case); anything else is an error naming the row."""
    text = col.astype(str).str.strip().str.lower()
    bad = np.flatnonzero(~text.isin(list(_VALID_VALUES)).to_numpy())
    if bad.size:
        raise InputError(f"value {col.iloc[bad[0]]!r} is not 1/0 or true/false", src, S.VALID, int(bad[0]))
    return text.map(_VALID_VALUES).to_numpy(bool)


def read_solution_csv(path: str | Path) -> pd.DataFrame:
    """Read a solution CSV (as :func:`write_solution_csv` writes) into a frame with all SOLUTION_COLUMNS.

    Raises :class:`fgnav.schema.InputError` naming the file, column and (0-based data) row for a missing
    required column (``t_s``, ``lat_deg``, ``lon_deg``, ``h_m``), non-numeric or infinite values, NaN in a
    required column, non-positive sigmas, duplicate or decreasing time, and a ``valid`` value other than 1/0 or
    true/false. Extra columns (``valid`` as bool) are kept after the standard ones.
    """
    df, src = _read_csv(path)
    df = S.validate_truth(df, src)
    _validate_extra_numeric(df, _SIGMAS, src)
    if S.VALID in df.columns:
        df[S.VALID] = _read_valid(df[S.VALID], src)
    for c in S.SOLUTION_COLUMNS:
        if c not in df.columns:
            df[c] = np.nan
    for c in S.SOLUTION_COLUMNS:
        df[c] = df[c].astype(float)
    return df[S.SOLUTION_COLUMNS + [c for c in df.columns if c not in S.SOLUTION_COLUMNS]]


def read_reference_file(path: str | Path) -> pd.DataFrame:
    """A reference trajectory for ``fgnav evaluate``: a solution CSV or a truth CSV in fgnav's schema, or a KF-GINS
    ``.nav`` truth (by its suffix; with or without velocity and attitude).

    Returns a truth-schema frame (``t_s``, ``lat_deg``, ``lon_deg``, ``h_m`` and, where the file has them,
    velocity ``vel_*_mps`` and attitude ``roll_deg``/``pitch_deg``/``heading_deg``); velocity or attitude columns
    that are entirely empty are dropped. Bad files raise :class:`fgnav.schema.InputError`.
    """
    if Path(path).suffix.lower() == ".nav":
        from .kfgins import read_kfgins_nav  # noqa: PLC0415 (kfgins is only needed for .nav references)

        df, src = read_kfgins_nav(path), str(path)
    else:
        df, src = _read_csv(path)
        df = S.validate_truth(df, src)
    cols = [S.T, S.LAT, S.LON, S.H]
    for group in (S.VEL, S.ATT):
        present = [c for c in group if c in df.columns]
        if present and len(present) != 3:
            raise InputError(f"needs all of {group} or none", src, present[0])
        if present and df[group].notna().any().any():
            cols += group
    return df[cols].astype(float).reset_index(drop=True)


def solution_from_csv(path: str | Path, backend: str | None = None) -> Solution:
    """A :class:`Solution` from a solution CSV (backend name from ``backend`` or the file stem)."""
    traj = read_solution_csv(path)
    return Solution(backend or Path(path).stem, traj)


__all__ = ["SOLUTION_REQUIRED", "write_solution", "write_solution_csv", "write_solution_parquet", "read_solution_csv", "read_reference_file",
           "solution_from_csv"]
