"""Fast writing of numeric text tables (solution CSV, KF-GINS ``.nav``, TUM): pyarrow's C++ CSV writer.

Floats are written in the shortest representation that reads back to the same double (as Python's ``repr``, e.g.
``0.1``, ``1e-7``, ``1400000000.123456``; integral values without a decimal point: ``3``), so a write -> read round
trip reproduces every value to the last bit, at about ten times the speed of ``DataFrame.to_csv`` or
``numpy.savetxt("%.17g")``. Rows are formatted in chunks of :data:`CHUNK_ROWS`, by up to :data:`MAX_THREADS`
threads at once (pyarrow formats without holding the GIL; the chunks are written in order), so the text of a long
table never sits in memory whole: at most ``2 × threads`` chunks are in flight.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Sequence
from typing import IO

import numpy as np

#: rows formatted per chunk (≈ 1.5 MB of text for a 20-column solution)
CHUNK_ROWS = 1 << 12
#: formatting threads at most (fewer on a machine with fewer CPUs)
MAX_THREADS = 4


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
    import pyarrow as pa  # noqa: PLC0415 (deferred: pyarrow loads only when a table is written)

    arrays = [_arrow_column(np.asarray(c), nan_empty, pa) for c in columns]
    if header is not None:
        f.write(sep.join(header) + "\n")
    n = len(arrays[0]) if arrays else 0
    if n == 0:
        return
    table = pa.table({f"c{j}": a for j, a in enumerate(arrays)})
    put = _sink(f)
    starts = range(0, n, CHUNK_ROWS)
    threads = min(MAX_THREADS, os.cpu_count() or 1, len(starts))
    if threads < 2:
        for start in starts:
            put(_format_rows(table, start, sep))
        return
    pool, pending = _pool(), deque()
    try:
        for start in starts:
            pending.append(pool.submit(_format_rows, table, start, sep))
            if len(pending) >= 2 * threads:   # bounded: the chunks are written in order as they complete
                put(pending.popleft().result())
        while pending:
            put(pending.popleft().result())
    finally:
        for fut in pending:                   # after an error: the chunks not written yet are not formatted
            fut.cancel()


#: the formatting threads, made at the first long table and kept for the next ones (a writer of many chunked
#: tables, e.g. the track files, starts no threads per table; its threads' heaps are reused); None in a forked child
_POOL = None


def _pool():
    """The process's formatting thread pool (:data:`MAX_THREADS` threads at most)."""
    global _POOL
    if _POOL is None:
        from concurrent.futures import ThreadPoolExecutor  # noqa: PLC0415 (deferred: only for long tables)

        _POOL = ThreadPoolExecutor(min(MAX_THREADS, os.cpu_count() or 1), thread_name_prefix="fgnav-text")
    return _POOL


def _forget_pool() -> None:
    """In a forked child the parent's threads do not exist: the child makes its own pool when it needs one."""
    global _POOL
    _POOL = None


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_forget_pool)


def _format_rows(table, start: int, sep: str):
    """The CSV text (an Arrow buffer of ASCII, ``\\n`` line ends) of rows ``[start, start + CHUNK_ROWS)`` of
    ``table``: formatted into Arrow memory and handed on as it is (no copy into a Python object)."""
    import pyarrow as pa  # noqa: PLC0415 (deferred, as in write_text_table)
    import pyarrow.csv as pacsv  # noqa: PLC0415 (as above)

    sink = pa.BufferOutputStream()
    pacsv.write_csv(table.slice(start, CHUNK_ROWS), sink,
                    pacsv.WriteOptions(include_header=False, delimiter=sep, quoting_style="none"))
    return sink.getvalue()


def _sink(f: IO[str]):
    """A writer of ASCII chunks (Arrow buffers) into the text file ``f``: straight into its byte buffer where the
    text layer would not change the bytes (ASCII, ``\\n`` kept as is), else decoded through ``f``."""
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


__all__ = ["CHUNK_ROWS", "MAX_THREADS", "write_text_table"]
