"""The campaign report: ``report.md`` and a self-contained ``report.html`` (figures embedded as base64, by the
HTML helper of ``fgnav compare``): error distributions per backend, filter vs smoother per task, failures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..compare import html_page  # the Markdown -> self-contained HTML helper of `fgnav compare` (one copy)
from ..util import atomic_write_text

FIG_DIR = "figures"
#: distribution panels: table column -> axis label
DIST_COLUMNS = {"horiz_rms_m": "horizontal RMS [m]", "up_rms_m": "up RMS [m]", "heading_rms_deg": "heading RMS [deg]"}


def _plt():
    # deferred: matplotlib (Agg) only when a report is written
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _values(rows: list[dict], col: str, backend: str) -> np.ndarray:
    v = [r.get(col) for r in rows if r.get("backend") == backend and r.get("status") == "ok"]
    a = np.array([np.nan if x is None else float(x) for x in v], float)
    return a[np.isfinite(a)]


def _save(fig, out_dir: Path, stem: str) -> str:
    from ..util import atomic_open

    (out_dir / FIG_DIR).mkdir(parents=True, exist_ok=True)
    with atomic_open(out_dir / FIG_DIR / f"{stem}.png", "wb", encoding=None) as f:
        fig.savefig(f, format="png", dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return f"{FIG_DIR}/{stem}.png"


def distribution_figure(rows: list[dict], out_dir: Path) -> str | None:
    """Box plots of the converged-section errors per backend over the campaign's tasks."""
    backends = sorted({r["backend"] for r in rows if r.get("status") == "ok"})
    if not backends:
        return None
    plt = _plt()
    fig, axes = plt.subplots(1, len(DIST_COLUMNS), figsize=(11, 3.4))
    for ax, (col, label) in zip(axes, DIST_COLUMNS.items()):
        data = [_values(rows, col, b) for b in backends]
        keep = [(b, d) for b, d in zip(backends, data) if d.size]
        if keep:
            ax.boxplot([d for _, d in keep], tick_labels=[b for b, _ in keep], showmeans=True)
            for i, (_, d) in enumerate(keep, start=1):
                ax.plot(np.full(d.size, i) + np.linspace(-0.08, 0.08, d.size), d, ".", alpha=0.5, color="k")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.suptitle("error distribution per backend (section converged, one point per task)")
    fig.tight_layout()
    return _save(fig, out_dir, "distributions")


def filter_smoother_figure(rows: list[dict], out_dir: Path) -> str | None:
    """Per task: the causal (filter) horizontal RMS against the smoothed one, where the task has both."""
    pts = [(r.get("horiz_rms_m"), r.get("smoothed_horiz_rms_m"), r["backend"]) for r in rows
           if r.get("status") == "ok" and r.get("smoothed_horiz_rms_m") is not None
           and r.get("horiz_rms_m") is not None]
    if not pts:
        return None
    plt = _plt()
    fig, ax = plt.subplots(figsize=(4.6, 4.2))
    for b in sorted({p[2] for p in pts}):
        f = np.array([p[0] for p in pts if p[2] == b], float)
        s = np.array([p[1] for p in pts if p[2] == b], float)
        ax.plot(f, s, "o", label=b, alpha=0.7)
    lim = max(max(p[0], p[1]) for p in pts) * 1.1
    ax.plot([0, lim], [0, lim], "k--", lw=0.8, label="equal")
    ax.set_xlim(0, lim)
    ax.set_ylim(0, lim)
    ax.set_xlabel("filter horizontal RMS [m]")
    ax.set_ylabel("smoother horizontal RMS [m]")
    ax.legend()
    ax.grid(alpha=0.3)
    return _save(fig, out_dir, "filter_vs_smoother")


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "—"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def summary_markdown(rows: list[dict]) -> str:
    """Per backend: tasks ok / failed, median and worst horizontal RMS, median smoothed RMS."""
    lines = ["| backend | ok | failed | median horiz RMS [m] | worst [m] | median smoothed [m] |",
             "|---|---:|---:|---:|---:|---:|"]
    for b in sorted({r["backend"] for r in rows}):
        h = _values(rows, "horiz_rms_m", b)
        s = _values(rows, "smoothed_horiz_rms_m", b)
        n_ok = sum(r.get("status") == "ok" for r in rows if r["backend"] == b)
        n_bad = sum(r.get("status") == "failed" for r in rows if r["backend"] == b)
        lines.append(f"| {b} | {n_ok} | {n_bad} | {_fmt(float(np.median(h)) if h.size else None)} | "
                     f"{_fmt(float(h.max()) if h.size else None)} | "
                     f"{_fmt(float(np.median(s)) if s.size else None)} |")
    return "\n".join(lines)


def tasks_markdown(rows: list[dict]) -> str:
    """One line per task: its overrides, status and main figures."""
    set_cols = sorted({k for r in rows for k in r if k.startswith("set.")})
    head = ["task", "backend", "seed", *[c[4:] for c in set_cols], "status", "horiz RMS [m]", "smoothed [m]",
            "heading RMS [deg]", "warnings", "re-inits", "wall [s]"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["task_id"], r["backend"], r.get("seed"), *[r.get(c) for c in set_cols], r.get("status"),
                 r.get("horiz_rms_m"), r.get("smoothed_horiz_rms_m"), r.get("heading_rms_deg"),
                 r.get("n_warnings"), r.get("reinitialisations"), r.get("wall_s")]
        lines.append("| " + " | ".join(_fmt(c) for c in cells) + " |")
    return "\n".join(lines)


def failures_markdown(rows: list[dict]) -> str:
    bad = [r for r in rows if r.get("status") == "failed"]
    if not bad:
        return "No task failed."
    return "\n".join(f"- `{r['task_id']}`: {r.get('error')}" for r in bad)


def write_report(title: str, sections: list[tuple[str, str]], out_dir: Path) -> list[Path]:
    """``report.md`` + self-contained ``report.html`` from ``(heading, markdown)`` sections."""
    md = f"# {title}\n\n" + "\n\n".join(f"## {h}\n\n{body}" for h, body in sections) + "\n"
    return [atomic_write_text(out_dir / "report.md", md),
            atomic_write_text(out_dir / "report.html", html_page(title, md, out_dir))]


def write_sweep_report(rows: list[dict], out_dir: Path, title: str = "fgnav campaign") -> list[Path]:
    """The sweep report: summary, distributions, filter vs smoother, every task, failures."""
    out_dir = Path(out_dir)
    n = {s: sum(r.get("status") == s for r in rows) for s in ("ok", "failed", "pending")}
    sections = [("Summary", f"{len(rows)} tasks: {n['ok']} ok, {n['failed']} failed, {n['pending']} not run. "
                            "Figures over the section `converged` (alignment + the configured delay to the end).\n\n"
                 + summary_markdown(rows))]
    figs = []
    for stem, fn, caption in (("distributions", distribution_figure, "error distribution per backend"),
                              ("filter_vs_smoother", filter_smoother_figure, "filter vs smoother per task")):
        src = fn(rows, out_dir)
        if src is not None:
            figs.append(f"![{caption}]({src})")
    if figs:
        sections.append(("Figures", "\n\n".join(figs)))
    sections += [("Tasks", tasks_markdown(rows)), ("Failures", failures_markdown(rows))]
    return write_report(title, sections, out_dir)
