"""config -> loaded data -> backend -> Solution -> evaluation -> files.

:func:`run` is the Python API behind ``fgnav run``. Every run writes into its output folder:
``solution.csv``, ``config.toml`` (the resolved configuration), ``metrics.json``, ``table.md``, ``figures/*.png``
and a manifest (``.fgnav-manifest.json``). The files are written into a hidden staging folder beside the target
and committed into place when complete (:mod:`fgnav.outfolder`): concurrent runs cannot mix files, ``overwrite``
replaces exactly the files of the earlier run, and a folder holding other files is refused. A run stopped by
SIGINT/SIGTERM writes the results so far with ``"partial": true`` in ``metrics.json`` (and a note at the top of
``table.md``); stopped before its backend began, it writes no results. ``metrics.json`` marks a finished run and
carries the same ``run_id`` as the manifest and the first line of ``config.toml``.
"""

from __future__ import annotations

import datetime as _dt
import logging
from dataclasses import dataclass, replace
from pathlib import Path

from . import heap, timing
from . import schema as S
from .backends import BACKEND_NAMES, get_backend
from .backends.time_offset import calibrate_time_offset
from .catalog import REPO_CONFIGS, config_folders
from .config import Config, ConfigError, load_config, resolved_toml
from .datasets import load_dataset
from .evaluation import (evaluate_raw_gnss, evaluate_with_errors, section_table_markdown, start_figures,
                         write_metrics_json)
from .io.solution import write_solution
from .io.tracks import write_tracks
from .preprocess.apply import prepare
from .runctl import install_stop_handlers, stop_requested
from .types import Dataset, Solution
from .outfolder import Staging, safe_name, staged
from .util import atomic_write_text

log = logging.getLogger(__name__)

#: the configs shipped with the package (package data; the repository's top-level configs/ points here)
DEFAULT_DATASET = "hguide-hill"


def resolve_config_path(name_or_path: str | None) -> Path | None:
    """A config path from a path or a dataset name (``hguide-hill`` -> ``configs/hguide-hill.toml``)."""
    if name_or_path is None:
        name_or_path = DEFAULT_DATASET
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"config file {p} does not exist")
        return p
    for folder in config_folders():
        cand = folder / f"{name_or_path}.toml"
        if cand.is_file():
            return cand
    raise ConfigError(f"no config named {name_or_path!r} (looked for {name_or_path}.toml in ./configs and "
                      f"{REPO_CONFIGS}); run 'fgnav datasets' for the list")


def get_config(name_or_path: str | None, backend: str | None = None) -> Config:
    """Load a config by path or dataset name, optionally overriding the backend."""
    cfg = load_config(resolve_config_path(name_or_path))
    if backend is not None:
        if backend not in BACKEND_NAMES:
            raise ConfigError(f"unknown backend {backend!r}; choose one of {list(BACKEND_NAMES)}")
        cfg = replace(cfg, backend=backend)
    return cfg


@dataclass
class RunResult:
    """What :func:`run` returns: the solution, its metrics and where the files are."""

    config: Config
    dataset: Dataset
    solution: Solution
    metrics: dict
    out_dir: Path | None
    files: list[Path]
    #: metrics of the raw GNSS fixes on the same data (the raw-GNSS row of the tables)
    gnss_metrics: dict | None = None


def default_out_dir(cfg: Config) -> Path:
    """``runs/<dataset>-<backend>-<time>``; the dataset name is made one safe path component (never outside
    ``runs/``)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path("runs") / f"{safe_name(cfg.dataset.name)}-{cfg.backend}-{stamp}"
    out, n = base, 1
    while out.exists():  # two runs in one second get distinct folders
        n += 1
        out = base.with_name(f"{base.name}-{n}")
    return out


def run(cfg: Config, out_dir: Path | str | None = None, progress: bool = True, figures: bool | None = None,
        overwrite: bool = False, data: Dataset | None = None) -> RunResult:
    """Run ``cfg.backend`` on ``cfg.dataset``, evaluate against the truth, write the results to ``out_dir``.

    ``out_dir=None`` writes nothing (Python API use); ``data`` reuses an already loaded dataset.
    """
    # the stop handlers cover writing, loading, the backend and evaluation: a first SIGINT/SIGTERM never kills the
    # process half-way through a file (a second one aborts, and the staging folder is removed)
    timing.reset(keep=("import",))
    with install_stop_handlers():
        return staged(out_dir, "run", overwrite, lambda st: _run_into(cfg, st, progress, figures, data))


def _run_into(cfg: Config, staging: Staging | None, progress: bool, figures: bool | None,
              data: Dataset | None) -> RunResult:
    """The body of :func:`run`: files go into the staging folder (``staging=None``: no files)."""
    out_dir = None if staging is None else staging.path
    if out_dir is not None:
        atomic_write_text(out_dir / "config.toml", f"# fgnav run {staging.run_id}\n" + resolved_toml(cfg))
    if data is None:
        with timing.stage("read"):
            data = load_dataset(cfg.dataset)
        heap.release()     # the readers' temporaries (each stage's below too: fgnav.heap)
    with timing.stage("preprocess"):
        data, preprocess_info = prepare(data, cfg)
    if stop_requested():
        raise KeyboardInterrupt  # stopped before the backend began: there are no results to keep
    with timing.stage("time offset"):
        data_est, offset = calibrate_time_offset(data, cfg, cfg.backend)
    with timing.stage("estimate"):
        solution = get_backend(cfg.backend)(data_est, cfg, progress)
    solution.info["gnss_time_offset"] = offset.as_info()
    del data_est
    heap.release()
    partial = solution.run_info.partial
    with timing.stage("evaluate"):
        metrics, errors = evaluate_with_errors(solution, data, cfg.evaluation)
        metrics["partial"] = partial
        if partial:
            t = solution.traj[S.T].to_numpy(float)
            metrics["partial_t_end_s"] = float(t[-1]) if t.size else None
        metrics["preprocess"] = preprocess_info
        if staging is not None:
            metrics["run_id"] = staging.run_id
        gnss_metrics = metrics if cfg.backend == "gnss" else evaluate_raw_gnss(data, cfg, solution)
    heap.release()
    files: list[Path] = []
    if out_dir is not None:
        files = _write_run_files(out_dir, solution, data, metrics, gnss_metrics,
                                 figures if figures is not None else cfg.evaluation.figures,
                                 cfg.evaluation.solution_format, errors)
    return RunResult(cfg, data, solution, metrics, out_dir, files, gnss_metrics)


def _write_run_files(out_dir: Path, solution: Solution, data: Dataset, metrics: dict, gnss_metrics: dict,
                     figures: bool, fmt: str = "csv", errors=None) -> list[Path]:
    """solution files (``fmt``: csv or parquet), tracks, table.md, figures, and metrics.json last (it marks a
    finished run); returns the paths. The figures are drawn by helper processes while the solution files are
    written (:func:`fgnav.evaluation.start_figures`; ``errors``: the evaluation's difference frame, plotted as it
    is); the stage ``figures`` is the wait for them after writing."""
    files = [out_dir / "config.toml"]
    drawing = (start_figures(solution, data, metrics, out_dir / "figures", errors=[errors]) if figures
               else None)
    try:
        with timing.stage("write"):
            files += _write_solution_files(out_dir, solution, metrics, gnss_metrics, fmt)
        if drawing is not None:
            with timing.stage("figures"):
                files += drawing.wait()
    finally:
        if drawing is not None:
            drawing.cancel()   # after wait() there is nothing left to end; on an error the helpers stop here
    metrics["timing"] = {"stages_s": timing.snapshot(), "stages_cpu_s": timing.cpu_snapshot(),
                         "peak_rss_mb_after": timing.peak_snapshot()}
    write_metrics_json(out_dir / "metrics.json", metrics)
    files.append(out_dir / "metrics.json")
    return files


def _write_solution_files(out_dir: Path, solution: Solution, metrics: dict, gnss_metrics: dict,
                          fmt: str) -> list[Path]:
    """solution (and smoothed solution) file, tracks, table.md; returns the paths."""
    files = [write_solution(solution, out_dir, "solution", fmt)]
    files += write_tracks(solution.traj, out_dir)  # solution.nav (KF-GINS) and solution.tum
    if solution.smoothed is not None:
        files.append(write_solution(solution.smoothed, out_dir, "solution_smoothed", fmt))
    note = (f"**Partial results**: the run was stopped by a signal; the solution ends at t = "
            f"{metrics['partial_t_end_s']} s.\n\n" if metrics["partial"] else "")
    atomic_write_text(out_dir / "table.md", note + section_table_markdown(metrics) + "\n\n## Raw GNSS\n\n"
                      + section_table_markdown(gnss_metrics))
    files.append(out_dir / "table.md")
    return files
