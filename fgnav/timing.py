"""Cheap wall-clock timers of the pipeline's stages (``fgnav run`` writes them to ``metrics.json`` under
``timing.stages_s``; ``bench/bench_e2e.py`` prints them as the stage table).

Stages nest and are exclusive: the time spent in an inner stage (``validate`` inside ``read``) is not counted
again in the outer one, so the stages add up to the timed part of the run. One process-wide record: a run resets
it (:func:`reset`) and reads it at the end (:func:`snapshot`).
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

#: the stage names in the order of a run (others may appear, after these)
STAGE_ORDER = ("import", "read", "validate", "preprocess", "compile", "align", "estimate", "evaluate", "write",
               "figures")

_totals_s: dict[str, float] = {}
#: per open stage: the seconds its inner stages took (subtracted from its own time)
_inner_s: list[float] = []


def reset(keep: tuple[str, ...] = ()) -> None:
    """Forget every stage time except those of ``keep`` (the start of a run keeps the CLI's ``import``)."""
    for k in [k for k in _totals_s if k not in keep]:
        del _totals_s[k]
    _inner_s.clear()


@contextmanager
def stage(name: str) -> Iterator[None]:
    """Add the wall time of the ``with`` block to stage ``name``, minus the inner stages' time."""
    t0 = time.perf_counter()
    _inner_s.append(0.0)
    try:
        yield
    finally:
        elapsed = time.perf_counter() - t0
        inner = _inner_s.pop()
        _totals_s[name] = _totals_s.get(name, 0.0) + elapsed - inner
        if _inner_s:
            _inner_s[-1] += elapsed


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


def snapshot() -> dict[str, float]:
    """The stage times so far [s], in :data:`STAGE_ORDER` then first-seen order."""
    order = [k for k in STAGE_ORDER if k in _totals_s] + [k for k in _totals_s if k not in STAGE_ORDER]
    return {k: round(_totals_s[k], 6) for k in order}


__all__ = ["STAGE_ORDER", "add", "reset", "snapshot", "stage", "timed"]
