"""The step API every estimator implements, and the one driver loop that ``run``, ``compare`` and ``replay`` use.

An estimator owns its epoch stream (:func:`fgnav.models.stream.iter_epochs`; it may restart the stream after a
re-initialisation), so the protocol lets the driver *pull* the next epoch, decide when to process it (replay waits
for the data to arrive), and *push* it::

    est.start(initial)                      # state at the alignment; est.estimates() holds the first row(s)
    while (ep := est.next_epoch()) is not None:
        est.push(ep)                        # propagate to ep.t_s and apply its measurements
        rows = est.estimates()              # rows completed since the previous call
    solutions = est.finish(partial=False)   # {backend name: Solution}

:class:`Driver` is that loop with the progress bar, the stop request of :mod:`fgnav.runctl` and per-step timing;
:func:`drive` runs it to the end. Nothing here imports a backend.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Iterator, Protocol, runtime_checkable

import pandas as pd

from .. import runctl
from ..models.stream import Epoch
from ..types import InitialState, Solution

#: the driver checks for a stop request every this many epochs
STOP_CHECK_EPOCHS = 200


@runtime_checkable
class Estimator(Protocol):
    """A causal estimator driven one epoch at a time (module docstring)."""

    #: backend name of the causal output (``ekf``, ``isam2`` ...)
    name: str

    def start(self, initial: InitialState) -> None:
        """Initialise at ``initial`` (time, state and sigmas of the alignment)."""

    def next_epoch(self) -> Epoch | None:
        """The epoch the estimator will process next, ``None`` when the data are over (does not process it)."""

    def push(self, epoch: Epoch) -> None:
        """Process ``epoch`` (the one :meth:`next_epoch` returned last)."""

    def estimates(self) -> pd.DataFrame:
        """Solution rows (:data:`fgnav.schema.SOLUTION_COLUMNS`) completed since the previous call."""

    def finish(self, partial: bool = False) -> dict[str, Solution]:
        """End the run: every solution this pass produces, by backend name (e.g. ``ekf`` and ``ekf-rts``)."""


@dataclass
class Step:
    """One processed epoch: the epoch (``None`` for the start), its new rows and the compute time [s]."""

    epoch: Epoch | None
    rows: pd.DataFrame | None
    compute_s: float


class Driver:
    """The shared loop over an estimator's epochs.

    Iterating yields one :class:`Step` after :meth:`Estimator.start` and one after every pushed epoch;
    ``before_push(epoch)`` (optional) runs before each push (replay uses it to wait for the data to arrive).
    With ``rows=False`` the steps carry no rows (``Step.rows is None``): a batch run does not build per-epoch frames.
    A stop request (:func:`fgnav.runctl.stop_requested`, polled every ``stop_every`` epochs) ends the iteration and
    marks the run partial.
    """

    def __init__(self, est: Estimator, initial: InitialState, progress: bool = False, total_s: float | None = None,
                 before_push: Callable[[Epoch], None] | None = None, rows: bool = True,
                 stop_every: int = STOP_CHECK_EPOCHS):
        self.est, self.initial = est, initial
        self.rows = rows
        self.stop_every = int(stop_every)
        self.progress, self.total_s = progress, total_s
        self.before_push = before_push
        self.partial = False
        self.n_epochs = 0

    def __iter__(self) -> Iterator[Step]:
        tic = time.perf_counter()
        self.est.start(self.initial)
        yield Step(None, self.est.estimates() if self.rows else None, time.perf_counter() - tic)
        bar = runctl.progress(self.total_s or 0.0, self.est.name, enabled=self.progress and bool(self.total_s))
        try:
            while True:
                ep = self.est.next_epoch()
                if ep is None:
                    return
                if self.n_epochs % self.stop_every == 0 and runctl.stop_requested():
                    self.partial = True
                    return
                if self.before_push is not None:
                    self.before_push(ep)
                tic = time.perf_counter()
                self.est.push(ep)
                rows = self.est.estimates() if self.rows else None
                compute = time.perf_counter() - tic
                self.n_epochs += 1
                bar.update(float(ep.segment.dt_s.sum()))
                yield Step(ep, rows, compute)
        finally:
            bar.close()

    def finish(self) -> dict[str, Solution]:
        return self.est.finish(partial=self.partial)


def drive(est: Estimator, initial: InitialState, progress: bool = False,
          total_s: float | None = None) -> dict[str, Solution]:
    """Run ``est`` over all its epochs (:class:`Driver`) and return :meth:`Estimator.finish`'s solutions."""
    driver = Driver(est, initial, progress, total_s, rows=False)
    for _ in driver:
        pass
    return driver.finish()


__all__ = ["Estimator", "Step", "Driver", "drive", "STOP_CHECK_EPOCHS"]
