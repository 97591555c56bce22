"""Helpers shared by the readers: GPS-time conversions, table reading with row-numbered errors, increments -> rates.

Row numbers in :class:`fgnav.schema.InputError` messages raised by the readers are 0-based line numbers of the
file (the first line is row 0), i.e. DataFrame row + number of header lines, as
``validate_*(df, source, row_offset=<header lines>)`` reports them.
"""

from __future__ import annotations

import re
import warnings
import zipfile
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..constants import GPS_MINUS_UNIX_S, SECONDS_PER_WEEK
from ..schema import InputError, InputWarning

#: GPS epoch, 1980-01-06 00:00:00 GPST
GPS_EPOCH = np.datetime64("1980-01-06T00:00:00", "ns")


def gps_seconds(week, sow_s):
    """GPS seconds since 1980-01-06 from GPS week and seconds of week."""
    return np.asarray(week, float) * SECONDS_PER_WEEK + np.asarray(sow_s, float)


def gps_week_sow(t_s):
    """Split GPS seconds into (week, seconds of week)."""
    t = np.asarray(t_s, float)
    week = np.floor(t / SECONDS_PER_WEEK)
    return week.astype(int), t - week * SECONDS_PER_WEEK


def gpst_unix_to_gps_seconds(t_unix_s):
    """GPS time written as Unix-style seconds (no leap-second offset) -> GPS seconds since 1980-01-06."""
    return np.asarray(t_unix_s, float) + GPS_MINUS_UNIX_S


def gpst_strings_to_gps_seconds(date: pd.Series, time: pd.Series, source: str = "", row_offset: int = 0,
                                column: str = "time") -> np.ndarray:
    """GPST calendar strings (``YYYY/MM/DD``, ``HH:MM:SS.sss``) -> GPS seconds since 1980-01-06.

    Raises :class:`InputError` naming the first unparsable row.
    """
    stamp = pd.to_datetime(date.astype(str).str.strip() + " " + time.astype(str).str.strip(),
                           format="%Y/%m/%d %H:%M:%S.%f", errors="coerce")
    bad = np.flatnonzero(stamp.isna().to_numpy())
    if bad.size:
        k = int(bad[0])
        raise InputError(f"cannot parse GPST date/time {date.iloc[k]!r} {time.iloc[k]!r}", source, column,
                         k + row_offset)
    ns = stamp.to_numpy(dtype="datetime64[ns]") - GPS_EPOCH
    return ns.astype("int64").astype(float) * 1e-9


def numeric(df: pd.DataFrame, columns: Sequence[str], source: str, row_offset: int = 0,
            file_rows: np.ndarray | None = None) -> np.ndarray:
    """The named raw columns as a float array (n, len(columns)); an error names file, column and row for a
    missing column, a non-numeric or a non-finite value.

    ``file_rows`` (n,) maps DataFrame rows to file rows when rows were dropped; otherwise row + ``row_offset``.
    """
    out = np.empty((len(df), len(columns)))
    for j, col in enumerate(columns):
        if col not in df.columns:
            raise InputError(f"missing column; have {list(df.columns)}", source, col)
        s = df[col]
        num = pd.to_numeric(s, errors="coerce") if not pd.api.types.is_numeric_dtype(s) else s
        vals = num.to_numpy(dtype=float)
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            k = int(bad[0])
            blank = pd.isna(s.iloc[k]) or str(s.iloc[k]).strip() == ""
            if np.isinf(vals[k]):
                what = "infinite value"
            elif blank or str(s.iloc[k]).strip().lower() == "nan":
                what = "NaN / empty value"
            else:
                what = f"non-numeric value {s.iloc[k]!r}"
            raise InputError(what, source, col, _file_row(k, row_offset, file_rows))
        out[:, j] = vals
    return out


def _file_row(k: int, row_offset: int, file_rows: np.ndarray | None) -> int:
    if file_rows is not None and 0 <= k < len(file_rows):
        return int(file_rows[k])
    return k + row_offset


def validate_mapped(fn: Callable[..., pd.DataFrame], df: pd.DataFrame, source: str,
                    file_rows: np.ndarray) -> pd.DataFrame:
    """Run ``fn`` (a :mod:`fgnav.schema` validator) on a frame whose rows are a subset of the file's, re-raising
    its :class:`InputError` with the row mapped back to the file row ``file_rows[row]``."""
    try:
        return fn(df, source=source, row_offset=0)
    except InputError as err:
        if err.row is None:
            raise
        where = [f"file {source}"] if source else []
        if err.column is not None:
            where.append(f"column '{err.column}'")
        where.append(f"row {err.row}")
        prefix = ", ".join(where) + ": "
        text = str(err)
        message = text[len(prefix):] if text.startswith(prefix) else text
        raise InputError(message, source, err.column, _file_row(err.row, 0, file_rows)) from None


def _decimals(field: str) -> int:
    """Characters after the decimal point of a number's text (its whole length when in exponent notation)."""
    if "e" in field.lower():
        return len(field)
    return len(field) - field.index(".") - 1 if "." in field else 0


def _cut_last_line(path: str | Path, whitespace: bool) -> int | None:
    """0-based index of the file's last line if it was cut while being written, else None.

    Evidence of a cut: the last line has no line end AND has fewer fields than the line before, or its last field
    is empty or has fewer decimals than that field on any of the five lines before (a cut inside an earlier field
    leaves fewer fields; only a cut inside the last field can still read as a valid number). A complete last line
    without a line end (the onavdata files end so) is kept, except in shortest-repr formats where a short last value
    is indistinguishable from a cut one: it is dropped too (with the warning) rather than risk a cut number. A file
    whose only line has no line end has nothing to compare with: it is treated as cut (a drive log of one line is
    not a drive; the reader then reports the file as holding no data rows).
    """
    path = Path(path)
    if path.suffix == ".zip":
        with zipfile.ZipFile(path) as z:
            names = z.namelist()
            if len(names) != 1:
                return None
            data = z.read(names[0])
    else:
        data = _file_tail(path)
    nl = data.rfind(b"\n")
    tail = data[nl + 1:]
    if not tail.strip():
        return None
    before = data[:nl].decode("utf-8", "replace").splitlines()[-5:] if nl >= 0 else []
    split = (lambda s: s.split()) if whitespace else (lambda s: [f.strip() for f in s.split(",")])
    last = split(tail.decode("utf-8", "replace"))
    prev = [split(s) for s in before if s.strip()]
    if not last:
        return None
    if not prev:
        return _count_newlines(path, data)
    if len(last) < len(prev[-1]) or (not last[-1] and all(p[-1] for p in prev)):
        return _count_newlines(path, data)
    if all(len(p) == len(last) for p in prev) and _decimals(last[-1]) < max(_decimals(p[-1]) for p in prev):
        return _count_newlines(path, data)
    return None


#: bytes read from the end of a file to judge its last line (hundreds of lines of the numeric formats)
_TAIL_BYTES = 1 << 16


def _file_tail(path: Path) -> bytes:
    """The last :data:`_TAIL_BYTES` of the file (at least its last 7 line ends: else the whole file)."""
    size = path.stat().st_size
    with open(path, "rb") as fh:
        fh.seek(max(0, size - _TAIL_BYTES))
        data = fh.read()
    if len(data) < size and data.count(b"\n") < 7:  # very long lines
        return path.read_bytes()
    return data


def _count_newlines(path: Path, data: bytes) -> int:
    """Line ends in the whole file (``data``: the file or its tail, from :func:`_file_tail`)."""
    if path.suffix == ".zip" or path.stat().st_size == len(data):
        return data.count(b"\n")
    n = 0
    with open(path, "rb") as fh:
        while block := fh.read(1 << 20):
            n += block.count(b"\n")
    return n


def read_csv_checked(path: str | Path, **kwargs) -> pd.DataFrame:
    """``pandas.read_csv`` whose parser errors become :class:`InputError` naming the file (and line if known).

    A last line cut while the file was being written (no line end, and fewer fields or fewer decimals in its last
    field than the lines before: :func:`_cut_last_line`) is dropped with an :class:`InputWarning`: its last field
    may be a cut number that would otherwise read as a valid value.
    """
    source = str(path)
    try:
        df = pd.read_csv(path, **kwargs)
        sep = kwargs.get("sep", kwargs.get("delimiter", ","))
        cut_line = _cut_last_line(path, whitespace=sep in (r"\s+", " ")) if len(df) else None
    except pd.errors.ParserError as err:
        msg = str(err)
        row = None
        m = re.search(r"line (\d+)", msg)
        if m:
            row = int(m.group(1)) - 1  # pandas counts lines from 1
        raise InputError(f"cannot parse CSV: {msg}", source, None, row) from None
    except pd.errors.EmptyDataError:
        raise InputError("empty file", source) from None
    except (UnicodeDecodeError, zipfile.BadZipFile) as err:
        raise InputError(f"not a readable text file ({type(err).__name__}: {err})", source) from None
    df.columns = [str(c).strip() for c in df.columns]
    if cut_line is not None:
        df = df.iloc[:-1]
        warn(f"{source}: line {cut_line} (the last) is cut (no line end, a field short): the file was cut while "
             f"being written?; that line is dropped")
    return df


def rates_from_increments(t_s: np.ndarray, increments: np.ndarray, gap_factor: float = S.IMU_GAP_FACTOR,
                          dt_nominal_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Mean rates from increments stamped at the END of each interval: ``rate[k] = inc[k] / (t[k] - t[k-1])``.

    The first row (no previous stamp) and rows after an isolated gap longer than ``gap_factor`` × the median Δt
    use the nominal interval ``dt_nominal_s`` (default: the median Δt): after a lost record the increment still
    spans one sample period, not the whole gap. Consecutive long intervals are a lower sampling rate (mixed rates),
    whose increments span their whole interval: they use the actual Δt.

    Parameters
    ----------
    t_s : (n,) time stamps [s]
    increments : (n, k) increments (e.g. Δθ [rad], Δv [m/s])

    Returns
    -------
    rates : (n, k) increments / Δt
    dt_s : (n,) the Δt used [s]
    """
    t = np.asarray(t_s, float)
    d = np.diff(t)
    med = float(np.median(d)) if d.size else (dt_nominal_s or 1.0)
    nominal = float(dt_nominal_s) if dt_nominal_s else med
    dt = np.empty_like(t)
    dt[0] = nominal
    long = d > gap_factor * med
    lost = long & ~np.r_[False, long[:-1]] & ~np.r_[long[1:], False]
    dt[1:] = np.where(lost | (d <= 0), nominal, d)
    return np.asarray(increments, float) / dt[:, None], dt


def warn(message: str) -> None:
    """Emit an :class:`InputWarning` (a documented repair or a notable property of the input)."""
    warnings.warn(message, InputWarning, stacklevel=3)
