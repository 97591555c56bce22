"""Figures of a run, written as 150 dpi PNG files (matplotlib's Agg canvas; nothing is ever shown).

:func:`make_figures` draws, for one or several solutions of the same dataset:

* ``trajectory.png`` — local east/north [m] of the reference, the solutions and the GNSS fixes, outages marked;
* ``position_errors.png``, ``velocity_errors.png``, ``attitude_errors.png`` — differences solution − reference
  against time on the display clock, ±3σ bands from the solution's sigmas, sections and outages shaded;
* ``gnss_sigmas.png`` — the standard deviations of the GNSS fixes the backends used;
* ``heading.png`` — heading of the solutions against the reference.

Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas rather than through ``pyplot``, so the
library never touches the global backend or opens a window. Each file is written atomically.
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Collection, Mapping, Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from .. import schema as S
from ..config import EvaluationConfig
from ..frames import lla_to_ned
from ..types import Dataset, Solution
from ..util import atomic_open
from .drawing import FIGURE_NAMES
from .errors import ATT_ERR, POS_ERR, SIGMA_OF, VEL_ERR, EvaluationWarning
from .metrics import ALL, CONVERGED, solution_errors

log = logging.getLogger(__name__)

DPI = 150
DEG = np.pi / 180.0
#: at most this many points per line (plots of 200 Hz solutions are decimated)
MAX_POINTS = 20000
SECTION_COLOURS = ["tab:olive", "tab:cyan", "tab:pink", "tab:brown", "tab:purple", "tab:green"]
SOLUTION_COLOURS = ["tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown"]
LABELS = {
    "north_m": "north [m]", "east_m": "east [m]", "up_m": "up [m]",
    "vel_north_mps": "v north [m/s]", "vel_east_mps": "v east [m/s]", "vel_up_mps": "v up [m/s]",
    "roll_deg": "roll [deg]", "pitch_deg": "pitch [deg]", "heading_deg": "heading [deg]",
}


def _new_figure(nrows: int = 1, ncols: int = 1, height_in: float = 3.0, width_in: float = 8.0, sharex=True):
    fig = Figure(figsize=(width_in, height_in * nrows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)[:, 0]
    return fig, axes


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Save ``fig`` as a PNG at :data:`DPI` atomically; returns the path."""
    path = Path(path)
    with atomic_open(path, "wb") as f:
        fig.savefig(f, format="png", dpi=DPI)
    return path


def _decimate_index(n: int, max_points: int = MAX_POINTS) -> slice:
    return slice(None, None, max(1, int(np.ceil(n / max_points))))


def _break_wraps(deg: np.ndarray, jump_deg: float = 180.0) -> np.ndarray:
    """Insert NaN where a wrapped angle series jumps by more than ``jump_deg`` so lines do not cross the plot."""
    d = np.asarray(deg, float).copy()
    jumps = np.flatnonzero(np.abs(np.diff(d)) > jump_deg)
    d[jumps + 1] = np.nan
    return d


def _break_gaps(t: np.ndarray, *ys: np.ndarray, factor: float = 5.0):
    """Insert a NaN point into ``t`` and every ``y`` where the time step exceeds ``factor`` × the median step,
    so that lines are not drawn across data gaps (e.g. raw GNSS fixes across an outage)."""
    t = np.asarray(t, float)
    if t.size < 3:
        return (t, *ys)
    d = np.diff(t)
    gaps = np.flatnonzero(d > factor * np.median(d))
    if gaps.size == 0:
        return (t, *ys)
    t_new = np.insert(t, gaps + 1, t[gaps] + 0.5 * d[gaps])
    return (t_new, *[np.insert(np.asarray(y, float), gaps + 1, np.nan) for y in ys])


def _shade(ax, sections: Mapping[str, tuple[float, float]], outages, t0: float, first: bool) -> None:
    """Shade the configured sections (coloured), the outages (grey); mark the start of ``converged``."""
    i = 0
    for name, (a, b) in sections.items():
        if name == CONVERGED:
            ax.axvline(a - t0, color="0.3", ls="--", lw=0.8, label="converged from" if first else None)
            continue
        if name == ALL:
            continue
        ax.axvspan(a - t0, b - t0, color=SECTION_COLOURS[i % len(SECTION_COLOURS)], alpha=0.12, lw=0,
                   label=f"section {name}" if first else None)
        i += 1
    for k, (a, b) in enumerate(outages):
        ax.axvspan(a - t0, b - t0, color="0.5", alpha=0.25, lw=0, label="GNSS outage" if first and k == 0 else None)


def _as_lists(solutions, metrics):
    if isinstance(solutions, Solution):
        solutions = [solutions]
    elif isinstance(solutions, Mapping):
        solutions = list(solutions.values())
    if metrics is None or isinstance(metrics, Mapping):
        metrics = [metrics] * len(solutions)
    return list(solutions), list(metrics)


def _bounds_from_metrics(metrics: Mapping | None) -> dict[str, tuple[float, float]]:
    out = {}
    for name, b in ((metrics or {}).get("sections") or {}).items():
        if b.get("t_start_s") is not None and b.get("t_end_s") is not None:
            out[name] = (float(b["t_start_s"]), float(b["t_end_s"]))
    return out


def _error_figure(errs, labels, cols, title, sections, outages, t0) -> Figure | None:
    has = [any(np.isfinite(e[c]).any() for e in errs) for c in cols]
    if not any(has):
        return None
    fig, axes = _new_figure(len(cols), height_in=2.3)
    for ax, c in zip(axes, cols):
        _shade(ax, sections, outages, t0, first=(ax is axes[0]))
        for j, (e, lab) in enumerate(zip(errs, labels)):
            col = SOLUTION_COLOURS[j % len(SOLUTION_COLOURS)]
            sl = _decimate_index(len(e))
            t, y, sig = _break_gaps(e[S.T].to_numpy(float)[sl] - t0, e[c].to_numpy(float)[sl],
                                    e[SIGMA_OF[c]].to_numpy(float)[sl])
            if np.isfinite(sig).any():
                ax.fill_between(t, -3.0 * sig, 3.0 * sig, color=col, alpha=0.07, lw=0)
                ax.plot(t, 3.0 * sig, color=col, lw=0.6, ls="--", label=f"{lab} ±3σ" if ax is axes[0] else None)
                ax.plot(t, -3.0 * sig, color=col, lw=0.6, ls="--")
            if np.isfinite(y).any():
                ax.plot(t, y, color=col, lw=0.8, label=lab if ax is axes[0] else None)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(LABELS[c])
        ax.grid(True, lw=0.3, alpha=0.5)
    axes[-1].set_xlabel("time [s] (display clock)")
    axes[0].set_title(title)
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    return fig


def _trajectory_figure(dataset: Dataset, sols, labels, outages) -> Figure:
    fig = Figure(figsize=(7.0, 7.0), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    truth = dataset.truth
    anchor_df = truth if truth is not None and len(truth) else (dataset.gnss if len(dataset.gnss) else sols[0].traj)
    ref = (float(anchor_df[S.LAT].iloc[0]) * DEG, float(anchor_df[S.LON].iloc[0]) * DEG,
           float(anchor_df[S.H].iloc[0]))

    def en(df):
        sl = _decimate_index(len(df))
        d = df.iloc[sl]
        ned = lla_to_ned(d[S.LAT].to_numpy(float) * DEG, d[S.LON].to_numpy(float) * DEG, d[S.H].to_numpy(float),
                         ref)
        return d[S.T].to_numpy(float), ned[:, 1], ned[:, 0]

    if truth is not None and len(truth):
        tt, e, n = en(truth)
        ax.plot(e, n, color="k", lw=1.2, label="reference")
        for k, (a, b) in enumerate(outages):
            sel = (tt >= a) & (tt < b)
            if sel.any():
                ax.plot(e[sel], n[sel], color="tab:red", lw=4, alpha=0.45,
                        label="GNSS outage" if k == 0 else None)
    if len(dataset.gnss):
        _, e, n = en(dataset.gnss_available())
        ax.plot(e, n, ".", color="tab:gray", ms=2.0, label="GNSS fixes used")
    for j, (s, lab) in enumerate(zip(sols, labels)):
        if len(s.traj) == 0 or s.backend == "gnss":
            continue
        _, e, n = en(s.traj)
        ax.plot(e, n, color=SOLUTION_COLOURS[j % len(SOLUTION_COLOURS)], lw=0.9, label=lab)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(f"{dataset.name}: trajectory (origin at the first reference point)")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="best", fontsize=8)
    return fig


def _gnss_sigma_figure(dataset: Dataset, outages, sections, t0) -> Figure | None:
    g = dataset.gnss_available()
    if len(g) == 0:
        return None
    vel = [c for c in S.VEL_SIGMA if c in g.columns and np.isfinite(g[c].to_numpy(float)).any()]
    fig, axes = _new_figure(2 if vel else 1, height_in=2.8)
    groups = [(S.POS_SIGMA, "position σ [m]")] + ([(vel, "velocity σ [m/s]")] if vel else [])
    for ax, (cols, ylab) in zip(axes, groups):
        _shade(ax, sections, outages, t0, first=(ax is axes[0]))
        for c in cols:
            t, y = _break_gaps(g[S.T].to_numpy(float) - t0, g[c].to_numpy(float))
            ax.plot(t, y, lw=0.8, label=c.replace("sigma_", "σ ").replace("_", " "))
        ax.set_ylabel(ylab)
        ax.set_yscale("log")
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
        ax.legend(loc="upper right", fontsize=7, ncol=4)
    axes[-1].set_xlabel("time [s] (display clock)")
    axes[0].set_title(f"{dataset.name}: standard deviations of the GNSS fixes used")
    return fig


def _heading_figure(dataset, sols, labels, outages, sections, t0) -> Figure | None:
    have = [s for s in sols if np.isfinite(s.traj[S.ATT[2]].to_numpy(float)).any()]
    truth = dataset.truth
    truth_head = truth is not None and S.ATT[2] in truth.columns and np.isfinite(truth[S.ATT[2]]).any()
    if not have and not truth_head:
        return None
    fig, axes = _new_figure(1, height_in=3.5)
    ax = axes[0]
    _shade(ax, sections, outages, t0, first=True)
    if truth_head:
        sl = _decimate_index(len(truth))
        ax.plot(truth[S.T].to_numpy(float)[sl] - t0,
                _break_wraps(np.mod(truth[S.ATT[2]].to_numpy(float)[sl], 360.0)), color="k", lw=1.2,
                label="reference")
    for j, (s, lab) in enumerate(zip(sols, labels)):
        if not any(s is h for h in have):
            continue
        sl = _decimate_index(len(s.traj))
        t, hd = _break_gaps(s.traj[S.T].to_numpy(float)[sl] - t0, np.mod(s.traj[S.ATT[2]].to_numpy(float)[sl], 360.0))
        ax.plot(t, _break_wraps(hd), color=SOLUTION_COLOURS[j % len(SOLUTION_COLOURS)], lw=0.8, label=lab)
    ax.set_ylim(0.0, 360.0)
    ax.set_yticks(np.arange(0, 361, 90))
    ax.set_xlabel("time [s] (display clock)")
    ax.set_ylabel("heading [deg], clockwise from north")
    ax.set_title(f"{dataset.name}: heading")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(loc="upper right", fontsize=7, ncol=3)
    return fig


def make_figures(solutions: Solution | Sequence[Solution] | Mapping[str, Solution], dataset: Dataset,
                 metrics: Mapping | Sequence[Mapping] | None, out_dir: str | Path,
                 only: Collection[str] | None = None,
                 errors: Sequence[pd.DataFrame | None] | None = None) -> list[Path]:
    """Draw the run's figures into ``out_dir`` (created if needed), in this process; returns the PNG paths written.

    Parameters
    ----------
    solutions : one solution, a list, or label -> solution (labels default to the backend names)
    dataset : the dataset the solutions ran on (reference, GNSS fixes, outages, display zero)
    metrics : the ``metrics.json`` dict(s) of the solutions (section bounds, evaluation rate); None = defaults
    out_dir : folder for the PNG files
    only : draw only these file names of :data:`FIGURE_NAMES` (None: all)
    errors : per solution, its difference frame at the evaluation rate (the frame
        :func:`fgnav.evaluation.metrics.evaluate_with_errors` returns: not computed again); None (or a None
        entry): computed here
    """
    labels = list(solutions.keys()) if isinstance(solutions, Mapping) else None
    sols, mets = _as_lists(solutions, metrics)
    labels = labels or [s.backend for s in sols]
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = float(dataset.t_display0_s)
    outages = list(dataset.outages)
    m0 = next((m for m in mets if m), None)
    sections = _bounds_from_metrics(m0)
    rate = float((m0 or {}).get("evaluation_rate_hz") or EvaluationConfig().rate_hz)
    jobs = [("trajectory.png", lambda: _trajectory_figure(dataset, sols, labels, outages))]
    if dataset.truth is not None and len(dataset.truth) > 1:
        errors = _lazy_errors(sols, labels, dataset, EvaluationConfig(rate_hz=rate), errors)
        for cols, name, title in ((POS_ERR, "position_errors.png", "position difference solution − reference"),
                                  (VEL_ERR, "velocity_errors.png", "velocity difference solution − reference"),
                                  (ATT_ERR, "attitude_errors.png", "attitude difference solution − reference")):
            jobs.append((name, lambda cols=cols, title=title: _error_figure(
                *errors(), cols, f"{dataset.name}: {title}", sections, outages, t0) if errors()[0] else None))
    else:
        log.info("dataset %s has no reference: no difference figures", dataset.name)
    jobs.append(("gnss_sigmas.png", lambda: _gnss_sigma_figure(dataset, outages, sections, t0)))
    jobs.append(("heading.png", lambda: _heading_figure(dataset, sols, labels, outages, sections, t0)))
    written = []
    for name, build in jobs:
        fig = build() if only is None or name in only else None
        if fig is not None:
            written.append(save_figure(fig, out_dir / name))
    return written


def _lazy_errors(sols, labels, dataset: Dataset, eval_cfg: EvaluationConfig, known):
    """A function returning (difference frames, their labels) of the solutions with rows, computed at its first
    call (a process drawing no difference figure never computes them) unless ``known`` (per solution, or None)
    has them."""
    cache: list = []
    known = list(known) if known is not None else [None] * len(sols)

    def errors():
        if not cache:
            errs, elabs = [], []
            for s, lab, e in zip(sols, labels, known):
                if len(s.traj) == 0:
                    continue
                if e is None:
                    with warnings.catch_warnings():  # evaluate() has already reported what the alignment could not do
                        warnings.simplefilter("ignore", EvaluationWarning)
                        e = solution_errors(s, dataset, eval_cfg)
                errs.append(e)
                elabs.append(lab)
            cache.append((errs, elabs))
        return cache[0]
    return errors


__all__ = ["DPI", "FIGURE_NAMES", "make_figures", "save_figure"]
