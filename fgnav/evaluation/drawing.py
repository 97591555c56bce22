"""The run's figures drawn beside the rest of the run: :func:`start_figures` forks helper processes that draw the
PNGs (:func:`fgnav.evaluation.plots.make_figures`) while the caller goes on (writing the solution files);
:meth:`FigureDrawing.wait` collects them.

matplotlib renders in one thread, and on a long drive the figures cost as much as writing the solution files, so
the two overlap. The helpers split :data:`FIGURE_NAMES` between them (every other name); the first imports
matplotlib (the caller never loads it) and forks the others, which inherit the import (one import, not one per
helper); each PNG is written atomically by the process that draws it. A result folder stays atomic: the caller
commits it only after :meth:`~FigureDrawing.wait` (or :meth:`~FigureDrawing.cancel`, which ends the helpers) has
returned, so no figure is being written when the folder appears. Where a helper fails, its figures are drawn by the
first helper, or by the caller at :meth:`~FigureDrawing.wait` if the first one fails. Serial (every figure drawn in
:meth:`~FigureDrawing.wait`) where there is no fork (Windows), off the main thread, or on one CPU; one helper where
the others could not be made to end with it (not Linux).
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import threading
from pathlib import Path

log = logging.getLogger(__name__)

#: helper processes at most (fewer on a machine with fewer CPUs)
MAX_HELPERS = 2
#: the figure files :func:`fgnav.evaluation.plots.make_figures` draws, in its drawing order (defined here, where no
#: matplotlib is imported; the helpers split them; a test checks that make_figures writes exactly these)
FIGURE_NAMES = ("trajectory.png", "position_errors.png", "velocity_errors.png", "attitude_errors.png",
                "gnss_sigmas.png", "heading.png")


def _draw(kwargs: dict, only) -> list[Path]:
    from .plots import make_figures  # noqa: PLC0415 (deferred: matplotlib loads only where a figure is drawn)

    return make_figures(**kwargs, only=only)


def _spawn(work) -> tuple[int, int]:
    """Fork a helper that runs ``work()`` (returns the file names written), reports them through a pipe and leaves
    at once (no atexit handlers, no cleanup); returns (pid, read end of the pipe)."""
    sys.stdout.flush()
    sys.stderr.flush()
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            os.close(read_fd)
            signal.signal(signal.SIGINT, signal.SIG_IGN)   # the caller decides about a stop (cancel)
            os.write(write_fd, "\n".join(["ok", *work()]).encode())
            code = 0
        finally:
            os._exit(code)
    os.close(write_fd)
    return pid, read_fd


def _collect(pid: int, read_fd: int) -> list[str] | None:
    """The file names a helper of :func:`_spawn` reported, once it has ended; None if it failed."""
    with os.fdopen(read_fd, "rb") as pipe:
        report = pipe.read().decode().split("\n")
    _, status = os.waitpid(pid, 0)
    return report[1:] if os.waitstatus_to_exitcode(status) == 0 and report[0] == "ok" else None


def _die_with_parent() -> bool:
    """Have the kernel kill this process when its parent ends (Linux ``prctl(PR_SET_PDEATHSIG)``); False where
    that is not available."""
    if not sys.platform.startswith("linux"):
        return False
    import ctypes  # noqa: PLC0415 (Linux only)

    try:
        return ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def _lead(kwargs: dict, helpers: int) -> list[str]:
    """The first helper: import matplotlib once, fork the other helpers (they inherit it; on Linux only, where they
    end with this one), draw the first share of :data:`FIGURE_NAMES` and collect the others' (drawing the share
    of one that failed here); returns every name written."""
    from . import plots  # noqa: F401, PLC0415 (imported once, before the other helpers are forked)

    leader = os.getpid()
    n = helpers if sys.platform.startswith("linux") else 1
    shares = [FIGURE_NAMES[k::n] for k in range(n)]

    def sub(share):
        if not _die_with_parent() or os.getppid() != leader:
            raise RuntimeError("a figure helper could not be tied to its parent")
        return [p.name for p in _draw(kwargs, share)]

    subs = [(*_spawn(lambda share=share: sub(share)), share) for share in shares[1:]]
    try:
        names = [p.name for p in _draw(kwargs, shares[0])]
    finally:  # the others finish (no half-written file) before this one ends, also when it failed
        reports = [(_collect(pid, read_fd), share) for pid, read_fd, share in subs]
    for got, share in reports:
        names += got if got is not None else [p.name for p in _draw(kwargs, share)]
    return names


class FigureDrawing:
    """Figures being drawn by helper processes (module docstring); :meth:`wait` returns the PNG paths."""

    def __init__(self, kwargs: dict, helpers: int):
        self.kwargs = kwargs   # the arguments of make_figures
        self.out_dir = Path(kwargs["out_dir"])
        #: (pid, read fd, names) of the first helper (the others are its children)
        self.children: list[tuple[int, int, tuple[str, ...]]] = []
        if helpers:
            self.children.append((*_spawn(lambda: _lead(kwargs, helpers)), FIGURE_NAMES))

    def wait(self) -> list[Path]:
        """Wait for the helpers; returns the PNG paths written, in :data:`FIGURE_NAMES` order. If the helpers
        failed, the figures are drawn here; with no helpers every figure is drawn here."""
        if not self.children:
            return _draw(self.kwargs, None)
        written: list[Path] = []
        children, self.children = self.children, []
        for pid, read_fd, names in children:
            got = _collect(pid, read_fd)
            if got is None:
                log.warning("a figure helper process failed: drawing its figures here")
                written += _draw(self.kwargs, names)
            else:
                written += [self.out_dir / name for name in got if name]
        order = {name: i for i, name in enumerate(FIGURE_NAMES)}
        return sorted(written, key=lambda p: order[p.name])

    def cancel(self) -> None:
        """End the helpers (the run failed or was aborted: the first one is killed, the others end with it) and
        reap the first; their files are left to the caller's cleanup (the staging folder is removed)."""
        children, self.children = self.children, []
        for pid, read_fd, _ in children:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            os.close(read_fd)
            os.waitpid(pid, 0)


def start_figures(solutions, dataset, metrics, out_dir, errors=None) -> FigureDrawing:
    """Start drawing the figures of :func:`fgnav.evaluation.plots.make_figures` (same arguments; ``errors``: the
    difference frames already computed) into ``out_dir``; call :meth:`FigureDrawing.wait` for the paths (or
    :meth:`FigureDrawing.cancel`)."""
    Path(out_dir).mkdir(parents=True, exist_ok=True)
    helpers = min(MAX_HELPERS, os.cpu_count() or 1)
    # only from the main thread: a fork copies no other thread, and a lock another thread of the caller holds (a
    # campaign worker's threads drawing at the same time) would stay locked in the child
    if not hasattr(os, "fork") or helpers < 2 or threading.current_thread() is not threading.main_thread():
        helpers = 0
    kwargs = {"solutions": solutions, "dataset": dataset, "metrics": metrics, "out_dir": out_dir, "errors": errors}
    return FigureDrawing(kwargs, helpers)


__all__ = ["FIGURE_NAMES", "FigureDrawing", "MAX_HELPERS", "start_figures"]
