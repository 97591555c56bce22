"""Fast writing of numeric text tables (solution CSV, KF-GINS ``.nav``, TUM) with pyarrow (a dependency, loaded by
pandas anyway): no compiled kernels, so nothing to compile on a first run. :data:`CHUNK_ROWS` rows at a time (the
text of a long table never sits in memory whole).

- :func:`write_text_table` (the solution CSV): pyarrow's CSV writer; floats in the shortest representation that
  reads back to the same double (as Python's ``repr``: ``0.1``, ``1391385724.005``, integral values as ``3``; with
  an exponent below 1e-6 and from 1e16 on: ``1e-7``, ``1e+16``), so a write -> read round trip reproduces every value
  to the last bit; integers (any int64) and bools (1 / 0) as integers.
- :func:`write_fixed_table` (``.nav``, TUM, fixed-precision by nature): a number of decimals per column, the digits
  formed by numpy (:func:`_fixed_parts`) and joined into text by ``pyarrow.compute``.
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
    """
    import pyarrow as pa  # noqa: PLC0415 (deferred: start-up imports stay light)
    import pyarrow.compute as pc  # noqa: PLC0415 (as above)

    arrays = [np.asarray(c, float) for c in columns]
    dec = [int(d) for d in decimals]
    if len(dec) != len(arrays):
        raise ValueError(f"{len(arrays)} columns, {len(dec)} decimals")
    if dec and (min(dec) < 0 or max(dec) > MAX_DECIMALS):
        raise ValueError(f"decimals must be in [0, {MAX_DECIMALS}], got {dec}")
    n = len(arrays[0]) if arrays else 0
    put = _sink(f)
    for start in range(0, n, CHUNK_ROWS):
        texts = [_fixed_column(a[start:start + CHUNK_ROWS], d, pa, pc) for a, d in zip(arrays, dec)]
        lines = pc.binary_join_element_wise(pc.binary_join_element_wise(*texts, sep), "", "\n")
        offsets = np.frombuffer(lines.buffers()[1], np.int32)            # the lines' text, one run of bytes
        begin, end = offsets[lines.offset], offsets[lines.offset + len(lines)]
        put(lines.buffers()[2].slice(int(begin), int(end - begin)))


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


def _fixed_column(x: np.ndarray, d: int, pa, pc):
    """The text of one column of :func:`write_fixed_table` (an Arrow string array)."""
    i, q, neg = _fixed_parts(x, d)
    text = pc.cast(pa.array(np.where(neg, -i, i)), pa.string())         # the sign with the integer part
    minus_zero = neg & (i == 0)
    if minus_zero.any():                                                  # -0.25: the sign the integer lacks
        text = pc.if_else(pa.array(minus_zero), "-0", text)
    if d:
        frac = pc.ascii_rtrim(pc.ascii_lpad(pc.cast(pa.array(q), pa.string()), width=d, padding="0"), characters="0")
        joined = pc.binary_join_element_wise(text, frac, ".")
        has_frac = q != 0
        text = joined if has_frac.all() else pc.if_else(pa.array(has_frac), joined, text)
    special = ~(np.abs(x) < _TWO53)
    if special.any():
        text = pc.replace_with_mask(text, pa.array(special), pa.array([_fixed_huge(v) for v in x[special]],
                                                                       pa.string()))
    return text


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
