"""``fgnav sweep``: run a campaign's tasks on the engine, resumably, and write the table and the report.

Resuming: a task whose folder ``<out>/tasks/<task_id>`` holds ``task.json`` is finished and skipped; failed and
missing tasks are (re)run. The table ``<out>/campaign.parquet|csv`` lists every task of the spec (status ``ok``,
``failed`` or ``pending``) and is rewritten atomically after each completed task, so a crash loses at most the
rows of the tasks then running. One campaign at a time per folder: a starting campaign removes the temporary
folders a dead one left.
"""

from __future__ import annotations

import shutil
import sys
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path

from ..util import atomic_write_text
from .engine import EngineOptions, dashboard_link, dask_client, run_tasks, write_table
from .spec import CampaignSpec, Task
from .tasks import finished_row, run_task


@dataclass
class SweepResult:
    """What :func:`run_sweep` returns: one row per task (spec order) and the files written."""

    out_dir: Path
    rows: list[dict]
    n_skipped: int = 0
    n_run: int = 0
    files: list[Path] = field(default_factory=list)

    @property
    def failed(self) -> list[dict]:
        return [r for r in self.rows if r.get("status") != "ok"]


def _pending_row(task: Task) -> dict:
    return {**task.as_row(), "status": "pending", "error": None}


def run_campaign_tasks(tasks: tuple[Task, ...], out_dir: Path, opts: EngineOptions, fn=run_task,
                       report=None) -> SweepResult:
    """Run the unfinished ``tasks`` with ``fn(task, out_dir)`` on the engine; write table (+ report) as rows come.

    ``report(rows, out_dir) -> list[Path]`` writes the campaign report at the end (also after an interrupt).
    """
    out_dir = Path(out_dir)
    (out_dir / "tasks").mkdir(parents=True, exist_ok=True)
    for stale in (out_dir / "tasks").glob(".*.tmp-*"):  # folders of tasks that were running when a campaign died
        shutil.rmtree(stale, ignore_errors=True)
    rows: dict[str, dict] = {}
    todo = []
    for t in tasks:
        done = finished_row(out_dir, t)
        rows[t.task_id] = done if done is not None else _pending_row(t)
        if done is None:
            todo.append(t)
    res = SweepResult(out_dir, [], n_skipped=len(tasks) - len(todo), n_run=len(todo))
    by_id = {t.task_id: t for t in tasks}

    def on_row(task_id: str, row: dict) -> None:
        rows[task_id] = {**by_id[task_id].as_row(), **row} if row.get("task_id") is None else row
        write_table(list(rows.values()), out_dir)

    try:
        if todo:
            with dask_client(opts) as client:
                link = dashboard_link(client)
                if link and opts.progress:
                    print(f"dask dashboard: {link}", file=sys.stderr)
                run_tasks(client, fn, ((t.task_id, (t, str(out_dir))) for t in todo), on_row, opts.progress)
    finally:
        for t in todo:  # a task may have finished on its worker after the client stopped listening (Ctrl-C)
            if rows[t.task_id].get("status") == "pending":
                rows[t.task_id] = finished_row(out_dir, t) or rows[t.task_id]
        res.rows = list(rows.values())
        res.files = list(write_table(res.rows, out_dir))
        if report is not None:
            res.files += report(res.rows, out_dir)
    return res


def run_sweep(spec: CampaignSpec, out_dir: str | Path, opts: EngineOptions = EngineOptions()) -> SweepResult:
    """Run a sweep campaign: every task of ``spec`` (skipping finished ones), the table and the HTML report."""
    from .report import write_sweep_report

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    if spec.source and Path(spec.source).is_file():
        atomic_write_text(out_dir / "spec.toml", Path(spec.source).read_text(encoding="utf-8"))
    return run_campaign_tasks(spec.tasks, out_dir, opts, fn=run_task,
                              report=partial(write_sweep_report, title=f"fgnav campaign — {spec.name}"))
