"""Run control shared by the pipeline and the backends: graceful stop on SIGINT/SIGTERM, and progress bars.

The pipeline calls :func:`install_stop_handlers` around a run. A backend's main loop calls :func:`stop_requested`
every few hundred iterations and, when it returns True, stops and returns the solution so far with
``info["partial"] = True``; the pipeline then writes it as a valid file marked partial. A second signal aborts
at once.
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading

_stop = threading.Event()


def stop_requested() -> bool:
    """True once SIGINT/SIGTERM arrived during a run (or :func:`request_stop` was called)."""
    return _stop.is_set()


def request_stop() -> None:
    """Ask the running backend to stop at its next check (used by signal handlers and tests)."""
    _stop.set()


def clear_stop() -> None:
    _stop.clear()


@contextlib.contextmanager
def install_stop_handlers():
    """While active, the first SIGINT/SIGTERM requests a graceful stop; the second raises KeyboardInterrupt."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {}

    def handler(signum, frame):
        if _stop.is_set():
            raise KeyboardInterrupt
        _stop.set()
        print(f"\nfgnav: signal {signum} received — finishing with the results so far (again to abort)",
              file=sys.stderr)

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    clear_stop()
    try:
        yield
    finally:
        for sig, h in previous.items():
            signal.signal(sig, h)


def progress(total: float, desc: str, enabled: bool = True, unit: str = "s"):
    """A tqdm progress bar over ``total`` units (e.g. seconds of data); disabled when not wanted or not a TTY.
    ``tqdm.auto`` (a widget in a notebook; it loads asyncio) only for a bar that shows: a disabled one is tqdm's
    plain class (the same no-op bar)."""
    if enabled:
        from tqdm.auto import tqdm  # noqa: PLC0415 (deferred: a quiet run never loads it)
    else:
        from tqdm.std import tqdm  # noqa: PLC0415 (as above)
    return tqdm(total=total, desc=desc, unit=unit, disable=not enabled, dynamic_ncols=True, leave=False,
                mininterval=0.5, bar_format="{l_bar}{bar}| {n:.0f}/{total:.0f} {unit} [{elapsed}<{remaining}]")
