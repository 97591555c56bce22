"""fgnav.heap.release gives the heap's free pages back between a run's stages: callable anywhere, and on glibc it
does return memory (the resident set after freeing a fragmented heap is not larger than before the call)."""

from __future__ import annotations

import os
import sys

import numpy as np
import pytest

from fgnav import heap

#: arrays allocated and half freed to fragment the heap, and their size [float64 values] (below glibc's mmap
#: threshold after the first large frees, so they live on the heap)
N_ARRAYS, ARRAY_VALUES = 200, 50_000


def _rss_kb() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * (os.sysconf("SC_PAGE_SIZE") // 1024)


def test_release_is_callable_anywhere():
    assert heap.release() is None


@pytest.mark.skipif(not sys.platform.startswith("linux") or heap._malloc_trim() is None, reason="glibc only")
def test_release_does_not_grow_the_resident_set():
    xs = [np.ones(ARRAY_VALUES) for _ in range(N_ARRAYS)]
    del xs[::2]
    before = _rss_kb()
    heap.release()
    assert _rss_kb() <= before
    del xs
