"""Give the heap's free pages back to the operating system between the stages of a run (issue 15).

A run frees large temporaries stage after stage (the readers' tables, the alignment's copies, the output
conversions); glibc keeps much of that memory mapped for reuse, so the resident set grows by what the next stage
happens not to reuse. :func:`release` asks glibc to return every free page (``malloc_trim(0)``; a fraction of a
millisecond): on the 1605 s, 200 Hz drive with full-rate output it lowers the ekf's peak while writing by ≈ 17 MB.
Elsewhere (no glibc: macOS, Windows, musl) it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import sys


@functools.cache
def _malloc_trim():
    """glibc's ``malloc_trim`` (or None where there is none)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return None
    fn = getattr(libc, "malloc_trim", None)
    if fn is not None:
        fn.argtypes, fn.restype = [ctypes.c_size_t], ctypes.c_int
    return fn


def release() -> None:
    """Return the heap's free pages to the operating system (no-op without glibc)."""
    fn = _malloc_trim()
    if fn is not None:
        fn(0)


__all__ = ["release"]
