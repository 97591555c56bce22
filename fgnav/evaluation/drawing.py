"""The run's figures drawn beside the rest of the run: :func:`start_figures` forks helper processes that draw the
PNGs (:func:`fgnav.evaluation.plots.make_figures`) while the caller goes on (writing the solution files);
:meth:`FigureDrawing.wait` collects them.

matplotlib renders in one thread, and on a long drive the figures cost as much as writing the solution files, so
the two overlap. The helpers split :data:`FIGURE_NAMES` between them (every other name),
import matplotlib themselves (the caller never loads it) and each PNG is written atomically by the process that
draws it. A result folder stays atomic: the caller commits it only after :meth:`~FigureDrawing.wait` (or
:meth:`~FigureDrawing.cancel`, which ends the helpers) has returned, so no figure is being written when the folder
appears. Where a helper fails, its figures are drawn in the caller at :meth:`~FigureDrawing.wait`. Serial (every
figure drawn in :meth:`~FigureDrawing.wait`) where there is no fork (Windows), off the main thread, or on one CPU.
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


class FigureDrawing:
    """Figures being drawn by helper processes (module docstring); :meth:`wait` returns the PNG paths."""

    def __init__(self, kwargs: dict, helpers: int):
        self.kwargs = kwargs   # the arguments of make_figures
        self.out_dir = Path(kwargs["out_dir"])
        self.children: list[tuple[int, int, tuple[str, ...]]] = []   # (pid, read fd, names)
        for k in range(helpers):
            self._fork(FIGURE_NAMES[k::helpers])

    def _fork(self, names: tuple[str, ...]) -> None:
        sys.stdout.flush()
        sys.stderr.flush()
        read_fd, write_fd = os.pipe()
        pid = os.fork()
        if pid == 0:  # the helper: draw, report the files written, leave at once (no atexit handlers, no cleanup)
            code = 1
            try:
                os.close(read_fd)
                signal.signal(signal.SIGINT, signal.SIG_IGN)   # the caller decides about a stop (cancel)
                written = [p.name for p in _draw(self.kwargs, names)]
                os.write(write_fd, "\n".join(written).encode())
                code = 0
            finally:
                os._exit(code)
        os.close(write_fd)
        self.children.append((pid, read_fd, names))

    def wait(self) -> list[Path]:
        """Wait for the helpers; returns the PNG paths written, in :data:`FIGURE_NAMES` order. A helper that failed
        has its figures drawn here; with no helpers every figure is drawn here."""
        if not self.children:
            return _draw(self.kwargs, None)
        written: list[Path] = []
        children, self.children = self.children, []
        for pid, read_fd, names in children:
            with os.fdopen(read_fd, "rb") as pipe:
                report = pipe.read().decode()
            _, status = os.waitpid(pid, 0)
            if os.waitstatus_to_exitcode(status) != 0:
                log.warning("a figure helper process failed: drawing its figures here")
                written += _draw(self.kwargs, names)
            else:
                written += [self.out_dir / name for name in report.split("\n") if name]
        order = {name: i for i, name in enumerate(FIGURE_NAMES)}
        return sorted(written, key=lambda p: order[p.name])

    def cancel(self) -> None:
        """End the helpers (the run failed or was aborted) and reap them; their files are left to the caller's
        cleanup (the staging folder is removed)."""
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
