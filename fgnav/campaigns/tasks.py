"""One campaign task on a worker: a pipeline run into its own result folder, written atomically.

The run writes into ``<out>/tasks/.<task_id>.tmp-<pid>`` and the folder is renamed to ``<out>/tasks/<task_id>``
only when complete (``task.json`` last inside it), so a crash or Ctrl-C never leaves a folder that looks finished.
A failure is recorded as ``<out>/tasks/<task_id>.failed.json`` (removed when a retry succeeds).
Every function here returns the task's table row; none raises for a failing run.
"""

from __future__ import annotations

import json
import os
import shutil
import time
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

from ..util import atomic_write_text, dumps_json
from .spec import Task, build_config

TASK_FILE = "task.json"
FAILED_SUFFIX = ".failed.json"
#: the converged-section quantities copied into the table: column -> (quantity, statistic)
METRIC_COLUMNS = {
    "horiz_rms_m": ("horizontal_m", "rms"), "horiz_p95_m": ("horizontal_m", "p95"),
    "up_rms_m": ("up_m", "rms"), "vel_north_rms_mps": ("vel_north_mps", "rms"),
    "vel_east_rms_mps": ("vel_east_mps", "rms"), "roll_rms_deg": ("roll_deg", "rms"),
    "pitch_rms_deg": ("pitch_deg", "rms"), "heading_rms_deg": ("heading_deg", "rms"),
}
SECTION = "converged"


@dataclass(frozen=True)
class TaskHooks:
    """Optional steps of a task (module-level functions, so that they pickle to the workers):
    ``data_factory(cfg) -> Dataset | None`` builds the data instead of the config's loader (None: the loader);
    ``after_run(result, folder) -> dict`` writes extra files into the (temporary) task folder and returns extra
    table columns."""

    data_factory: Callable | None = None
    after_run: Callable | None = None


def task_dir(out_dir: Path, task: Task) -> Path:
    return Path(out_dir) / "tasks" / task.task_id


def failed_file(out_dir: Path, task: Task) -> Path:
    return Path(out_dir) / "tasks" / f"{task.task_id}{FAILED_SUFFIX}"


def metric_columns(metrics: dict | None, prefix: str = "") -> dict:
    """The table's metric columns from a ``metrics.json`` dict (section ``converged``, else ``all``)."""
    if not metrics:
        return {}
    errors = metrics.get("errors", {})
    sec = errors.get(SECTION) or {}
    if not sec.get("n_epochs"):
        sec = errors.get("all") or {}
    out = {f"{prefix}{col}": (sec.get(q) or {}).get(stat) for col, (q, stat) in METRIC_COLUMNS.items()}
    nees = ((metrics.get("consistency") or {}).get(SECTION) or {}).get("nees_per_dof") or {}
    out.update({f"{prefix}nees_{g}_per_dof": nees.get(g) for g in ("position", "velocity", "attitude")})
    return out


def innovation_summary(innovations) -> dict:
    """Mean NIS per degree of freedom of the accepted GNSS innovations, per kind (≈ 1 when consistent)."""
    out = {}
    if innovations is None or len(innovations) == 0:
        return out
    acc = innovations[innovations["accepted"].astype(bool)]
    for kind, g in acc.groupby("kind"):
        z = g["normalized"].to_numpy(float)
        out[f"nis_{kind}_per_dof"] = float((z * z).mean()) if z.size else None
    return out


def _smoothed_metrics(res) -> dict | None:
    """Metrics of the smoothed trajectory of an incremental backend (isam2), None without one."""
    from ..evaluation import evaluate

    if res.solution.smoothed is None or res.dataset.truth is None:
        return None
    return evaluate(res.solution.smoothed, res.dataset, res.config.evaluation)


def run_task(task: Task, out_dir: str | Path, hooks: TaskHooks = TaskHooks()) -> dict:
    """Run one task into ``<out>/tasks/<task_id>`` and return its table row (``status`` ok / failed)."""
    from ..pipeline import run

    out_dir = Path(out_dir)
    final = task_dir(out_dir, task)
    row = {**task.as_row(), "status": "failed", "error": None, "n_warnings": 0, "reinitialisations": None,
           "wall_s": None, "backend_wall_s": None, "worker_pid": os.getpid()}
    tmp = final.parent / f".{task.task_id}.tmp-{os.getpid()}"
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            cfg = build_config(task)
            shutil.rmtree(tmp, ignore_errors=True)
            data = hooks.data_factory(cfg) if hooks.data_factory is not None else None
            res = run(cfg, out_dir=tmp, progress=False, data=data)
            smoothed = _smoothed_metrics(res)
            if hooks.after_run is not None:
                row.update(hooks.after_run(res, tmp))
        row.update(metric_columns(res.metrics), **metric_columns(smoothed, "smoothed_"))
        row.update(innovation_summary(res.solution.innovations))
        row.update(status="ok", n_warnings=len(caught), backend_wall_s=res.metrics.get("wall_time_s"),
                   reinitialisations=int(res.solution.info.get("reinitialisations", 0) or 0),
                   partial=bool(res.metrics.get("partial", False)))
        if smoothed is not None:
            atomic_write_text(tmp / "metrics_smoothed.json", dumps_json(smoothed))
        row["wall_s"] = time.perf_counter() - t0
        atomic_write_text(tmp / TASK_FILE, dumps_json(row))
        if final.exists():  # an earlier finished folder of the same task (never the case after skip) goes first
            shutil.rmtree(final)
        os.replace(tmp, final)
        failed_file(out_dir, task).unlink(missing_ok=True)
    except Exception as e:  # a failing task is reported in its row; it never stops the campaign
        shutil.rmtree(tmp, ignore_errors=True)
        row.update(status="failed", error=f"{type(e).__name__}: {' '.join(str(e).split())}",
                   wall_s=time.perf_counter() - t0)
        final.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(failed_file(out_dir, task), dumps_json({**row, "traceback": traceback.format_exc()}))
    return row


def finished_row(out_dir: Path, task: Task) -> dict | None:
    """The stored row of a finished task (its folder holds ``task.json``), else None."""
    p = task_dir(out_dir, task) / TASK_FILE
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
