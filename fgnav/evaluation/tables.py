"""Markdown tables from ``metrics.json`` dicts: the thesis Table 5-4 layout per section, a one-row-per-backend
comparison and a per-outage table. The tables are padded so that they read well in a terminal too.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from .errors import ERROR_COLUMNS

#: row labels of the Table 5-4 layout
ROW_LABELS = {
    "north_m": "North (m)", "east_m": "East (m)", "up_m": "Up (m)",
    "vel_north_mps": "Velocity N (m/s)", "vel_east_mps": "Velocity E (m/s)", "vel_up_mps": "Velocity U (m/s)",
    "roll_deg": "Roll (deg)", "pitch_deg": "Pitch (deg)", "heading_deg": "Heading (deg)",
}
NA = "n/a"


def _fmt(v, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return NA
    text = f"{v:.{digits}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def markdown_table(header: Sequence[str], rows: Sequence[Sequence[str]], align: Sequence[str] | None = None) -> str:
    """A padded Markdown pipe table; ``align`` per column ``"l"`` or ``"r"`` (default: first left, rest right)."""
    n = len(header)
    align = list(align) if align else ["l"] + ["r"] * (n - 1)
    width = [max([len(header[j])] + [len(r[j]) for r in rows]) for j in range(n)]
    width = [max(w, 3) for w in width]

    def line(cells):
        out = [c.ljust(w) if a == "l" else c.rjust(w) for c, w, a in zip(cells, width, align)]
        return "| " + " | ".join(out) + " |"

    sep = ["-" * (w - 1) + (":" if a == "r" else "-") for w, a in zip(width, align)]
    return "\n".join([line(header), "|" + "|".join(f" {s} " for s in sep) + "|", *[line(r) for r in rows]])


def error_table_markdown(metrics: Mapping, section: str = "all") -> str:
    """Thesis Table 5-4 for one section: rows north … heading, columns mean / std / RMS, and a summary line."""
    sec = metrics.get("errors", {}).get(section)
    if sec is None:
        return f"(no section {section!r})"
    rows = []
    for q in ERROR_COLUMNS:
        s = sec.get(q) or {}
        rows.append([ROW_LABELS[q], _fmt(s.get("mean")), _fmt(s.get("std")), _fmt(s.get("rms"))])
    table = markdown_table(["", "Mean", "Std. Dev", "RMS"], rows)
    h = sec.get("horizontal_m") or {}
    summary = (f"Horizontal (m): RMS {_fmt(h.get('rms'))}, p50 {_fmt(h.get('p50'))}, p95 {_fmt(h.get('p95'))}, "
               f"max {_fmt(h.get('max'))}; 3-D RMS {_fmt(sec.get('rms_3d_m'))} m; {sec.get('n_epochs', 0)} epochs")
    return table + "\n\n" + summary


def _section_title(metrics: Mapping, name: str) -> str:
    b = (metrics.get("sections") or {}).get(name)
    t0 = metrics.get("t_display0_s") or 0.0
    if not b or b.get("t_start_s") is None or b.get("t_end_s") is None:
        return name
    return f"{name} ({b['t_start_s'] - t0:.1f} s – {b['t_end_s'] - t0:.1f} s)"


#: what the innovation table shows (table.md and the compare report)
INNOVATION_NOTE = ("Normalised innovations of the accepted measurements per kind: NIS per degree of freedom and "
                   "rms(ν/σ) are ≈ 1 when the reported sigmas match; sigma scale = √(NIS/dof).")


def section_table_markdown(metrics: Mapping) -> str:
    """All sections of one run as Table 5-4 tables, then the outage and consistency summaries (Markdown)."""
    parts = [f"# {metrics.get('backend', '?')} on {metrics.get('dataset', '?')}",
             f"Differences solution − reference at the {metrics.get('reference_point') or '?'} point, "
             f"evaluated at {_fmt(metrics.get('evaluation_rate_hz'), 1)} Hz (0 = every epoch); "
             f"times on the display clock."]
    for name in metrics.get("errors", {}):
        parts += [f"## {_section_title(metrics, name)}", error_table_markdown(metrics, name)]
    if metrics.get("outages"):
        parts += ["## GNSS outages", "Maximum horizontal error [m] inside each outage (every solution epoch).",
                  outage_table_markdown({metrics.get("backend", "?"): metrics})]
    cons = (metrics.get("consistency") or {}).get("all")
    if cons and any(v is not None for v in cons.get("nees_per_dof", {}).values()):
        parts += ["## Consistency", consistency_table_markdown(metrics)]
    inn = metrics.get("innovation_consistency") or {}
    if inn:
        parts += ["## Innovation consistency", INNOVATION_NOTE,
                  innovation_table_markdown({metrics.get("backend", "?"): inn}), *inn.get("messages", [])]
    return "\n\n".join(parts)


def innovation_table_markdown(rows: dict[str, dict]) -> str:
    """One row per (run label, kind): dof, epochs, rejected %, NIS/dof, rms(ν/σ), suggested scale, verdict."""
    body = []
    for label, block in rows.items():
        for kind, st in block.items():
            if kind == "messages":
                continue
            rej = st.get("rejected_fraction")
            body.append([label, kind, str(st["dof"]), str(st["n_epochs"]), _fmt(None if rej is None else 100 * rej, 1),
                         _fmt(st.get("nis_per_dof"), 2), _fmt(st.get("rms_normalized"), 2),
                         _fmt(st.get("suggested_sigma_scale"), 2), st["verdict"]])
    return markdown_table(["run", "kind", "dof", "epochs", "rejected %", "NIS/dof", "rms(ν/σ)", "sigma scale",
                           "verdict"], body)


def consistency_table_markdown(metrics: Mapping) -> str:
    """rms(error/σ) per quantity and NEES per degree of freedom (rows), one column per section (≈ 1 when the
    solution's sigmas are consistent with its errors)."""
    cons = metrics.get("consistency") or {}
    names = list(cons)
    rows = []
    for q in ERROR_COLUMNS:
        rows.append([f"rms(e/σ) {ROW_LABELS[q].split(' (')[0]}",
                     *[_fmt(cons[n].get("rms_normalized", {}).get(q), 2) for n in names]])
    for g in ("position", "velocity", "attitude"):
        rows.append([f"NEES/dof {g}", *[_fmt(cons[n].get("nees_per_dof", {}).get(g), 2) for n in names]])
    return markdown_table(["", *names], rows)


def _vel_rms(sec: Mapping):
    vals = [(sec.get(q) or {}).get("rms") for q in ("vel_north_mps", "vel_east_mps", "vel_up_mps")]
    if any(v is None for v in vals):
        return None
    # 3-D velocity RMS: sqrt(mean(vN² + vE² + vU²)) = sqrt(Σ rms_i²) over the same epochs
    return math.sqrt(sum(v * v for v in vals))


def comparison_table_markdown(rows: Mapping[str, Mapping] | Sequence[Mapping], section: str = "all",
                              title: bool = True) -> str:
    """One row per backend: horizontal RMS / p95, up RMS, 3-D velocity RMS, roll / pitch / heading RMS.

    ``rows`` maps a row label to a ``metrics.json`` dict (or is a list of them, labelled by backend); with
    ``title`` the table is preceded by a line naming the dataset and the section.
    """
    if not isinstance(rows, Mapping):
        rows = {m.get("backend", f"#{i}"): m for i, m in enumerate(rows)}
    header = ["backend", "horiz RMS m", "horiz p95 m", "up RMS m", "vel RMS m/s", "roll RMS deg",
              "pitch RMS deg", "heading RMS deg", "epochs"]
    body = []
    for label, m in rows.items():
        sec = (m.get("errors") or {}).get(section) or {}
        h = sec.get("horizontal_m") or {}
        body.append([label, _fmt(h.get("rms")), _fmt(h.get("p95")), _fmt((sec.get("up_m") or {}).get("rms")),
                     _fmt(_vel_rms(sec)), *[_fmt((sec.get(q) or {}).get("rms")) for q in
                                            ("roll_deg", "pitch_deg", "heading_deg")],
                     str(sec.get("n_epochs", 0))])
    if not title:
        return markdown_table(header, body)
    first = next(iter(rows.values()), {})
    return f"{first.get('dataset', '?')}, section '{section}'" + "\n\n" + markdown_table(header, body)


def consistency_comparison_markdown(rows: Mapping[str, Mapping], section: str = "converged") -> str:
    """One row per backend: rms(error/σ) of every quantity and NEES per degree of freedom of position,
    velocity and attitude over ``section`` (≈ 1 when the sigmas are consistent; rows without sigmas show n/a)."""
    short = ["N", "E", "U", "vN", "vE", "vU", "roll", "pitch", "heading"]
    header = ["backend", *[f"{s}" for s in short], "NEES pos", "NEES vel", "NEES att"]
    body = []
    for label, m in rows.items():
        c = (m.get("consistency") or {}).get(section) or {}
        rn, nees = c.get("rms_normalized") or {}, c.get("nees_per_dof") or {}
        body.append([label, *[_fmt(rn.get(q), 2) for q in ERROR_COLUMNS],
                     *[_fmt(nees.get(g), 2) for g in ("position", "velocity", "attitude")]])
    return markdown_table(header, body)


def outage_table_markdown(rows: Mapping[str, Mapping] | Sequence[Mapping]) -> str:
    """Maximum horizontal error [m] inside each GNSS outage, one column per row label, then mean / RMS / worst
    over the outages; labels without an evaluated epoch inside an outage (the raw GNSS fixes) are left out."""
    if not isinstance(rows, Mapping):
        rows = {m.get("backend", f"#{i}"): m for i, m in enumerate(rows)}
    labels = [k for k, m in rows.items() if (m.get("outages") or {}).get("n_evaluated")]
    if not labels:
        return ("(no evaluated epoch inside the GNSS outages)" if any(m.get("outages") for m in rows.values())
                else "(no GNSS outages)")
    ref = rows[labels[0]]
    t0 = ref.get("t_display0_s") or 0.0
    per_ref = ref["outages"]["per_outage"]
    header = ["outage", "start s", "duration s", *labels]
    body = []
    for i, o in enumerate(per_ref):
        cells = [str(i + 1), f"{o['t_start_s'] - t0:.1f}", f"{o['duration_s']:.1f}"]
        for k in labels:
            per = rows[k]["outages"]["per_outage"]
            cells.append(_fmt(per[i]["max_horizontal_m"]) if i < len(per) else NA)
        body.append(cells)
    for key, name in (("mean_max_horizontal_m", "mean"), ("rms_max_horizontal_m", "RMS"),
                      ("worst_max_horizontal_m", "worst")):
        body.append([name, "", "", *[_fmt(rows[k]["outages"].get(key)) for k in labels]])
    return markdown_table(header, body)


__all__ = ["ROW_LABELS", "markdown_table", "error_table_markdown", "section_table_markdown",
           "consistency_table_markdown", "innovation_table_markdown", "comparison_table_markdown", "consistency_comparison_markdown",
           "outage_table_markdown"]
