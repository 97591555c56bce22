"""Figures of ``fgnav compare``: every backend's errors on one set of axes (paper layout).

Each figure is written twice, as a 200 dpi PNG (embedded in the HTML report) and as a vector PDF (for papers),
both atomically. Figures are built on :class:`matplotlib.figure.Figure` with an Agg canvas (never ``pyplot``),
so the library never touches the global backend. The layout is 7 in wide (a two-column page), 8-9 pt text.

Line styles carry the point of the comparison: each filter is a solid line and its smoother the same hue
dashed (``ekf`` / ``ekf-rts``, ``isam2`` / ``isam2 (smoothed)``); ``batch`` dash-dotted; the raw GNSS fixes thin
grey. Colours are the Okabe–Ito colour-blind-safe palette.

Figures (those without data are skipped):

* ``position_error`` — horizontal error (log scale) and up error against time;
* ``velocity_error`` — horizontal and up velocity error against time;
* ``attitude_error`` — roll, pitch and heading error against time;
* ``horizontal_error_cdf`` — empirical CDF of the horizontal error over the ``converged`` section;
* ``consistency`` — rms(error/σ) per quantity and backend over ``converged`` (1 = consistent);
* ``outage_drift`` — horizontal error against time since the start of each GNSS outage;
* ``trajectory`` — the reference and the raw GNSS fixes on a local east/north map, outages marked.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib import rc_context
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from .. import schema as S
from ..frames import lla_to_ned
from ..types import Dataset
from ..util import atomic_open
from .errors import ATT_ERR, ERROR_COLUMNS
from .metrics import CONVERGED
from .plots import _break_gaps, _break_wraps, _decimate_index

DEG = np.pi / 180.0
PNG_DPI = 200
WIDTH_IN = 7.0
#: matplotlib settings of every compare figure
RC = {"font.size": 8.5, "axes.labelsize": 8.5, "axes.titlesize": 9.0, "legend.fontsize": 7.5,
      "xtick.labelsize": 8.0, "ytick.labelsize": 8.0, "axes.spines.top": False, "axes.spines.right": False,
      "axes.grid": True, "grid.linewidth": 0.4, "grid.alpha": 0.5, "lines.linewidth": 1.0,
      "legend.frameon": False}
#: Okabe–Ito colours; filter solid, its smoother the neighbouring hue dashed
STYLES = {
    "gnss": {"color": "0.6", "ls": "-", "lw": 0.6},
    "ekf": {"color": "#0072B2", "ls": "-"},
    "ekf-rts": {"color": "#56B4E9", "ls": "--"},
    "isam2": {"color": "#D55E00", "ls": "-"},
    "isam2-smoothed": {"color": "#E69F00", "ls": "--"},
    "batch": {"color": "#009E73", "ls": "-."},
}
OTHER_COLOURS = ["#CC79A7", "#000000", "#F0E442", "#8C564B"]
#: how each quantity is labelled on the consistency figure
SHORT = {"north_m": "N", "east_m": "E", "up_m": "U", "vel_north_mps": "vN", "vel_east_mps": "vE",
         "vel_up_mps": "vU", "roll_deg": "roll", "pitch_deg": "pitch", "heading_deg": "head."}


@dataclass(frozen=True)
class FigureFile:
    """One written figure: the PNG (embedded in the report), its PDF twin and a caption."""

    png: Path
    pdf: Path
    caption: str


def style_of(key: str, i: int = 0) -> dict:
    """Line style (colour, line style, width) of row ``key`` (a backend name or ``isam2-smoothed``)."""
    return dict(STYLES.get(key, {"color": OTHER_COLOURS[i % len(OTHER_COLOURS)], "ls": ":"}))


def _new(nrows: int, height_in: float, ncols: int = 1, sharex: bool | str = True, width_in: float = WIDTH_IN):
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    return fig, axes


def _save(fig: Figure, out_dir: Path, stem: str, caption: str) -> FigureFile:
    out_dir.mkdir(parents=True, exist_ok=True)
    png, pdf = out_dir / f"{stem}.png", out_dir / f"{stem}.pdf"
    with atomic_open(png, "wb", encoding=None) as f:
        fig.savefig(f, format="png", dpi=PNG_DPI)
    with atomic_open(pdf, "wb", encoding=None) as f:
        fig.savefig(f, format="pdf")
    return FigureFile(png, pdf, caption)


def _shade(ax, dataset: Dataset, converged_s: float | None, legend: bool) -> None:
    """Grey bands over the GNSS outages, a dotted line where the ``converged`` section starts."""
    t0 = dataset.t_display0_s
    for k, (a, b) in enumerate(dataset.outages):
        ax.axvspan(a - t0, b - t0, color="0.5", alpha=0.18, lw=0, label="GNSS outage" if legend and k == 0 else None)
    if converged_s is not None:
        ax.axvline(converged_s - t0, color="0.25", ls=":", lw=0.8, label="converged from" if legend else None)


def _span(errors: Mapping[str, pd.DataFrame], t0: float) -> tuple[float, float] | None:
    """Display-clock time span of the navigation rows (the raw GNSS fixes may start long before alignment)."""
    nav = [e for k, e in errors.items() if k != "gnss" and len(e)] or [e for e in errors.values() if len(e)]
    if not nav:
        return None
    a = min(float(e[S.T].iloc[0]) for e in nav) - t0
    b = max(float(e[S.T].iloc[-1]) for e in nav) - t0
    pad = 0.01 * (b - a)
    return a - pad, b + pad


def _series(err: pd.DataFrame, y: np.ndarray, t0: float):
    sl = _decimate_index(len(err))
    return _break_gaps(err[S.T].to_numpy(float)[sl] - t0, np.asarray(y, float)[sl])


def _robust_limit(values: list[np.ndarray], q: float = 100.0, floor: float = 1e-3) -> float:
    """Symmetric y-limit: 1.15 × the ``q``-th percentile of |values| over every row."""
    v = np.concatenate([np.abs(x[np.isfinite(x)]) for x in values] or [np.zeros(1)])
    return max(1.15 * float(np.percentile(v, q)) if v.size else floor, floor)


#: labels of the shading (outages, converged start): after the rows in a legend
MARKS = ("GNSS outage", "converged from")


def _plain_log_ticks(axis) -> None:
    """Log axis ticks at 1-2-5 steps written as plain numbers (0.5, 1, 2, 5, 10 ...)."""
    axis.set_major_locator(LogLocator(base=10.0, subs=(1.0, 2.0, 5.0)))
    axis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    axis.set_minor_formatter(NullFormatter())


def _legend(fig, axes_flat, ncol: int | None = None) -> None:
    """One legend above the panels: the rows first, then the marks (outage band, converged line)."""
    handles, labels = [], []
    for ax in axes_flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    order = sorted(range(len(labels)), key=lambda i: (labels[i] in MARKS, labels[i].startswith("gnss"), i))
    if handles:
        fig.legend([handles[i] for i in order], [labels[i] for i in order], loc="outside upper center",
                   ncol=ncol or min(len(labels), 4))


def _time_figure(errors, labels, dataset, converged_s, panels, title) -> Figure | None:
    """Rows of error-against-time panels; ``panels`` = list of (function err -> values, y label, log scale)."""
    t0 = dataset.t_display0_s
    vals = [[f(e) for e in errors.values()] for f, _, _ in panels]
    if not any(np.isfinite(v).any() for vs in vals for v in vs):
        return None
    fig, axes = _new(len(panels), 1.75 * len(panels) + 0.6)
    axes = axes[:, 0]
    for ax, (f, ylabel, log), vs in zip(axes, panels, vals):
        _shade(ax, dataset, converged_s, legend=ax is axes[0])
        for i, (key, err) in enumerate(errors.items()):
            y = vs[i]
            if not np.isfinite(y).any():
                continue
            if log:
                y = np.where(y > 0, y, np.nan)
            t, yy = _series(err, y, t0)
            ax.plot(t, yy, label=labels[key] if ax is axes[0] else None, **style_of(key, i))
        if log:
            ax.set_yscale("log")
            ax.grid(True, which="minor", lw=0.25, alpha=0.35)
            pos = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in vs])
            if pos.size:  # a few near-zero crossings must not stretch the axis over decades
                ax.set_ylim(bottom=0.5 * float(np.percentile(pos, 1.0)))
        else:
            # the y range fits the converged part: the first minutes' transients would flatten the rest
            # and to the navigation rows: the raw fixes (hundreds of metres in a city) are context, not scale
            nav = [k != "gnss" for k in errors] if any(k != "gnss" for k in errors) else [True] * len(errors)
            bulk = [v[e[S.T].to_numpy(float) >= converged_s] if converged_s is not None else v
                    for v, e, keep_row in zip(vs, errors.values(), nav) if keep_row]
            lim = _robust_limit([v for v in bulk if np.isfinite(v).any()] or
                                [v for v in vs if np.isfinite(v).any()], q=100.0)
            ax.set_ylim(-lim, lim)
            ax.axhline(0.0, color="k", lw=0.4)
        ax.set_ylabel(ylabel)
    span = _span(errors, t0)
    if span:
        axes[-1].set_xlim(*span)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(title, loc="left")
    fig.align_ylabels(axes)
    _legend(fig, axes)
    return fig


def _cdf_figure(errors, labels, converged_s, name: str) -> Figure | None:
    fig, axes = _new(1, 3.0, sharex=False, width_in=WIDTH_IN * 0.62)
    ax = axes[0, 0]
    drawn = False
    for i, (key, err) in enumerate(errors.items()):
        t = err[S.T].to_numpy(float)
        sel = t >= converged_s if converged_s is not None else np.ones(t.size, bool)
        h = np.hypot(err["north_m"].to_numpy(float), err["east_m"].to_numpy(float))[sel]
        h = np.sort(h[np.isfinite(h) & (h > 0)])
        if h.size < 2:
            continue
        p = np.arange(1, h.size + 1) / h.size
        ax.step(h, 100.0 * p, where="post", label=labels[key], **{**style_of(key, i), "lw": 1.1})
        drawn = True
    if not drawn:
        return None
    for q in (50.0, 95.0):
        ax.axhline(q, color="0.4", lw=0.5, ls=":")
    ax.set_xscale("log")
    ax.set_ylim(0.0, 100.0)
    ax.set_xlabel("horizontal error [m]")
    ax.set_ylabel("epochs with a smaller error [%]")
    ax.set_title(f"{name}: horizontal error{', converged' if converged_s is not None else ''}", loc="left")
    ax.grid(True, which="minor", lw=0.25, alpha=0.35)
    ax.legend(loc="lower right")
    return fig


def _consistency_figure(metrics: Mapping[str, Mapping], labels, section: str = CONVERGED) -> Figure | None:
    rows = {}
    for key, m in metrics.items():
        rn = (((m.get("consistency") or {}).get(section) or {}).get("rms_normalized")) or {}
        v = np.array([np.nan if rn.get(q) is None else rn[q] for q in ERROR_COLUMNS], float)
        if np.isfinite(v).any():
            rows[key] = v
    if not rows:
        return None
    fig, axes = _new(1, 2.6, sharex=False)
    ax = axes[0, 0]
    x = np.arange(len(ERROR_COLUMNS))
    w = 0.8 / len(rows)
    for i, (key, v) in enumerate(rows.items()):
        st = style_of(key, i)
        ax.bar(x - 0.4 + (i + 0.5) * w, np.where(np.isfinite(v), v, 0.0), w, color=st["color"],
               label=labels[key], edgecolor="white", lw=0.3)
    ax.axhline(1.0, color="k", lw=0.7, ls="--")
    ax.set_yscale("log")
    _plain_log_ticks(ax.yaxis)
    ax.set_xticks(x, [SHORT[q] for q in ERROR_COLUMNS])
    for b in (2.5, 5.5):
        ax.axvline(b, color="0.6", lw=0.5)
    ax.set_ylabel("rms(error / σ)")
    ax.grid(False, axis="x")
    ax.set_title("position | velocity | attitude — 1: σ consistent with the errors; > 1: over-confident",
                 loc="left")
    _legend(fig, [ax])
    return fig


def _outage_figure(outage_errors: Mapping[str, pd.DataFrame], labels, dataset: Dataset) -> Figure | None:
    outs = list(dataset.outages)
    if not outs or not outage_errors:
        return None
    n = len(outs)
    ncol = min(n, 4)
    nrow = int(np.ceil(n / ncol))
    fig, axes = _new(nrow, 2.3 * nrow + 0.5, ncols=ncol, sharex=False)
    for ax in axes.ravel()[1:]:
        ax.sharey(axes.ravel()[0])
    flat = axes.ravel()
    drawn = False
    for j, (a, b) in enumerate(outs):
        ax = flat[j]
        for i, (key, err) in enumerate(outage_errors.items()):
            t = err[S.T].to_numpy(float)
            sel = (t >= a) & (t < b)
            if not sel.any():
                continue
            h = np.hypot(err["north_m"].to_numpy(float), err["east_m"].to_numpy(float))[sel]
            ax.plot(t[sel] - a, h, label=labels[key], **style_of(key, i))
            drawn = True
        ax.set_title(f"outage {j + 1}: {a - dataset.t_display0_s:.0f} s, {b - a:.0f} s long")
        ax.set_xlim(0.0, b - a)
        ax.set_ylim(bottom=0.0)
        ax.set_xlabel("time since GNSS lost [s]")
        if j % ncol == 0:
            ax.set_ylabel("horizontal error [m]")
    for ax in flat[n:]:
        ax.set_visible(False)
    if not drawn:
        return None
    _legend(fig, flat[:n])
    return fig


def _trajectory_figure(dataset: Dataset) -> Figure | None:
    truth = dataset.truth
    if truth is None or len(truth) < 2:
        return None
    ref = (float(truth[S.LAT].iloc[0]) * DEG, float(truth[S.LON].iloc[0]) * DEG, float(truth[S.H].iloc[0]))

    def en(df):
        d = df.iloc[_decimate_index(len(df))]
        ned = lla_to_ned(d[S.LAT].to_numpy(float) * DEG, d[S.LON].to_numpy(float) * DEG, d[S.H].to_numpy(float),
                         ref)
        return d[S.T].to_numpy(float), ned[:, 1], ned[:, 0]

    fig, axes = _new(1, 4.2, sharex=False, width_in=WIDTH_IN * 0.62)
    ax = axes[0, 0]
    g = dataset.gnss_available()
    if len(g):
        _, e, n = en(g)
        ax.plot(e, n, ".", color="0.6", ms=1.5, label="GNSS fixes used", zorder=1)
    tt, e, n = en(truth)
    ax.plot(e, n, color="k", lw=0.9, label="reference", zorder=2)
    for k, (a, b) in enumerate(dataset.outages):
        sel = (tt >= a) & (tt < b)
        if sel.any():
            ax.plot(e[sel], n[sel], color="#D55E00", lw=3.0, alpha=0.6, solid_capstyle="butt",
                    label="GNSS outage" if k == 0 else None, zorder=3)
    ax.plot(e[:1], n[:1], "o", color="k", ms=4, label="start", zorder=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_title(f"{dataset.name}: reference trajectory", loc="left")
    ax.legend(loc="best")
    return fig


def overlay_figures(errors: Mapping[str, pd.DataFrame], dataset: Dataset, out_dir: str | Path,
                    labels: Mapping[str, str] | None = None, metrics: Mapping[str, Mapping] | None = None,
                    outage_errors: Mapping[str, pd.DataFrame] | None = None,
                    converged_s: float | None = None) -> list[FigureFile]:
    """Draw the comparison figures into ``out_dir``; returns what was written (PNG, PDF, caption).

    Parameters
    ----------
    errors : row key -> error frame at the evaluation epochs (:func:`fgnav.evaluation.metrics.solution_errors`)
    dataset : the data the rows ran on (outages, display zero, reference, fixes)
    labels : row key -> legend label (default: the key)
    metrics : row key -> ``metrics.json`` dict (consistency figure)
    outage_errors : row key -> error frame at every solution epoch (outage-drift figure)
    converged_s : start of the ``converged`` section, data clock [s] (marked; the CDF uses the epochs after it)
    """
    out_dir = Path(out_dir)
    labels = {k: (labels or {}).get(k, k) for k in {**errors, **(metrics or {}), **(outage_errors or {})}}
    files: list[FigureFile] = []
    name = dataset.name

    def keep(fig, stem, caption):
        if fig is not None:
            files.append(_save(fig, out_dir, stem, caption))

    def col(c):
        return lambda e: e[c].to_numpy(float) if c in e else np.full(len(e), np.nan)

    def hyp(a, b):
        return lambda e: np.hypot(e[a].to_numpy(float), e[b].to_numpy(float))

    with rc_context(RC):
        if errors:
            keep(_time_figure(errors, labels, dataset, converged_s,
                              [(hyp("north_m", "east_m"), "horizontal error [m]", True),
                               (col("up_m"), "up error [m]", False)], f"{name}: position error"),
                 "position_error", "Position error against time: horizontal (log scale) and up (y range fitted "
                                   "to the navigation rows over the converged section). Grey bands: GNSS outages; "
                                   "dotted line: start of the converged section.")
            keep(_time_figure(errors, labels, dataset, converged_s,
                              [(hyp("vel_north_mps", "vel_east_mps"), "horiz. velocity error [m/s]", True),
                               (col("vel_up_mps"), "up velocity error [m/s]", False)], f"{name}: velocity error"),
                 "velocity_error", "Velocity error against time: horizontal magnitude (log scale) and up.")
            att = {k: e for k, e in errors.items() if any(np.isfinite(e[c]).any() for c in ATT_ERR)}
            if att:
                keep(_time_figure(att, labels, dataset, converged_s,
                                  [(lambda e, c=c: _break_wraps(e[c].to_numpy(float)), f"{c[:-4]} error [deg]",
                                    False) for c in ATT_ERR], f"{name}: attitude error"),
                     "attitude_error", "Attitude error against time (Euler-angle differences wrapped to ±180°). "
                                       "The y ranges fit the converged section: earlier transients may leave them.")
            keep(_cdf_figure(errors, labels, converged_s, name), "horizontal_error_cdf",
                 "Cumulative distribution of the horizontal error over the converged section (dotted: 50 % and "
                 "95 %).")
        if metrics:
            keep(_consistency_figure(metrics, labels), "consistency",
                 "Consistency over the converged section: rms(error/σ) per quantity; 1 (dashed) when the "
                 "reported σ match the errors.")
        if outage_errors and dataset.outages:
            keep(_outage_figure(outage_errors, labels, dataset), "outage_drift",
                 "Horizontal error during each GNSS outage against the time since the last fix, at every "
                 "solution epoch.")
        keep(_trajectory_figure(dataset), "trajectory",
             "The reference trajectory and the GNSS fixes the backends used (local east/north from the first "
             "reference point).")
    return files


__all__ = ["FigureFile", "STYLES", "style_of", "overlay_figures"]
