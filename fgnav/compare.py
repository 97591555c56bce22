"""``fgnav compare``: every backend on the same loaded data, one report.

The data are loaded and prepared once; each backend runs on them in turn (a progress bar each). Rows of the report:
one per backend and, for ``isam2``, a second row ``isam2 (smoothed)`` from :attr:`fgnav.types.Solution.smoothed`
(filter against smoother is the point of the comparison). The raw-GNSS row (``gnss``) is evaluated at the antenna
as in :func:`fgnav.evaluation.raw_gnss.evaluate_raw_gnss` — with the dataset's lever arm or, when the dataset does
not know it, the lever arm estimated by the first backend that reports one (``run_info.installation``) — and over the
navigation backends' span (from the first navigation row's first epoch; its ``converged`` section starts where
that row's does), so that every row of a table covers the same epochs.

Files in the output folder (all written atomically):

* ``<row>/solution.csv`` and ``<row>/metrics.json`` per row (the contract of ``fgnav run``; rows ``gnss``,
  ``ekf``, ``ekf-rts``, ``isam2``, ``isam2-smoothed``, ``batch``);
* ``report.md`` and ``report.html`` (self-contained: figures embedded as ``data:image/png;base64``);
* ``figures/*.png`` and ``figures/*.pdf`` (:mod:`fgnav.evaluation.overlay`);
* ``tracks.kml`` / ``tracks.gpx`` — every trajectory (and the reference);
* ``config.toml`` (the resolved configuration) and ``comparison.json`` (all metrics, timing, the rows, failures).

``comparison.json`` is written last: its presence marks a finished comparison, and a folder holding one is not
written into again without ``overwrite``. The folder is staged beside the target and committed whole
(:mod:`fgnav.outfolder`: manifest, one ``run_id`` in ``comparison.json`` and ``config.toml``, user files kept). A backend that raises is reported
(``failed`` in ``comparison.json``, a line in the report) and the others still run. A stop request
(SIGINT/SIGTERM) ends the running backend early (its partial solution is kept) and skips the rest; the report is
written with ``"partial": true``.

Timing: wall time of each output (``isam2``: the causal pass; ``isam2 (smoothed)``: the whole call, i.e. the
causal pass plus the final smoothing; ``ekf-rts``: forward pass plus RTS), × real time = data duration / wall
time, and for the online rows (``ekf``, ``isam2``) the per-epoch latency percentiles where the backend records
them (:attr:`fgnav.results.Timing.latency`: the graph backends' wall time per keyframe for factors, solver and
output, or any backend's per-epoch compute times; "—" where none are recorded). The mean compute time per output
epoch (wall time / epochs) is given for every row.
"""

from __future__ import annotations

import base64
import html
import logging
import re
import time
import warnings
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from . import schema as S
from .backends import BACKEND_NAMES, get_backend
from .backends import ONLINE_BACKENDS as _ONLINE
from .backends.consider import RAW_BACKENDS
from .backends.time_offset import calibrate_time_offset
from .config import Config, ConfigError, resolved_toml
from .datasets import load_dataset
from .evaluation import (comparison_table_markdown, consistency_comparison_markdown, outage_table_markdown,
                         raw_gnss_row, section_table_markdown, write_metrics_json)
from .evaluation.errors import EvaluationWarning
from .evaluation.metrics import evaluate_with_errors, solution_errors
from .evaluation.tables import INNOVATION_NOTE, innovation_table_markdown, markdown_table
from .io.export import write_gpx, write_kml
from .io.solution import write_solution_csv
from .outfolder import Staging, staged
from .preprocess.apply import prepare
from .runctl import install_stop_handlers, stop_requested
from .types import Dataset, Solution
from .util import atomic_write_text, write_json

log = logging.getLogger(__name__)

#: every backend of the catalogue (:data:`fgnav.backends.CATALOGUE`), in its order
DEFAULT_BACKENDS = BACKEND_NAMES
#: backends whose output is causal (each estimate uses only earlier data): latency is meaningful for them
ONLINE_BACKENDS = _ONLINE
#: row key of the smoothed trajectory an incremental backend returns in ``Solution.smoothed``
SMOOTHED_SUFFIX = "-smoothed"
#: the row labels of the tables
ROW_LABELS = {"gnss": "gnss (raw fixes)", "isam2-smoothed": "isam2 (smoothed)"}


def row_label(key: str) -> str:
    """Table label of row ``key`` (``isam2-smoothed`` -> ``isam2 (smoothed)``)."""
    if key in ROW_LABELS:
        return ROW_LABELS[key]
    return f"{key[:-len(SMOOTHED_SUFFIX)]} (smoothed)" if key.endswith(SMOOTHED_SUFFIX) else key


def timing_figures(solution: Solution, data_duration_s: float, key: str | None = None,
                   total_wall_time_s: float | None = None) -> dict:
    """Timing of one row.

    Parameters
    ----------
    solution : the row's solution (for a smoothed row, the parent backend's solution)
    data_duration_s : length of the data [s]
    key : row key (default ``solution.backend``); ``<backend>-smoothed`` = the smoothed output of ``solution``
    total_wall_time_s : wall time of the whole backend call, when ``solution.wall_time_s`` is not it

    Returns
    -------
    dict with ``wall_time_s`` (what this output cost), ``x_real_time``, ``mode`` (``causal`` / ``offline`` /
    ``baseline``: the raw fixes, no processing, hence no × real time), ``mean_ms_per_epoch``, ``filter_pass_s``
    (of an offline output: the causal pass inside its wall time, where known)
    and, for causal rows whose backend records them, ``latency_p50_ms``, ``latency_p95_ms``, ``latency_max_ms``.
    """
    key = key or solution.backend
    timing = solution.run_info.timing
    total = float(total_wall_time_s if total_wall_time_s is not None else solution.wall_time_s)
    smoothed = key.endswith(SMOOTHED_SUFFIX)
    causal = timing.causal_wall_time_s
    if key == "gnss":
        mode, wall = "baseline", total
    elif smoothed or key not in ONLINE_BACKENDS:
        mode, wall = "offline", total
    else:
        mode = "causal"
        # an incremental backend's call also runs the final smoothing: the filtered output costs the causal pass
        wall = float(causal) if causal is not None else total
    n = len(solution.smoothed.traj) if smoothed and solution.smoothed is not None else len(solution.traj)
    out = {"mode": mode, "wall_time_s": wall,
           "x_real_time": (data_duration_s / wall) if wall > 0 and mode != "baseline" else None,
           "mean_ms_per_epoch": 1e3 * wall / n if n and mode != "baseline" else None,
           "filter_pass_s": float(causal) if causal is not None and mode == "offline" else None,
           "n_epochs": int(n)}
    if mode == "causal":
        lat = timing.latency
        if lat is not None:
            out.update(latency_p50_ms=lat.p50_ms, latency_p95_ms=lat.p95_ms, latency_max_ms=lat.max_ms,
                       latency_source=lat.source)
    return out


def _innovation_parts(labelled: dict[str, dict]) -> list[str]:
    """The report's innovation-consistency section (every backend's kinds, then the warnings), or nothing."""
    blocks = {k: m.get("innovation_consistency") or {} for k, m in labelled.items()}
    blocks = {k: b for k, b in blocks.items() if b}
    if not blocks:
        return []
    parts = ["## Innovation consistency", INNOVATION_NOTE, innovation_table_markdown(blocks)]
    msgs = [f"- {k}: {msg}" for k, b in blocks.items() for msg in b.get("messages", [])]
    return parts + ["\n".join(msgs)] if msgs else parts


def timing_table_markdown(timing: dict[str, dict]) -> str:
    """One row per output: mode, wall time, × real time, mean per epoch and latency percentiles."""
    def f(v, d=1):
        if v is None:
            return "—"
        return f"{v:.2e}" if abs(v) >= 1e5 else f"{v:.{d}f}"

    rows = [[row_label(k), t.get("mode", ""), f(t.get("wall_time_s"), 2), f(t.get("filter_pass_s"), 2),
             f(t.get("x_real_time")), f(t.get("mean_ms_per_epoch"), 3), f(t.get("latency_p50_ms"), 2),
             f(t.get("latency_p95_ms"), 2), f(t.get("latency_max_ms"), 2)] for k, t in timing.items()]
    return markdown_table(["output", "mode", "wall time s", "of which filter s", "× real time",
                           "mean ms/epoch", "latency p50 ms", "p95 ms", "max ms"], rows,
                          align=["l", "l"] + ["r"] * 7)


@dataclass
class CompareResult:
    """What :func:`compare` returns. Row keys: backend names plus ``<backend>-smoothed``."""

    config: Config
    dataset: Dataset
    solutions: dict[str, Solution]
    metrics: dict[str, dict]
    timing: dict[str, dict]
    out_dir: Path | None
    failed: dict[str, str] = field(default_factory=dict)
    partial: bool = False
    files: list[Path] = field(default_factory=list)
    #: row key -> error frame at the evaluation epochs / at every epoch inside the outages (for the figures)
    errors: dict = field(default_factory=dict, repr=False)
    outage_errors: dict = field(default_factory=dict, repr=False)


# ---------------------------------------------------------------------------------------------------------------
# Markdown -> HTML (just what the report uses)

_IMG = re.compile(r"^!\[(?P<alt>[^\]]*)\]\((?P<src>[^)]+)\)\s*$")


def _inline(text: str) -> str:
    """Escape, then ``code`` and **bold**."""
    t = html.escape(text)
    t = re.sub(r"`([^`]+)`", r"<code>\1</code>", t)
    return re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", t)


def _md_to_html(md: str, base_dir: Path | None = None) -> str:
    """Headings, pipe tables (alignment kept), paragraphs, bullet lists and images (embedded from ``base_dir``
    as base64 data URIs) of the report's Markdown."""
    out: list[str] = []
    table: list[str] = []
    items: list[str] = []

    def flush_table():
        if not table:
            return
        sep = next((r for r in table if set(r.strip()) <= set("|-: ")), None)
        align = []
        if sep is not None:
            align = ["right" if c.strip().endswith(":") else "left" for c in sep.strip().strip("|").split("|")]
        rows = [r.strip().strip("|").split("|") for r in table if r is not sep]
        body = []
        for i, r in enumerate(rows):
            tag = "th" if i == 0 else "td"
            cells = "".join(f'<{tag} style="text-align:{align[j] if j < len(align) else "left"}">'
                            f"{_inline(c.strip())}</{tag}>" for j, c in enumerate(r))
            body.append(f"<tr>{cells}</tr>")
        out.append("<table>" + "".join(body) + "</table>")
        table.clear()

    def flush_items():
        if items:
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in items) + "</ul>")
            items.clear()

    for line in md.splitlines():
        if line.startswith("|"):
            flush_items()
            table.append(line)
            continue
        flush_table()
        if line.startswith("- "):
            items.append(line[2:])
            continue
        flush_items()
        m = _IMG.match(line)
        if m:
            src = m["src"]
            if base_dir is not None and (base_dir / src).is_file():
                src = "data:image/png;base64," + base64.b64encode((base_dir / src).read_bytes()).decode()
            out.append(f'<figure><img alt="{html.escape(m["alt"])}" src="{src}">'
                       f"<figcaption>{_inline(m['alt'])}</figcaption></figure>")
        elif line.startswith("#"):
            level = min(len(line) - len(line.lstrip("#")), 6)
            text = line.lstrip("#").strip()
            anchor = re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")
            out.append(f'<h{level} id="{anchor}">{_inline(text)}</h{level}>')
        elif line.strip():
            out.append(f"<p>{_inline(line)}</p>")
    flush_table()
    flush_items()
    return "\n".join(out)


def html_page(title: str, md: str, base_dir: Path) -> str:
    style = ("body{font-family:system-ui,sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222;"
             "line-height:1.4}table{border-collapse:collapse;margin:0.6em 0 1.2em;font-size:0.88em;"
             "font-variant-numeric:tabular-nums}td,th{border:1px solid #ccc;padding:2px 8px}th{background:#f0f0f0}"
             "figure{margin:1.2em 0}img{max-width:100%}figcaption{font-size:0.9em;color:#555}"
             "h1{font-size:1.6em}h2{border-bottom:1px solid #ddd;margin-top:1.8em}code{font-size:0.92em}")
    return (f"<!DOCTYPE html>\n<html lang='en'><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>\n{_md_to_html(md, base_dir)}\n</body></html>\n")


def _demote(md: str, levels: int) -> str:
    """Markdown with every heading ``levels`` deeper (a per-backend report nested inside the comparison)."""
    return "\n".join(("#" * levels + line) if line.startswith("#") else line for line in md.splitlines())


# ---------------------------------------------------------------------------------------------------------------


def _evaluate(sol: Solution, data: Dataset, cfg: Config, outage_errors: bool):
    m, err = evaluate_with_errors(sol, data, cfg.evaluation)
    full = None
    if outage_errors and err is not None and data.outages:
        with warnings.catch_warnings():  # evaluate_with_errors has reported the same warnings
            warnings.simplefilter("ignore", EvaluationWarning)
            full = solution_errors(sol, data, cfg.evaluation, resample=False)
        t = full[S.T].to_numpy(float)
        inside = np.zeros(t.size, bool)
        for a, b in data.outages:
            inside |= (t >= a) & (t < b)
        full = full.loc[inside].reset_index(drop=True)
    return m, err, full


#: written last: its presence marks a finished comparison
COMPLETION_MARKER = "comparison.json"


def compare(cfg: Config, backends=DEFAULT_BACKENDS, out_dir: str | Path | None = None, progress: bool = True,
            overwrite: bool = False, data: Dataset | None = None) -> CompareResult:
    """Run ``backends`` on ``cfg``'s dataset (loaded once) and write the comparison report into ``out_dir``.

    ``out_dir=None`` writes nothing (Python API use); ``data`` reuses an already loaded dataset. Raises
    :class:`fgnav.config.ConfigError` for an unknown or repeated backend name and :class:`FileExistsError` for a
    folder holding an earlier comparison without ``overwrite``.
    """
    backends = list(backends)
    bad = [b for b in backends if b not in BACKEND_NAMES]
    if bad or not backends or len(set(backends)) != len(backends):
        raise ConfigError(f"backends: {backends} — give distinct names from {list(BACKEND_NAMES)}"
                          + (f"; unknown: {bad}" if bad else ""))
    with install_stop_handlers():
        # staged beside the target and committed whole (fgnav.outfolder), comparison.json the completion marker
        return staged(out_dir, "compare", overwrite, lambda st: _compare_into(cfg, backends, st, progress, data),
                      marker=COMPLETION_MARKER)


def _compare_into(cfg: Config, backends: list[str], staging: Staging | None, progress: bool,
                  data: Dataset | None) -> CompareResult:
    """The body of :func:`compare`: files go into the staging folder (None: no files)."""
    if staging is not None:
        atomic_write_text(staging.path / "config.toml", f"# fgnav compare {staging.run_id}\n" + resolved_toml(cfg))
    if data is None:
        data = load_dataset(cfg.dataset)
    data, preprocess_info = prepare(data, cfg)
    data_est, offset = calibrate_time_offset(data, cfg, *backends)
    solutions, failed, partial = _run_backends(data, data_est, cfg, backends, progress)
    for sol in solutions.values():
        if sol.backend not in RAW_BACKENDS:
            sol.info["gnss_time_offset"] = offset.as_info()
    del data_est
    result = _evaluate_rows(cfg, data, solutions, preprocess_info)
    result.failed, result.partial = failed, partial or len(solutions) + len(failed) < len(backends)
    if staging is not None:
        _write(result, staging.path, backends, staging.run_id)
    return result


def _run_backends(data: Dataset, data_est: Dataset, cfg: Config, backends: list[str], progress: bool):
    """Each backend on ``data_est`` (the raw-fix baseline on ``data``: the receiver's own stamps)."""
    solutions: dict[str, Solution] = {}
    failed: dict[str, str] = {}
    partial = False
    for name in backends:
        if stop_requested():
            partial = True
            break
        log.info("compare: running %s", name)
        t0 = time.perf_counter()
        try:
            sol = get_backend(name)(data if name in RAW_BACKENDS else data_est, replace(cfg, backend=name), progress)
        except (ArithmeticError, LookupError, RuntimeError, ValueError, NotImplementedError) as e:
            # one backend failing (e.g. a solver error) must not cost the others' results: reported, not hidden
            if isinstance(e, (S.InputError, ConfigError)):
                raise
            failed[name] = f"{type(e).__name__}: {e}"
            warnings.warn(f"compare: backend {name} failed: {failed[name]}", RuntimeWarning, stacklevel=2)
            continue
        if not np.isfinite(sol.wall_time_s):
            sol.wall_time_s = time.perf_counter() - t0
        partial = partial or sol.run_info.partial
        solutions[name] = sol
        log.info("compare: %s %.1f s wall", name, sol.wall_time_s)
    return solutions, failed, partial


def _evaluate_rows(cfg: Config, data: Dataset, solutions: dict[str, Solution], preprocess_info) -> CompareResult:
    rows: dict[str, Solution] = {}
    for name, sol in solutions.items():
        rows[name] = sol
        if sol.smoothed is not None:
            rows[f"{name}{SMOOTHED_SUFFIX}"] = sol.smoothed
    metrics, timing, errors, outage_errors = {}, {}, {}, {}
    duration = data.duration_s
    for key, sol in rows.items():
        eval_data, extra = data, {}
        if key == "gnss":
            sol, eval_data, extra = raw_gnss_row(sol, data, solutions)
        with warnings.catch_warnings():
            if key == "gnss":  # recorded in lever_arm_source instead
                warnings.filterwarnings("ignore", message="antenna lever arm unknown")
            m, err, full = _evaluate(sol, eval_data, cfg, outage_errors=key != "gnss")
        parent = solutions[key[:-len(SMOOTHED_SUFFIX)]] if key.endswith(SMOOTHED_SUFFIX) else None
        m["row"] = row_label(key)
        m["output"] = ("raw fixes" if key == "gnss" else "smoothed" if parent is not None or key not in
                       ONLINE_BACKENDS else "filtered")
        m["partial"] = (parent or sol).run_info.partial
        m["preprocess"] = preprocess_info
        m.update(extra)
        metrics[key] = m
        timing[key] = (timing_figures(parent, duration, key) if parent is not None
                       else timing_figures(sol, duration, key))
        m["timing"] = timing[key]
        if err is not None:
            errors[key] = err
        if full is not None and len(full):
            outage_errors[key] = full
    return CompareResult(cfg, data, rows, metrics, timing, None, errors=errors, outage_errors=outage_errors)


def _converged_start(metrics: dict[str, dict]) -> float | None:
    for k, m in metrics.items():
        if k != "gnss":
            b = (m.get("sections") or {}).get("converged") or {}
            if b.get("t_start_s") is not None:
                return float(b["t_start_s"])
    return None


def _report_markdown(res: CompareResult, figures, backends: list[str]) -> str:
    data, metrics = res.dataset, res.metrics
    labelled = {row_label(k): m for k, m in metrics.items()}
    t0 = data.t_display0_s
    r = res.config.evaluation.rate_hz
    rate = "at every solution epoch" if r == 0 else f"at {r:g} Hz"
    truth = data.meta.get("truth_source", "reference" if data.truth is not None else "none")
    parts = [f"# fgnav comparison — {data.name}",
             f"Data: {data.duration_s:.0f} s, IMU {data.imu_rate_hz:.1f} Hz, GNSS {data.gnss_rate_hz:.2f} Hz, "
             f"{len(data.outages)} GNSS outage(s). Reference: {truth}.",
             f"Backends: {', '.join(backends)}. Differences solution − reference at the IMU point, evaluated "
             f"{rate}; times in seconds on the display clock (0 = {t0:.3f} s on the data clock)."]
    g = metrics.get("gnss")
    if g is not None:
        lever = g.get("lever_arm_b_m")
        la = "" if lever is None else " [" + ", ".join(f"{x:.3f}" for x in lever) + "] m (body FRD)"
        span = (f", over the navigation span (from {g['t_start_s'] - t0:.1f} s, {g['span_from']}'s first "
                f"epoch)" if g.get("t_start_s") is not None else "")
        parts.append(f"Raw GNSS row: the fixes the backends used, evaluated at the antenna with the lever arm"
                     f"{la} (source: {g.get('lever_arm_source')}){span}.")
    if res.partial:
        parts.append("**Partial comparison**: stopped by a signal before every backend finished.")
    for name, msg in res.failed.items():
        parts.append(f"**{name} failed**: `{msg}`")
    conv = _converged_start(metrics)
    after = res.config.evaluation.converged_after_alignment_s
    conv_txt = "" if conv is None else f" (from {conv - t0:.1f} s: alignment + {after:g} s)"
    parts += [f"## Accuracy after convergence{conv_txt}", comparison_table_markdown(labelled, "converged", False),
              "## Accuracy over the whole run (from each backend's alignment)",
              comparison_table_markdown(labelled, "all", False)]
    others = [s for s in next(iter(metrics.values()), {}).get("errors", {}) if s not in ("all", "converged")]
    for s in others:
        parts += [f"## Section {s}", comparison_table_markdown(labelled, s, False)]
    if data.outages:
        parts += ["## GNSS outages: maximum horizontal error [m] per outage",
                  "At every solution epoch inside the outage (the raw GNSS row has none).",
                  outage_table_markdown(labelled)]
    parts += ["## Consistency after convergence",
              "rms(error/σ) per quantity and NEES per degree of freedom (diagonal covariance); both ≈ 1 when the "
              "reported sigmas match the errors, > 1 over-confident, < 1 pessimistic.",
              consistency_comparison_markdown(labelled, "converged"),
              *_innovation_parts(labelled),
              "## Timing",
              "Wall time of each output on this machine; × real time = data duration / wall time; latency = wall "
              "time per epoch of the causal backends where they record it (— : not recorded; offline outputs "
              "have no per-epoch latency).",
              timing_table_markdown(res.timing)]
    if figures:
        parts.append("## Figures")
        parts += [f"![{f.caption}](figures/{f.png.name})" for f in figures]
    parts.append("## Per backend: every section (thesis Table 5-4 layout)")
    for m in metrics.values():
        parts.append(_demote(section_table_markdown(m), 2))
    return "\n\n".join(parts) + "\n"


def _write(res: CompareResult, out_dir: Path, backends: list[str], run_id: str) -> None:
    from .evaluation.overlay import overlay_figures  # noqa: PLC0415 (defers matplotlib until figures are drawn)

    files = []
    for key, sol in res.solutions.items():
        files.append(write_solution_csv(sol, out_dir / key / "solution.csv"))
        files.append(write_metrics_json(out_dir / key / "metrics.json", res.metrics[key]))
    figures = []
    if res.config.evaluation.figures and (res.errors or res.dataset.truth is not None):
        figures = overlay_figures(res.errors, res.dataset, out_dir / "figures",
                                  labels={k: row_label(k) for k in res.metrics}, metrics=res.metrics,
                                  outage_errors=res.outage_errors, converged_s=_converged_start(res.metrics))
        files += [p for f in figures for p in (f.png, f.pdf)]
    tracks = {k: s.traj for k, s in res.solutions.items()}
    if res.dataset.truth is not None:
        tracks = {"truth": res.dataset.truth, **tracks}
    files.append(write_kml(tracks, out_dir / "tracks.kml"))
    files.append(write_gpx(tracks, out_dir / "tracks.gpx"))
    md = _report_markdown(res, figures, backends)
    files.append(atomic_write_text(out_dir / "report.md", md))
    files.append(atomic_write_text(out_dir / "report.html", html_page(f"fgnav comparison — {res.dataset.name}",
                                                                         md, out_dir)))
    rows = [{"key": k, "label": row_label(k), "backend": k[:-len(SMOOTHED_SUFFIX)] if k.endswith(SMOOTHED_SUFFIX)
             else k, "output": res.metrics[k]["output"], "folder": k} for k in res.metrics]
    files.append(out_dir / "comparison.json")
    res.files = files
    res.out_dir = out_dir
    # comparison.json last: its presence marks a finished comparison
    write_json(out_dir / COMPLETION_MARKER, {
        "run_id": run_id, "dataset": res.dataset.name, "backends": backends, "rows": rows, "metrics": res.metrics,
        "timing": res.timing, "failed": res.failed, "partial": res.partial,
        "raw_gnss": {k: res.metrics["gnss"].get(k) for k in ("lever_arm_source", "lever_arm_b_m", "span_from",
                                                             "t_start_s")} if "gnss" in res.metrics else None,
        "files": sorted(str(p.relative_to(out_dir)) for p in files)})


__all__ = ["DEFAULT_BACKENDS", "ONLINE_BACKENDS", "CompareResult", "compare", "row_label", "timing_figures",
           "timing_table_markdown"]
