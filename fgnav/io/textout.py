"""Fast writing of numeric text tables (solution CSV, KF-GINS ``.nav``, TUM) with pyarrow (a dependency, loaded by
pandas anyway): no compiled kernels, so nothing to compile on a first run. :data:`CHUNK_ROWS` rows at a time (the
text of a long table never sits in memory whole).

- :func:`write_text_table` (the solution CSV): pyarrow's CSV writer; floats in the shortest representation that
  reads back to the same double (as Python's ``repr``: ``0.1``, ``1391385724.005``, integral values as ``3``; with
  an exponent below 1e-6 and from 1e16 on: ``1e-7``, ``1e+16``), so a write -> read round trip reproduces every value
  to the last bit; integers (any int64) and bools (1 / 0) as integers.
- :func:`write_fixed_table` (``.nav``, TUM, fixed-precision by nature): a number of decimals per column, the digits
  formed by numpy (:func:`_fixed_parts`) in a character matrix whose kept characters are the text
  (:func:`_fixed_rows`).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import IO

import numpy as np

#: rows formatted per chunk (≈ 3 MB of text for a 20-column solution)
CHUNK_ROWS = 1 << 13
#: the most decimals a fixed column may have (10^17 and the integer parts stay exact in int64)
MAX_DECIMALS = 17
#: |x| from which a fixed-decimal value has no fraction left (2^53): written by :func:`_fixed_huge`
_TWO53 = 9007199254740992.0
#: the characters of the fixed tables' layout (:func:`_fixed_rows`)
_ZERO, _POINT, _MINUS = ord("0"), ord("."), ord("-")
_NEWLINE = np.frombuffer(b"\n", np.uint8)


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
    import pyarrow as pa  # noqa: PLC0415 (deferred: start-up imports stay light)
    import pyarrow.csv as pacsv  # noqa: PLC0415 (as above)

    arrays = [np.asarray(c) for c in columns]
    if header is not None:
        f.write(sep.join(header) + "\n")
    n = len(arrays[0]) if arrays else 0
    if n == 0:
        return
    table = pa.table({f"c{j}": _arrow_column(a, nan_empty, pa) for j, a in enumerate(arrays)})
    options = pacsv.WriteOptions(include_header=False, delimiter=sep, quoting_style="none")
    put = _sink(f)
    for start in range(0, n, CHUNK_ROWS):
        sink = pa.BufferOutputStream()
        pacsv.write_csv(table.slice(start, CHUNK_ROWS), sink, options)
        put(sink.getvalue())


def write_fixed_table(f: IO[str], columns: Sequence[np.ndarray], decimals: Sequence[int], sep: str = " ") -> None:
    """Write the equal-length 1-D arrays ``columns`` as text rows of fixed-decimal numbers to the open text file ``f``.

    For the formats that are fixed-precision by nature (KF-GINS ``.nav``, TUM): column ``j`` is written with
    ``decimals[j]`` decimals, its trailing zeros dropped (``%.9f`` of ``-12.5`` -> ``-12.5``; 0 decimals: an
    integer), each value within half a unit of its last decimal (:func:`_fixed_parts`: the rounding is on the
    value's exact fraction, so a GPS time of 1.4e9 s keeps its 9 decimals); a value rounding to 0 is ``0``, never
    ``-0``; NaN as ``nan``, infinities as ``inf``, ``-inf``; |x| >= 2^53 as 16 significant digits and an exponent.
    ``sep``: ASCII field separator.
    """
    arrays = [np.asarray(c, float) for c in columns]
    dec = [int(d) for d in decimals]
    if len(dec) != len(arrays):
        raise ValueError(f"{len(arrays)} columns, {len(dec)} decimals")
    if dec and (min(dec) < 0 or max(dec) > MAX_DECIMALS):
        raise ValueError(f"decimals must be in [0, {MAX_DECIMALS}], got {dec}")
    n = len(arrays[0]) if arrays else 0
    put = _sink(f)
    gap = np.frombuffer(sep.encode("ascii"), np.uint8)
    for start in range(0, n, CHUNK_ROWS):
        put(_fixed_rows([a[start:start + CHUNK_ROWS] for a in arrays], dec, gap))


def _fixed_rows(columns: list[np.ndarray], dec: list[int], gap: np.ndarray) -> np.ndarray:
    """(bytes,) uint8: the text of the rows of ``columns`` ((k,) floats; ``dec`` decimals each), fields separated
    by ``gap`` (ASCII bytes), each line ended by a newline. Every field is laid out at a fixed width in a (k, width)
    character matrix with a mask of the characters kept (:func:`_fill_fixed`); the kept ones, row by row, are the
    text."""
    fields = []
    for x, d in zip(columns, dec):
        i, q, neg = _fixed_parts(x, d)
        special = np.flatnonzero(~(np.abs(x) < _TWO53))
        texts = [_fixed_huge(v).encode("ascii") for v in x[special]]
        width = max([1 + len(str(int(i.max()))) + (d + 1 if d else 0), *map(len, texts)])
        fields.append((i, q, neg, d, special, texts, width))
    k = len(columns[0])
    text = np.empty((k, sum(fl[-1] for fl in fields) + gap.size * (len(fields) - 1) + 1), np.uint8)
    keep = np.zeros(text.shape, bool)
    at = 0
    for j, (i, q, neg, d, special, texts, width) in enumerate(fields):
        _fill_fixed(text[:, at:at + width], keep[:, at:at + width], i, q, neg, d)
        for row, t in zip(special, texts):
            text[row, at:at + len(t)] = np.frombuffer(t, np.uint8)
            keep[row, at:at + width] = np.arange(width) < len(t)
        at += width
        tail = gap if j < len(fields) - 1 else _NEWLINE
        text[:, at:at + tail.size] = tail
        keep[:, at:at + tail.size] = True
        at += tail.size
    return text[keep]


def _fill_fixed(text: np.ndarray, keep: np.ndarray, i: np.ndarray, q: np.ndarray, neg: np.ndarray, d: int) -> None:
    """Lay out the (k,) values of :func:`_fixed_parts` (integer part ``i``, fraction digits ``q``, sign ``neg``)
    in the (k, w) character matrix ``text`` and its mask ``keep``: column 0 room for the sign, the integer digits
    right-aligned in columns 1..m (m = digits of ``i.max()``), then the point and ``d`` fraction digits; kept: the
    sign where ``neg``, the integer's digits without leading zeros, the point and the fraction digits up to the
    last nonzero one (none where ``q`` is 0)."""
    m = len(str(int(i.max()))) if i.size else 1
    r = i.astype(np.int32) if m < 10 else i.copy()          # int32 arithmetic where the digits allow: faster
    digits = np.ones(r.shape, np.int64)
    for p in range(m):
        if p:
            lead = r > 0
            keep[:, m - p] = lead
            digits += lead
        else:
            keep[:, m] = True
        r10 = r // 10
        text[:, m - p] = r - r10 * 10 + _ZERO
        r = r10
    rows = np.flatnonzero(neg)
    text[rows, m - digits[rows]] = _MINUS
    keep[rows, m - digits[rows]] = True
    if not d:
        return
    r = q.astype(np.int32) if d < 10 else q.copy()
    seen = np.zeros(r.shape, bool)
    for c in range(m + 1 + d, m + 1, -1):
        r10 = r // 10
        digit = r - r10 * 10
        text[:, c] = digit + _ZERO
        seen |= digit != 0
        keep[:, c] = seen
        r = r10
    text[:, m + 1] = _POINT
    keep[:, m + 1] = seen


def _fixed_parts(x: np.ndarray, d: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(integer part, fraction digits as an integer of ``d`` digits, where a sign is written) of ``x`` rounded to
    ``d`` decimals on its exact fraction: ``|x| = i + f`` with ``i = floor(|x|)`` and ``f = |x| - i`` (both exact),
    ``q = floor(f · 10^d + 0.5)`` (one rounding of ``f · 10^d``), a carry into ``i`` where ``q`` reaches ``10^d``
    (``0.9999999996`` at 9 decimals -> ``1``). Rows with NaN, infinities or |x| >= 2^53 give (0, 0, False)."""
    a = np.abs(x)
    ok = a < _TWO53                                       # False for NaN and infinities too
    a = np.where(ok, a, 0.0)
    ip = np.floor(a)
    q = np.floor((a - ip) * 10.0 ** d + 0.5).astype(np.int64)
    i = ip.astype(np.int64)
    carry = q >= 10 ** d
    i += carry
    q[carry] -= 10 ** d
    return i, q, ok & (x < 0.0) & ((i != 0) | (q != 0))


def _fixed_huge(x: float) -> str:
    """A value of :func:`write_fixed_table` without a fraction (|x| >= 2^53) or not finite: ``nan``, ``inf``,
    ``-inf``, else 16 significant digits and an exponent (``1e20``, ``-15e299``; trailing zeros into the exponent)."""
    if x != x:
        return "nan"
    if abs(x) == np.inf:
        return "inf" if x > 0 else "-inf"
    a = abs(float(x))
    e = int(np.floor(np.log10(a))) - 15
    m = int(np.floor(a / 10.0 ** e + 0.5))
    while m >= 10_000_000_000_000_000:
        m = (m + 5) // 10
        e += 1
    while m % 10 == 0:
        m //= 10
        e += 1
    return ("-" if x < 0 else "") + str(m) + (f"e{e}" if e else "")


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


__all__ = ["CHUNK_ROWS", "MAX_DECIMALS", "write_fixed_table", "write_text_table"]
