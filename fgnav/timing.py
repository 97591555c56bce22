"""Cheap wall-clock timers of the pipeline's stages (``fgnav run`` writes them to ``metrics.json`` under
``timing.stages_s``; ``bench/bench_e2e.py`` prints them as the stage table).

Stages nest and are exclusive: the time spent in an inner stage (``validate`` inside ``read``) is not counted
again in the outer one, so the stages add up to the timed part of the run. One process-wide record: a run resets
it (:func:`reset`) and reads it at the end (:func:`snapshot`).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

#: the stage names in the order of a run (others may appear, after these)
STAGE_ORDER = ("import", "read", "validate", "preprocess", "time offset", "compile", "align", "estimate", "evaluate", "write",
               "figures")

_totals_s: dict[str, float] = {}
#: CPU seconds of this process (all its threads; not its child processes) per stage, exclusive as the wall times:
#: under load the wall times grow, the CPU times much less (what the stage costs, not what it waited for)
_cpu_s: dict[str, float] = {}
#: the process's peak resident memory [MB] at the end of each stage's first run (where the memory goes: a stage
#: entered again late in the run, e.g. ``read`` of a reference, keeps the peak of its first exit, not the run's)
_peak_mb: dict[str, float] = {}
#: per open stage: the seconds its inner stages took (subtracted from its own time)
_inner_s: list[float] = []
_inner_cpu_s: list[float] = []


def reset(keep: tuple[str, ...] = ()) -> None:
    """Forget every stage time except those of ``keep`` (the start of a run keeps the CLI's ``import``)."""
    for k in [k for k in _totals_s if k not in keep]:
        del _totals_s[k]
        _peak_mb.pop(k, None)
        _cpu_s.pop(k, None)
    _inner_s.clear()
    _inner_cpu_s.clear()


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Add the wall time of the ``with`` block to stage ``name``, minus the inner stages' time."""
    t0, c0 = time.perf_counter(), time.process_time()
    _inner_s.append(0.0)
    _inner_cpu_s.append(0.0)
    try:
        yield
    finally:
        elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
        inner, inner_cpu = _inner_s.pop(), _inner_cpu_s.pop()
        _totals_s[name] = _totals_s.get(name, 0.0) + elapsed - inner
        _cpu_s[name] = _cpu_s.get(name, 0.0) + cpu - inner_cpu
        if name not in _peak_mb:
            _peak_mb[name] = peak_rss_mb()
        if _inner_s:
            _inner_s[-1] += elapsed
            _inner_cpu_s[-1] += cpu


def timed(name: str) -> Callable:
    """Decorator: every call of the function counts into stage ``name``."""
    def deco(fn: Callable) -> Callable:
        @functools.wraps(fn)
        def wrapper(*args, **kwargs):
            with stage(name):
                return fn(*args, **kwargs)
        return wrapper
    return deco


def add(name: str, seconds: float) -> None:
    """Add ``seconds`` measured elsewhere to stage ``name`` (and take them out of the enclosing stage)."""
    _totals_s[name] = _totals_s.get(name, 0.0) + seconds
    if _inner_s:
        _inner_s[-1] += seconds


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far [MB] (NaN where the platform has no ``resource`` module)."""
    try:
        import resource  # noqa: PLC0415 (POSIX only)
    except ImportError:
        return float("nan")
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return kb / 1024.0 / (1024.0 if sys.platform == "darwin" else 1.0)  # macOS reports bytes


def peak_snapshot() -> dict[str, float]:
    """Peak resident memory [MB] at the first end of each stage so far (same order as :func:`snapshot`)."""
    return {k: round(_peak_mb[k], 1) for k in snapshot() if k in _peak_mb}


def cpu_snapshot() -> dict[str, float]:
    """CPU seconds of this process per stage so far (same order as :func:`snapshot`; stages timed only by
    :func:`add` have none)."""
    return {k: round(_cpu_s[k], 6) for k in snapshot() if k in _cpu_s}


def snapshot() -> dict[str, float]:
    """The stage times so far [s], in :data:`STAGE_ORDER` then first-seen order."""
    order = [k for k in STAGE_ORDER if k in _totals_s] + [k for k in _totals_s if k not in STAGE_ORDER]
    return {k: round(_totals_s[k], 6) for k in order}


__all__ = ["STAGE_ORDER", "add", "cpu_snapshot", "peak_rss_mb", "peak_snapshot", "reset", "snapshot", "stage", "timed"]
