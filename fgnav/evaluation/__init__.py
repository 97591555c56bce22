"""Evaluation against a reference: alignment and differences (:mod:`.errors`), thesis-style statistics and the
``metrics.json`` contract (:mod:`.metrics`), innovation consistency per measurement kind (:mod:`.innovations`),
Markdown tables (:mod:`.tables`) and figures (:mod:`.plots`).

Only this package imports matplotlib (lazily, where a figure is drawn: :mod:`.drawing`).
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from .. import schema as S
from ..config import EvaluationConfig
from ..io.solution import read_reference_file, solution_from_csv
from ..outfolder import abort, begin, commit
from ..types import Dataset
from ..util import atomic_write_text
from .drawing import FigureDrawing, start_figures
from .errors import ERROR_COLUMNS, EvaluationWarning, compute_errors, interpolate_truth, resample_indices
from .pairing import check_heading_units, check_height_units, check_overlap
from .innovations import ConsistencyWarning, innovation_consistency
from .metrics import evaluate, evaluate_with_errors, solution_errors, write_metrics_json
from .raw_gnss import evaluate_raw_gnss, raw_gnss_row
from .tables import (
    comparison_table_markdown,
    consistency_comparison_markdown,
    consistency_table_markdown,
    error_table_markdown,
    innovation_table_markdown,
    outage_table_markdown,
    section_table_markdown,
)


def make_figures(solutions, dataset: Dataset, metrics, out_dir) -> list[Path]:
    """See :func:`fgnav.evaluation.plots.make_figures`; drawn by helper processes where the platform forks
    (:mod:`.drawing`: matplotlib loads only where a figure is drawn). Returns the PNG paths when all are written."""
    return start_figures(solutions, dataset, metrics, out_dir).wait()


def evaluate_files(solution_path: str | Path, reference_path: str | Path, out_dir: str | Path | None = None,
                   eval_cfg: EvaluationConfig | None = None) -> dict:
    """``fgnav evaluate SOLUTION REFERENCE``: metrics of a solution CSV against a reference CSV.

    The reference is a solution CSV or a truth CSV in fgnav's schema, at the same point as the solution (no lever
    arm is applied); sections other than ``all``/``converged`` are not known here. With ``out_dir`` the folder
    receives ``metrics.json`` and ``table.md`` (staged and committed whole; never into a run's folder). Bad files, and a solution with no epoch inside the
    reference's time span, raise :class:`fgnav.schema.InputError`.
    """
    solution = solution_from_csv(solution_path)
    truth = read_reference_file(reference_path)
    t_sol = solution.traj[S.T].to_numpy(float)
    t_ref = truth[S.T].to_numpy(float)
    if not ((t_sol >= t_ref[0]) & (t_sol <= t_ref[-1])).any():
        raise S.InputError(f"no epoch ({t_sol[0]:.3f} .. {t_sol[-1]:.3f} s) inside the reference's time span "
                         f"({t_ref[0]:.3f} .. {t_ref[-1]:.3f} s, {reference_path}): different clocks or files?",
                         str(solution_path), S.T)
    check_overlap(t_sol, t_ref, str(solution_path))
    check_heading_units(solution.traj, truth, str(solution_path), str(reference_path))
    check_height_units(t_sol, solution.traj[S.H].to_numpy(float), truth, str(solution_path), str(reference_path))
    empty_imu = pd.DataFrame({c: pd.Series(dtype=float) for c in S.IMU_REQUIRED})
    empty_gnss = pd.DataFrame({c: pd.Series(dtype=float) for c in S.GNSS_REQUIRED})
    data = Dataset(name=Path(reference_path).stem, imu=empty_imu, gnss=empty_gnss, truth=truth,
                   t_display0_s=float(truth[S.T].iloc[0]))
    metrics = evaluate(solution, data, eval_cfg or EvaluationConfig())
    metrics["solution_file"] = str(solution_path)
    metrics["reference_file"] = str(reference_path)
    if out_dir is not None:
        _write_evaluation(Path(out_dir), metrics)
    return metrics


def _write_evaluation(out: Path, metrics: dict) -> Path:
    """``table.md`` and ``metrics.json`` staged and committed as one result folder (:mod:`fgnav.outfolder`):
    a folder holding a run's results, or files no fgnav command wrote, is refused."""
    st = begin(out, "evaluate")
    try:
        metrics["run_id"] = st.run_id
        atomic_write_text(st.path / "table.md", section_table_markdown(metrics) + "\n")
        write_metrics_json(st.path / "metrics.json", metrics)
    except BaseException:
        abort(st)
        raise
    return commit(st)


__all__ = [
    "ERROR_COLUMNS", "EvaluationWarning", "compute_errors", "interpolate_truth", "resample_indices", "evaluate",
    "evaluate_with_errors", "solution_errors", "write_metrics_json", "evaluate_raw_gnss", "raw_gnss_row",
    "make_figures", "start_figures", "FigureDrawing", "evaluate_files", "comparison_table_markdown",
    "consistency_comparison_markdown", "innovation_consistency", "innovation_table_markdown", "ConsistencyWarning",
    "consistency_table_markdown", "error_table_markdown", "outage_table_markdown", "section_table_markdown",
]
