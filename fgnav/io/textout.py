"""Fast writing of numeric text tables (solution CSV, KF-GINS ``.nav``, TUM): numba kernels that write the digits
straight into a byte buffer (:mod:`fgnav.io._numfmt`), :data:`CHUNK_ROWS` rows at a time (the text of a long table
never sits in memory whole: one chunk's buffer, reused).

- :func:`write_text_table` (the solution CSV): floats in the shortest representation that reads back to the same
  double (as Python's ``repr``: ``0.1``, ``1391385724.005``; positional, ``0.0000012`` rather than ``1.2e-06``;
  integral values without a decimal point: ``3``), so a write -> read round trip reproduces every value to the
  last bit. The rare values the kernel does not write (``0 < |x| < 1e-6``, ``|x| >= 1e17``, infinities) are
  Python's ``repr`` (``1e-07``, ``inf``), copied in. pyarrow's CSV writer (the same shortest digits; ``1e-7``)
  writes a table with integers beyond 2^53, and a short one (:data:`SMALL_ROWS`) in a process without numba.
- :func:`write_fixed_table` (``.nav``, TUM, fixed-precision by nature): a number of decimals per column (a short
  table in a process without numba: Python's formatting, the same text but where a value lies within rounding
  of a half-unit tie).

Both load the kernels on their first use in a process (from numba's cache, ≈ 10 ms where numba already runs; a
compile of ≈ 3 s of CPU once per machine), timed as the stage ``compile`` (:mod:`fgnav.timing`).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence
from typing import IO

import numpy as np

#: rows formatted per chunk (≈ 1.5 MB of text for a 20-column solution)
CHUNK_ROWS = 1 << 12
#: a table of at most this many rows is written by pyarrow where numba is not loaded yet (the ``gnss`` baseline's
#: 1 Hz solution: loading numba, ≈ 0.8 s of CPU, would cost more than the kernel saves)
SMALL_ROWS = 50_000


def write_text_table(f: IO[str], columns: Sequence[np.ndarray], sep: str = ",", header: Sequence[str] | None = None,
                     nan_empty: bool = True) -> None:
    """Write the equal-length 1-D arrays ``columns`` as text rows to the open text file ``f``.

    Parameters
    ----------
    f : a text file open for writing (e.g. :func:`fgnav.util.atomic_open`)
    columns : (n,) arrays; floats in shortest round-trip form, integers and bools (as 1 / 0) as integers
    sep : field separator (``","``; ``" "`` for the whitespace formats)
    header : column names written as the first line (no quoting), or None
    nan_empty : NaN as an empty field (CSV); False writes ``nan`` (the whitespace formats, where an empty field
        would shift the columns)
    """
    arrays = [np.asarray(c) for c in columns]
    if header is not None:
        f.write(sep.join(header) + "\n")
    n = len(arrays[0]) if arrays else 0
    if n == 0:
        return
    integer = np.array([a.dtype == bool or np.issubdtype(a.dtype, np.integer) for a in arrays])
    if (any(i and np.abs(a).max(initial=0) >= 2**53 for a, i in zip(arrays, integer))   # a float64 block would
            or (n <= SMALL_ROWS and "numba" not in sys.modules)):                         # not hold them; or short
        _write_arrow(f, arrays, sep, nan_empty)
        return
    fmt = _kernels()
    rows = min(CHUNK_ROWS, n)
    block = np.empty((len(arrays), rows))
    out = np.empty(rows * (1 + len(arrays) * fmt.SHORTEST_BYTES), np.uint8)
    put, sep_byte = _sink(f), ord(sep)
    no_side, no_side_at = np.zeros(0, np.uint8), np.zeros(1, np.int64)
    for start in range(0, n, rows):
        k = min(rows, n - start)
        for j, a in enumerate(arrays):
            block[j, :k] = a[start:start + k]
        side, side_at = no_side, no_side_at
        hard = fmt.is_hard(block[:, :k].T)
        hard[:, integer] = False
        if hard.any():                                # rare values: Python's repr, copied in by the kernel
            text = [repr(float(v)).encode() for v in block[:, :k].T[hard]]
            side = np.frombuffer(b"".join(text), np.uint8)
            side_at = np.cumsum([0] + [len(t) for t in text], dtype=np.int64)
            if out.size < rows * (1 + len(arrays) * fmt.SHORTEST_BYTES) + side.size:
                out = np.empty(rows * (1 + len(arrays) * fmt.SHORTEST_BYTES) + side.size, np.uint8)
        end = fmt.format_shortest_block(block, k, integer, sep_byte, nan_empty, side, side_at, out)
        put(out[:end])


def write_fixed_table(f: IO[str], columns: Sequence[np.ndarray], decimals: Sequence[int], sep: str = " ") -> None:
    """Write the equal-length 1-D arrays ``columns`` as text rows of fixed-decimal numbers to the open text file ``f``.

    For the formats that are fixed-precision by nature (KF-GINS ``.nav``, TUM): column ``j`` is written with
    ``decimals[j]`` decimals, its trailing zeros dropped (``%.9f`` of ``-12.5`` -> ``-12.5``; 0 decimals: an
    integer), each value within half a unit of its last decimal (:mod:`fgnav.io._numfmt`: the rounding is on the
    value's exact fraction, so a GPS time of 1.4e9 s keeps its 9 decimals); NaN as ``nan``.
    """
    arrays = [np.asarray(c) for c in columns]
    dec = np.asarray(decimals, np.int64)
    if len(dec) != len(arrays):
        raise ValueError(f"{len(arrays)} columns, {len(dec)} decimals")
    n = len(arrays[0]) if arrays else 0
    if n == 0:
        return
    if n <= SMALL_ROWS and "numba" not in sys.modules:   # short: Python's formatting (_write_fixed_python)
        _write_fixed_python(f, arrays, dec, sep)
        return
    fmt = _kernels()
    if dec.min() < 0 or dec.max() > fmt.MAX_DECIMALS:
        raise ValueError(f"decimals must be in [0, {fmt.MAX_DECIMALS}], got {list(dec)}")
    rows = min(CHUNK_ROWS, n)
    block = np.empty((len(arrays), rows))
    out = np.empty(rows * (1 + int((fmt.VALUE_BYTES + dec).sum())), np.uint8)
    put, sep_byte = _sink(f), ord(sep)
    for start in range(0, n, rows):
        k = min(rows, n - start)
        for j, a in enumerate(arrays):
            block[j, :k] = a[start:start + k]
        end = fmt.format_fixed_block(block, k, dec, sep_byte, out)
        put(out[:end])


def _fixed_text(x: float, decimals: int) -> str:
    """One value as :func:`write_fixed_table` writes it: ``%.{decimals}f`` (correctly rounded), trailing zeros
    and a bare point dropped, ``-0`` as ``0``, NaN as ``nan``."""
    if x != x:
        return "nan"
    t = f"{x:.{decimals}f}"
    if decimals > 0 and "." in t:
        t = t.rstrip("0").rstrip(".")
    return "0" if t == "-0" else t


def _write_fixed_python(f: IO[str], arrays: Sequence[np.ndarray], dec: np.ndarray, sep: str) -> None:
    """The rows of :func:`write_fixed_table` formatted by Python (a short table in a process without numba:
    loading it, ≈ 0.8 s of CPU, would cost more than the kernel saves). Python rounds the exact binary value
    correctly; the kernel may round a value within ~1e-6 of a last-decimal tie the other way (both within half
    a unit)."""
    cols = [[_fixed_text(v, int(d)) for v in np.asarray(a, float).tolist()] for a, d in zip(arrays, dec)]
    f.write("".join(sep.join(row) + "\n" for row in zip(*cols)))


#: :mod:`fgnav.io._numfmt` once its kernels are loaded (:func:`_kernels`)
_KERNELS = None


def _kernels():
    """:mod:`fgnav.io._numfmt`, its kernels loaded (from numba's cache, or compiled) inside the stage ``compile``
    on the first call in the process."""
    global _KERNELS
    if _KERNELS is None:
        from .. import timing  # noqa: PLC0415 (deferred, as the kernels)
        from . import _numfmt  # noqa: PLC0415 (deferred: numba loads only when a table is written)

        with timing.stage("compile"):
            buf = np.empty(256, np.uint8)
            _numfmt.format_fixed_block(np.zeros((1, 1)), 1, np.zeros(1, np.int64), 32, buf)
            _numfmt.format_shortest_block(np.zeros((1, 1)), 1, np.zeros(1, np.bool_), 32, True, np.zeros(0, np.uint8),
                                          np.zeros(1, np.int64), buf)
        _KERNELS = _numfmt
    return _KERNELS


def _write_arrow(f: IO[str], arrays: Sequence[np.ndarray], sep: str, nan_empty: bool) -> None:
    """The rows as CSV text by pyarrow's writer, :data:`CHUNK_ROWS` at a time (tables with integers beyond 2^53)."""
    import pyarrow as pa  # noqa: PLC0415 (deferred: pyarrow loads only for such a table)
    import pyarrow.csv as pacsv  # noqa: PLC0415 (as above)

    table = pa.table({f"c{j}": _arrow_column(a, nan_empty, pa) for j, a in enumerate(arrays)})
    put = _sink(f)
    for start in range(0, len(table), CHUNK_ROWS):
        sink = pa.BufferOutputStream()
        pacsv.write_csv(table.slice(start, CHUNK_ROWS), sink,
                        pacsv.WriteOptions(include_header=False, delimiter=sep, quoting_style="none"))
        put(sink.getvalue())


def _sink(f: IO[str]):
    """A writer of ASCII chunks (byte arrays, Arrow buffers) into the text file ``f``: straight into its byte buffer
    where the text layer would not change the bytes (ASCII, ``\\n`` kept as is), else decoded through ``f``."""
    raw = getattr(f, "buffer", None)
    ascii_safe = str(getattr(f, "encoding", "")).lower().replace("-", "") in ("utf8", "ascii")
    if raw is None or not ascii_safe or os.linesep != "\n":
        return lambda chunk: f.write(memoryview(chunk).tobytes().decode("ascii"))
    f.flush()
    return lambda chunk: raw.write(memoryview(chunk))


def _arrow_column(x: np.ndarray, nan_empty: bool, pa):
    if x.dtype == bool:
        return pa.array(x.astype(np.int8))
    if np.issubdtype(x.dtype, np.integer):
        return pa.array(x)
    x = x.astype(float, copy=False)
    return pa.array(x, from_pandas=nan_empty)  # from_pandas: NaN -> null -> empty field


__all__ = ["CHUNK_ROWS", "write_fixed_table", "write_text_table"]
