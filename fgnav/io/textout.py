"""Fast writing of numeric text tables (solution CSV, KF-GINS ``.nav``, TUM): pyarrow's C++ CSV writer.

Floats are written in the shortest representation that reads back to the same double (as Python's ``repr``, e.g.
``0.1``, ``1e-7``, ``1400000000.123456``; integral values without a decimal point: ``3``), so a write -> read round
trip reproduces every value to the last bit, at about ten times the speed of ``DataFrame.to_csv`` or
``numpy.savetxt("%.17g")``. Rows are formatted in chunks, so the text of a long table never sits in memory whole.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import IO

import numpy as np

#: rows formatted per chunk (≈ 4 MB of text for a 20-column solution)
CHUNK_ROWS = 1 << 14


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
    import pyarrow.csv as pacsv  # noqa: PLC0415 (as above)

    arrays = [_arrow_column(np.asarray(c), nan_empty, pa) for c in columns]
    names = [f"c{j}" for j in range(len(arrays))]
    if header is not None:
        f.write(sep.join(header) + "\n")
    n = len(arrays[0]) if arrays else 0
    if n == 0:
        return
    table = pa.table(dict(zip(names, arrays)))
    options = pacsv.WriteOptions(include_header=False, delimiter=sep, quoting_style="none")
    for start in range(0, n, CHUNK_ROWS):
        buf = io.BytesIO()
        pacsv.write_csv(table.slice(start, CHUNK_ROWS), buf, options)
        f.write(buf.getvalue().decode("ascii"))


def _arrow_column(x: np.ndarray, nan_empty: bool, pa):
    if x.dtype == bool:
        return pa.array(x.astype(np.int8))
    if np.issubdtype(x.dtype, np.integer):
        return pa.array(x)
    x = x.astype(float, copy=False)
    return pa.array(x, from_pandas=nan_empty)  # from_pandas: NaN -> null -> empty field


__all__ = ["CHUNK_ROWS", "write_text_table"]
