"""``fgnav compare``: every backend on the same loaded data, one report.

Writes into the output folder: ``<backend>/solution.csv`` and ``<backend>/metrics.json`` (the contract of
``fgnav run``), ``comparison.json`` (all metrics plus timing), ``report.md`` and ``report.html`` (self-contained,
figures embedded), ``figures/overlay_*.png`` and ``tracks.kml`` / ``tracks.gpx``. ``comparison.json`` is
written last: its presence marks a complete comparison.
"""

from __future__ import annotations

import base64
import html
import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from .backends import get_backend
from .config import Config, resolved_toml
from .datasets import load_dataset
from .preprocess.apply import prepare
from .runctl import install_stop_handlers, stop_requested
from .types import Dataset, Solution

log = logging.getLogger(__name__)

DEFAULT_BACKENDS = ("gnss", "ekf", "ekf-rts", "isam2", "batch")


def timing_figures(solution: Solution, data_duration_s: float) -> dict:
    """Wall time, × real time and per-epoch latency percentiles (from ``info["epoch_latency_s"]``) [ms]."""
    wall = float(solution.wall_time_s)
    out = {"wall_time_s": wall, "x_real_time": (data_duration_s / wall) if wall > 0 else None}
    lat = solution.info.get("epoch_latency_s")
    if lat is not None and len(lat):
        lat_ms = 1e3 * np.asarray(lat, float)
        out.update(latency_p50_ms=float(np.percentile(lat_ms, 50)), latency_p95_ms=float(np.percentile(lat_ms, 95)),
                   latency_max_ms=float(lat_ms.max()))
    return out


def timing_table_markdown(timing: dict[str, dict]) -> str:
    from .evaluation.tables import markdown_table

    def f(v, d=1):
        return "—" if v is None else f"{v:.{d}f}"

    rows = [[name, f(t.get("wall_time_s"), 2), f(t.get("x_real_time")), f(t.get("latency_p50_ms"), 2),
             f(t.get("latency_p95_ms"), 2), f(t.get("latency_max_ms"), 2)] for name, t in timing.items()]
    return markdown_table(["backend", "wall time [s]", "× real time", "latency p50 [ms]", "p95 [ms]", "max [ms]"],
                          rows)


@dataclass
class CompareResult:
    config: Config
    dataset: Dataset
    solutions: dict[str, Solution]
    metrics: dict[str, dict]
    timing: dict[str, dict]
    out_dir: Path | None


def _md_to_html(md: str) -> str:
    """Just enough Markdown (headings, pipe tables, paragraphs, images) for the report page."""
    out, table = [], []

    def flush():
        if table:
            rows = [r.strip().strip("|").split("|") for r in table if not set(r.strip()) <= set("|-: ")]
            out.append("<table>" + "".join(
                "<tr>" + "".join(f"<{'th' if i == 0 else 'td'}>{html.escape(c.strip())}</{'th' if i == 0 else 'td'}>"
                                 for c in r) + "</tr>" for i, r in enumerate(rows)) + "</table>")
            table.clear()

    for line in md.splitlines():
        if line.startswith("|"):
            table.append(line)
            continue
        flush()
        if line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{html.escape(line.lstrip('#').strip())}</h{level}>")
        elif line.strip():
            out.append(f"<p>{html.escape(line)}</p>")
    flush()
    return "\n".join(out)


def _html_page(title: str, md: str, figures: list[Path]) -> str:
    imgs = "\n".join(
        f'<figure><img alt="{p.stem}" src="data:image/png;base64,{base64.b64encode(p.read_bytes()).decode()}">'
        f"<figcaption>{html.escape(p.stem)}</figcaption></figure>" for p in figures)
    style = ("body{font-family:sans-serif;max-width:1100px;margin:2em auto;color:#222}"
             "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:3px 8px;"
             "text-align:right}th{background:#eee}img{max-width:100%}")
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
            f"<style>{style}</style></head><body>{_md_to_html(md)}\n{imgs}</body></html>\n")


def compare(cfg: Config, backends=DEFAULT_BACKENDS, out_dir: str | Path | None = None, progress: bool = True,
            overwrite: bool = False, data: Dataset | None = None) -> CompareResult:
    """Run ``backends`` on ``cfg``'s dataset (loaded once) and write the comparison report into ``out_dir``."""
    from .evaluation import (comparison_table_markdown, consistency_table_markdown, outage_table_markdown,
                             section_table_markdown)
    from .evaluation.metrics import evaluate_with_errors
    from .evaluation.overlay import overlay_figures
    from .io.export import write_gpx, write_kml
    from .io.solution import write_solution_csv
    from .pipeline import prepare_out_dir
    from .util import atomic_write_text, write_json

    if out_dir is not None:
        out_dir = prepare_out_dir(Path(out_dir), overwrite)
        if (out_dir / "comparison.json").exists() and not overwrite:
            raise FileExistsError(f"{out_dir} already holds a comparison; choose another --out or pass --overwrite")
        atomic_write_text(out_dir / "config.toml", resolved_toml(cfg))
    if data is None:
        data = load_dataset(cfg.dataset)
    data, preprocess_info = prepare(data, cfg)
    solutions, metrics, timing, errors = {}, {}, {}, {}
    with install_stop_handlers():
        for name in backends:
            if stop_requested():
                break
            t0 = time.perf_counter()
            sol = get_backend(name)(data, replace(cfg, backend=name), progress)
            if not np.isfinite(sol.wall_time_s):
                sol.wall_time_s = time.perf_counter() - t0
            solutions[name] = sol
            m, err = evaluate_with_errors(sol, data, cfg.evaluation)
            m["partial"] = bool(sol.info.get("partial", False))
            m["preprocess"] = preprocess_info
            metrics[name] = m
            timing[name] = timing_figures(sol, m["data_duration_s"])
            if err is not None:
                errors[name] = err
            if out_dir is not None:
                write_solution_csv(sol, out_dir / name / "solution.csv")
                write_json(out_dir / name / "metrics.json", m)
            log.info("%s: %.1f s wall", name, sol.wall_time_s)
    if out_dir is None:
        return CompareResult(cfg, data, solutions, metrics, timing, None)

    figures = overlay_figures(errors, data, out_dir / "figures") if errors and cfg.evaluation.figures else []
    tracks = {n: s.traj for n, s in solutions.items()}
    if data.truth is not None:
        tracks = {"truth": data.truth, **tracks}
    write_kml(tracks, out_dir / "tracks.kml")
    write_gpx(tracks, out_dir / "tracks.gpx")
    parts = [f"# fgnav comparison — {data.name}",
             f"Data: {data.duration_s:.0f} s, IMU {data.imu_rate_hz:.1f} Hz, GNSS {data.gnss_rate_hz:.2f} Hz, "
             f"{len(data.outages)} GNSS outage(s); truth: {data.meta.get('truth_source', 'reference')}.",
             "## Whole run (all)", comparison_table_markdown(metrics, "all"),
             "## From alignment + 60 s (converged)", comparison_table_markdown(metrics, "converged")]
    if data.outages:
        parts += ["## GNSS outages: maximum horizontal error per outage", outage_table_markdown(metrics)]
    parts += ["## Timing", timing_table_markdown(timing)]
    for name, m in metrics.items():
        parts += [f"## {name}", section_table_markdown(m)]
        if m.get("consistency"):
            parts += [consistency_table_markdown(m)]
    md = "\n\n".join(parts) + "\n"
    atomic_write_text(out_dir / "report.md", md + "".join(f"\n![{p.stem}](figures/{p.name})\n" for p in figures))
    atomic_write_text(out_dir / "report.html", _html_page(f"fgnav comparison — {data.name}", md, figures))
    write_json(out_dir / "comparison.json", {"dataset": data.name, "backends": list(metrics), "metrics": metrics,
                                             "timing": timing,
                                             "partial": any(m.get("partial") for m in metrics.values())
                                             or len(metrics) < len(tuple(backends))})
    return CompareResult(cfg, data, solutions, metrics, timing, out_dir)
