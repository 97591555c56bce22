"""Statistics of the differences solution − reference, as the thesis tables give them, and ``metrics.json``.

Per quantity: mean, standard deviation and RMS over the epochs of a section. The standard deviation is the
population one (ddof = 0), so that RMS² = mean² + std² exactly, as in thesis Table 5-4 (e.g. latitude
0.055 / 0.273 / 0.279 m). Horizontal error = hypot(north, east): RMS, 50th and 95th percentile (linear
interpolation between order statistics, :func:`numpy.percentile`) and maximum; 3-D RMS = sqrt(mean(n² + e² + u²)).

Sections: ``all`` (every evaluated epoch), ``converged`` (from ``alignment_time_s`` +
``evaluation.converged_after_alignment_s`` to the end), the dataset's own sections (``Dataset.sections``, data
clock like ``Dataset.outages``) and the configured ``evaluation.sections`` (display clock: seconds from
``Dataset.t_display0_s``; they override a dataset section of the same name). Section bounds are inclusive.

GNSS outages (``Dataset.outages``, data clock, [t_start, t_end)) are evaluated at every solution epoch, not on the
resampled grid, so that the maximum horizontal error at the end of an outage is not missed.

Consistency, where the solution has sigmas: ``rms(error / sigma)`` per quantity (≈ 1 for a consistent filter) and
the average normalised estimation error squared per degree of freedom for position, velocity and attitude,
mean over epochs of (1/3) Σ_i (e_i / σ_i)² (diagonal covariance; ≈ 1 when consistent).

All times in ``metrics.json`` are on the data clock (``t_s``); ``t_display0_s`` converts to the display clock.
Quantities that cannot be evaluated have ``null`` statistics (the keys are always present).
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from .. import schema as S
from ..config import EvaluationConfig
from ..types import Dataset, Solution
from ..util import json_clean, write_json
from .innovations import imu_noise_message, innovation_consistency, warn_inconsistent
from .errors import (
    ATT_ERR,
    ERROR_COLUMNS,
    POS_ERR,
    SIGMA_OF,
    VEL_ERR,
    EvaluationWarning,
    compute_errors,
    evaluation_rows,
    resample_indices,
)

ALL, CONVERGED = "all", "converged"
#: NEES groups: name -> difference columns
NEES_GROUPS = {"position": POS_ERR, "velocity": VEL_ERR, "attitude": ATT_ERR}


def _finite(x) -> np.ndarray:
    x = np.asarray(x, float)
    return x[np.isfinite(x)]


def _num(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def quantity_stats(x) -> dict:
    """``{mean, std, rms}`` of the finite values of ``x`` (std with ddof = 0); ``None`` values if none."""
    v = _finite(x)
    if v.size == 0:
        return {"mean": None, "std": None, "rms": None}
    return {"mean": float(np.mean(v)), "std": float(np.std(v)), "rms": float(np.sqrt(np.mean(v * v)))}


def horizontal_stats(north_m, east_m) -> dict:
    """``{rms, p50, p95, max}`` [m] of the horizontal error hypot(north, east) over epochs where both exist."""
    h = _finite(np.hypot(np.asarray(north_m, float), np.asarray(east_m, float)))
    if h.size == 0:
        return {"rms": None, "p50": None, "p95": None, "max": None}
    p50, p95 = np.percentile(h, [50.0, 95.0])
    return {"rms": float(np.sqrt(np.mean(h * h))), "p50": float(p50), "p95": float(p95), "max": float(h.max())}


def section_metrics(err: pd.DataFrame) -> dict:
    """Statistics of one section of an error frame (:func:`fgnav.evaluation.errors.compute_errors`)."""
    out: dict = {c: quantity_stats(err[c]) for c in ERROR_COLUMNS}
    out["horizontal_m"] = horizontal_stats(err["north_m"], err["east_m"])
    e3 = err[POS_ERR].to_numpy(float)
    e3 = e3[np.isfinite(e3).all(axis=1)]
    out["rms_3d_m"] = float(np.sqrt(np.mean(np.sum(e3 * e3, axis=1)))) if len(e3) else None
    t = err[S.T].to_numpy(float)
    out["n_epochs"] = int(t.size)
    out["t_start_s"] = float(t[0]) if t.size else None
    out["t_end_s"] = float(t[-1]) if t.size else None
    return out


def consistency_metrics(err: pd.DataFrame) -> dict:
    """``rms(error/sigma)`` per quantity and NEES per degree of freedom per group, where sigmas exist."""
    rms_norm = {}
    for c in ERROR_COLUMNS:
        sig = err[SIGMA_OF[c]].to_numpy(float)
        e = err[c].to_numpy(float)
        ok = np.isfinite(e) & np.isfinite(sig) & (sig > 0)
        rms_norm[c] = float(np.sqrt(np.mean((e[ok] / sig[ok]) ** 2))) if ok.any() else None
    nees = {}
    n_used = {}
    for g, cols in NEES_GROUPS.items():
        e = err[cols].to_numpy(float)
        sig = err[[SIGMA_OF[c] for c in cols]].to_numpy(float)
        ok = np.isfinite(e).all(axis=1) & np.isfinite(sig).all(axis=1) & (sig > 0).all(axis=1)
        # NEES per dof with a diagonal covariance: (1/3) Σ_i (e_i/σ_i)², averaged over epochs
        nees[g] = float(np.mean(np.sum((e[ok] / sig[ok]) ** 2, axis=1)) / len(cols)) if ok.any() else None
        n_used[g] = int(ok.sum())
    return {"rms_normalized": rms_norm, "nees_per_dof": nees, "n_epochs": n_used}


def outage_metrics(err: pd.DataFrame, outages) -> dict | None:
    """Maximum horizontal error inside each outage [t_start, t_end) and mean / RMS / worst over outages.

    Returns None without outages. An outage without evaluated epochs has ``max_horizontal_m`` None and is
    left out of the summary.
    """
    if not outages:
        return None
    t = err[S.T].to_numpy(float)
    h = np.hypot(err["north_m"].to_numpy(float), err["east_m"].to_numpy(float))
    up = err["up_m"].to_numpy(float)
    per = []
    for t0, t1 in outages:
        sel = (t >= t0) & (t < t1) & np.isfinite(h)
        item = {"t_start_s": float(t0), "t_end_s": float(t1), "duration_s": float(t1 - t0),
                "n_epochs": int(sel.sum()), "max_horizontal_m": None, "max_abs_up_m": None}
        if sel.any():
            item["max_horizontal_m"] = float(h[sel].max())
            u = _finite(up[sel])
            item["max_abs_up_m"] = float(np.abs(u).max()) if u.size else None
        per.append(item)
    m = np.array([p["max_horizontal_m"] for p in per if p["max_horizontal_m"] is not None], float)
    return {
        "count": len(per),
        "n_evaluated": int(m.size),
        "per_outage": per,
        "mean_max_horizontal_m": float(m.mean()) if m.size else None,
        "rms_max_horizontal_m": float(np.sqrt(np.mean(m * m))) if m.size else None,
        "worst_max_horizontal_m": float(m.max()) if m.size else None,
    }


def section_bounds(dataset: Dataset, eval_cfg: EvaluationConfig, alignment_time_s: float,
                   t_first_s: float, t_last_s: float) -> dict[str, tuple[float, float]]:
    """Absolute (data clock) bounds of every section: ``all``, ``converged``, the dataset's, the config's."""
    t_align = alignment_time_s if np.isfinite(alignment_time_s) else t_first_s
    bounds = {ALL: (t_first_s, t_last_s),
              CONVERGED: (t_align + eval_cfg.converged_after_alignment_s, t_last_s)}
    for name, (t0, t1) in (dataset.sections or {}).items():
        bounds[name] = (float(t0), float(t1))
    for sec in eval_cfg.sections:
        bounds[sec.name] = (dataset.t_display0_s + sec.t_start_s, dataset.t_display0_s + sec.t_end_s)
    return bounds


def metrics_from_errors(err: pd.DataFrame, bounds: dict[str, tuple[float, float]], outages=(),
                        err_outage: pd.DataFrame | None = None) -> dict:
    """``errors``, ``consistency`` and ``outages`` parts of ``metrics.json`` from an error frame.

    Parameters
    ----------
    err : error frame at the evaluation epochs (already resampled)
    bounds : section name -> (t_start_s, t_end_s), data clock, inclusive
    outages : list of (t_start_s, t_end_s)
    err_outage : error frame at every solution epoch for the outage maxima (default ``err``)
    """
    t = err[S.T].to_numpy(float)
    errors, consistency = {}, {}
    for name, (t0, t1) in bounds.items():
        sub = err if name == ALL else err.loc[(t >= t0) & (t <= t1)]
        errors[name] = section_metrics(sub)
        consistency[name] = consistency_metrics(sub)
        if name != ALL and len(sub) == 0 and len(err):
            warnings.warn(f"section {name!r} [{t0:.3f}, {t1:.3f}] s (data clock) holds no evaluated epoch",
                          EvaluationWarning, stacklevel=2)
    out = {"errors": errors, "consistency": consistency}
    om = outage_metrics(err if err_outage is None else err_outage, list(outages))
    if om is not None:
        out["outages"] = om
    return out


def solution_errors(solution: Solution, dataset: Dataset, eval_cfg: EvaluationConfig | None = None,
                    resample: bool = True, rows: np.ndarray | None = None) -> pd.DataFrame:
    """Error frame of ``solution`` against ``dataset.truth`` at the point the solution describes.

    ``solution.info["point"] == "antenna"`` (the ``gnss`` baseline) moves the reference to the antenna with
    ``dataset.lever_arm_b_m``; otherwise the IMU is evaluated. With ``resample`` the epochs nearest to the
    ``eval_cfg.rate_hz`` grid are kept. ``rows``: only these solution rows (indices) are evaluated.
    """
    eval_cfg = eval_cfg or EvaluationConfig()
    if dataset.truth is None:
        raise ValueError(f"dataset {dataset.name!r} has no reference trajectory")
    traj = solution.traj if rows is None else solution.traj.iloc[rows]
    return compute_errors(traj, dataset.truth, truth_lever_arm_b_m=dataset.truth_lever_arm_b_m,
                          point=solution.run_info.point, antenna_lever_arm_b_m=dataset.lever_arm_b_m,
                          rate_hz=eval_cfg.rate_hz if resample else 0.0)


def _data_duration_s(solution: Solution, dataset: Dataset) -> float:
    for df in (dataset.imu, dataset.gnss, solution.traj):
        if df is not None and len(df) > 1:
            t = df[S.T].to_numpy(float)
            return float(t[-1] - t[0])
    return 0.0


def _needed_errors(solution: Solution, dataset: Dataset, eval_cfg: EvaluationConfig
                   ) -> tuple[pd.DataFrame, np.ndarray | None]:
    """(error frame of every evaluated epoch the metrics use, positions of the resampled epochs in it or None
    without resampling): only those epochs are evaluated (:func:`fgnav.evaluation.errors.evaluation_rows`),
    as if every epoch were evaluated then resampled (outage maxima: every epoch inside an outage)."""
    plan = evaluation_rows(solution.traj[S.T].to_numpy(float), dataset.truth, eval_cfg.rate_hz, dataset.outages)
    if plan is not None:
        err = solution_errors(solution, dataset, eval_cfg, resample=False, rows=plan[0])
        if len(err) == len(plan[0]):
            return err, plan[1]
    err = solution_errors(solution, dataset, eval_cfg, resample=False)
    rate = eval_cfg.rate_hz
    return err, (resample_indices(err[S.T].to_numpy(float), rate) if rate > 0 else None)


def evaluate_with_errors(solution: Solution, dataset: Dataset, eval_cfg: EvaluationConfig | None = None
                         ) -> tuple[dict, pd.DataFrame | None]:
    """:func:`evaluate` that also returns the resampled error frame (None without a reference)."""
    eval_cfg = eval_cfg or EvaluationConfig()
    t_sol = solution.traj[S.T].to_numpy(float)
    head = {
        "dataset": dataset.name,
        "backend": solution.backend,
        "data_duration_s": _data_duration_s(solution, dataset),
        "wall_time_s": _num(solution.wall_time_s),
        "alignment_time_s": _num(solution.alignment_time_s),
        "t_display0_s": float(dataset.t_display0_s),
        "reference_point": solution.run_info.point,
        "evaluation_rate_hz": float(eval_cfg.rate_hz),
        "n_solution_epochs": int(t_sol.size),
        "run": solution.run_info.summary_json(),
        "innovation_consistency": innovation_consistency(solution.innovations),
    }
    scale = solution.run_info.imu_noise_scale
    msg = imu_noise_message(scale.final, scale.max)
    if msg is not None:
        head["innovation_consistency"].setdefault("messages", []).append(msg)
    warn_inconsistent(head["innovation_consistency"], f"{solution.backend} on {dataset.name}")
    if dataset.truth is None or len(dataset.truth) < 2 or t_sol.size == 0:
        warnings.warn(f"dataset {dataset.name!r}: no reference trajectory (or empty solution), nothing to "
                      f"evaluate", EvaluationWarning, stacklevel=2)
        empty = pd.DataFrame({c: pd.Series(dtype=float) for c in [S.T, *ERROR_COLUMNS, *SIGMA_OF.values()]})
        t0 = float(t_sol[0]) if t_sol.size else float("nan")
        t1 = float(t_sol[-1]) if t_sol.size else float("nan")
        bounds = section_bounds(dataset, eval_cfg, solution.alignment_time_s, t0, t1)
        body = metrics_from_errors(empty, bounds, dataset.outages)
        head["reference_point"] = None
        head["sections"] = {k: {"t_start_s": v[0], "t_end_s": v[1]} for k, v in bounds.items()}
        return json_clean({**head, **body}), None
    err_needed, pick = _needed_errors(solution, dataset, eval_cfg)
    head["reference_point"] = err_needed.attrs.get("point", head["reference_point"])
    err = err_needed
    if pick is not None:
        err = err_needed.iloc[pick].reset_index(drop=True)
        err.attrs.update(err_needed.attrs)
    te = err[S.T].to_numpy(float)
    t0, t1 = (float(te[0]), float(te[-1])) if te.size else (float(t_sol[0]), float(t_sol[-1]))
    bounds = section_bounds(dataset, eval_cfg, solution.alignment_time_s, t0, t1)
    body = metrics_from_errors(err, bounds, dataset.outages, err_outage=err_needed)
    head["sections"] = {k: {"t_start_s": v[0], "t_end_s": v[1]} for k, v in bounds.items()}
    return json_clean({**head, **body}), err


def evaluate(solution: Solution, dataset: Dataset, eval_cfg: EvaluationConfig | None = None) -> dict:
    """The ``metrics.json`` dict of one solution against the dataset's reference.

    Top-level keys: ``dataset``, ``backend``, ``data_duration_s``, ``wall_time_s``, ``alignment_time_s``,
    ``t_display0_s``, ``reference_point``, ``evaluation_rate_hz``, ``n_solution_epochs``, ``sections``
    (name -> data-clock bounds), ``errors`` (section -> quantity -> ``{mean, std, rms}`` plus
    ``horizontal_m`` ``{rms, p50, p95, max}``, ``rms_3d_m``, ``n_epochs``, ``t_start_s``, ``t_end_s``),
    ``consistency`` (section -> ``rms_normalized``, ``nees_per_dof``, ``n_epochs``) and, when the dataset has
    GNSS outages, ``outages`` (``count``, ``n_evaluated``, ``per_outage`` list of ``{t_start_s, t_end_s,
    duration_s, n_epochs, max_horizontal_m, max_abs_up_m}``, ``mean_max_horizontal_m``,
    ``rms_max_horizontal_m``, ``worst_max_horizontal_m``), and ``run``: the solution's typed metadata
    (:meth:`fgnav.results.RunInfo.summary_json`: ``counts``, ``timing``, ``alignment``, ``installation``,
    ``reinitialisations``, ``divergences``, ``invalid_rows`` ...), ``innovation_consistency`` (measurement kind ->
    NIS per dof, rms of the normalised innovations, suggested sigma scale, verdict, and ``messages``:
    :func:`fgnav.evaluation.innovations.innovation_consistency`). NaN never appears: missing values are None.
    """
    return evaluate_with_errors(solution, dataset, eval_cfg)[0]


def write_metrics_json(path, metrics: dict):
    """The one writer of ``metrics.json`` (``fgnav run``, each row of ``fgnav compare``, ``fgnav evaluate``):
    ``metrics`` as strict JSON, atomically. Returns the path."""
    return write_json(path, metrics)


__all__ = [
    "ALL", "CONVERGED", "NEES_GROUPS", "quantity_stats", "horizontal_stats", "section_metrics",
    "consistency_metrics", "outage_metrics", "section_bounds", "metrics_from_errors", "solution_errors",
    "evaluate", "evaluate_with_errors", "write_metrics_json",
]
