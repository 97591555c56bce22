"""The distributed engine: dask.distributed — an embedded ``LocalCluster`` (worker processes, one thread each,
sized to the machine) or any running scheduler by address — and the campaign table.

:func:`run_tasks` submits one future per task, shows a tqdm bar over tasks and hands each row to a callback as it
completes; a task whose worker died (``KilledWorker``, a lost connection) becomes a failed row like any other.
The workers must see the same file system as the client (result folders are written by the workers).
"""

from __future__ import annotations

import io
import json
import logging
import os
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable

import pandas as pd

from ..util import atomic_write_bytes, atomic_write_text

TABLE_STEM = "campaign"


@dataclass(frozen=True)
class EngineOptions:
    """Where tasks run: ``scheduler`` address (None: an embedded LocalCluster of ``workers`` processes,
    default one per CPU), and whether to show the progress bar."""

    scheduler: str | None = None
    workers: int | None = None
    progress: bool = True


@contextmanager
def dask_client(opts: EngineOptions):
    """A connected ``distributed.Client``; the embedded cluster (if any) is closed on exit."""
    # deferred: dask is only needed by the campaign commands (``fgnav --help`` must not import it)
    from distributed import Client, LocalCluster

    # the scheduler and nannies log every connection at INFO (set on import); the campaign prints its own summary
    logging.getLogger("distributed").setLevel(logging.WARNING)
    if opts.scheduler:
        client = Client(opts.scheduler, timeout="20s")
        try:
            yield client
        finally:
            client.close()
        return
    n = opts.workers or os.cpu_count() or 1
    # processes, not threads: the backends hold the GIL (numba/gtsam sections aside) and install signal handlers
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=":0",
                      silence_logs=40) as cluster, Client(cluster) as client:
        yield client


def dashboard_link(client) -> str | None:
    """The dashboard URL when the scheduler runs one (it needs bokeh), else None."""
    try:
        if "dashboard" not in client.scheduler_info().get("services", {}):
            return None
        return client.dashboard_link or None
    except Exception:  # a scheduler that does not answer the question: nothing to print
        return None


def run_tasks(client, fn: Callable, items: Iterable[tuple[str, tuple]], on_row: Callable[[str, dict], None],
              progress: bool = True) -> None:
    """Submit ``fn(*args)`` for every ``(key, args)`` and call ``on_row(key, row)`` as each finishes.

    A KeyboardInterrupt cancels what has not finished and propagates (rows already handed over stay written).
    """
    from distributed import as_completed
    from tqdm import tqdm

    futures = {}
    for key, args in items:
        futures[client.submit(fn, *args, key=f"fgnav-{key}-{os.getpid()}", pure=False)] = key
    bar = tqdm(total=len(futures), desc="tasks", unit="task", disable=not progress)
    try:
        for fut in as_completed(futures):
            key = futures[fut]
            try:
                row = fut.result()
            except Exception as e:  # the worker died or the task could not be unpickled: a failed row
                row = {"status": "failed", "error": f"{type(e).__name__}: {' '.join(str(e).split())}"}
            on_row(key, row)
            bar.update(1)
    except KeyboardInterrupt:
        client.cancel(list(futures))
        raise
    finally:
        bar.close()


def _cell(v):
    """Table cells: scalars as they are, anything else as JSON text (Parquet needs one type per column)."""
    if v is None or isinstance(v, (bool, int, float, str)):
        return v
    return json.dumps(v)


def write_table(rows: list[dict], out_dir: Path, stem: str = TABLE_STEM) -> tuple[Path, Path]:
    """``<stem>.parquet`` and ``<stem>.csv`` (one row per task), each written atomically."""
    df = pd.DataFrame([{k: _cell(v) for k, v in r.items()} for r in rows])
    for c in df.columns:  # mixed-type object columns (e.g. an override that is a number in one row) -> text
        if df[c].dtype == object and df[c].dropna().map(type).nunique() > 1:
            df[c] = df[c].map(lambda v: None if v is None else str(v))
    buf = io.BytesIO()
    df.to_parquet(buf, engine="pyarrow", index=False)
    pq = atomic_write_bytes(Path(out_dir) / f"{stem}.parquet", buf.getvalue())
    csv = atomic_write_text(Path(out_dir) / f"{stem}.csv", df.to_csv(index=False))
    return pq, csv
