"""The randomized scenario campaign (issue 13) on the sweep engine: one task = one ``fgnav run`` of one scenario.

- :func:`write_campaign` writes ``scenario.toml`` (the ``scenario`` dataset kind) and ``spec.toml`` (one
  ``[[cases]]`` entry per scenario seed with :func:`fgnav.sim.scenarios.scenario_overrides`), so that
  ``fgnav sweep <out>/spec.toml --out <out>`` reproduces every run;
- :func:`run_scenarios` runs those tasks with :func:`scenario_columns` as the tasks' ``after_run`` hook (extra
  table columns: the scenario's platform, grade and GNSS condition, the raw fixes' RMS, divergences and the
  share of epochs inside 3σ per position axis);
- :func:`summarize` turns the table into the per-platform/grade table and the campaign's shares.

Shares (percent; a failed run counts as a miss everywhere it takes part):
    divergence-free   runs without a divergence event or re-initialisation
    filter <= raw     filter runs (ekf, isam2) whose converged horizontal RMS ≤ the raw fixes' over the same span
    smoother <= filter  pairs ekf-rts vs ekf, batch vs isam2 and isam2-smoothed vs isam2 on one scenario
    inside 3 sigma    runs with ≥ 95 % of converged epochs inside 3σ on each of north, east and up (σ the
                      estimator's own sigma at the evaluated solution row, :func:`_inside_3sigma`)
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
import pandas as pd

from ..sim.scenarios import draw_spec, scenario_overrides
from ..util import atomic_write_text
from .engine import EngineOptions
from .sweep import SweepResult, run_campaign_tasks
from .spec import load_spec
from .tasks import TaskHooks, run_task

FILTERS = ("ekf", "isam2")
#: (smoother, filter) pairs of backend names; "isam2:smoothed" is isam2's own smoothed trajectory
SMOOTHER_PAIRS = (("ekf-rts", "ekf"), ("batch", "isam2"), ("isam2:smoothed", "isam2"))
#: share of converged epochs that must lie inside 3σ on every position axis
INSIDE_3SIGMA_SHARE = 0.95
AXES = ("north_m", "east_m", "up_m")
SEED_COLUMN = "set.dataset.options.seed"
#: per-run diagnostic columns of :func:`scenario_columns` carried into the failure list
DIAGNOSTIC_COLUMNS = ("worst_horiz_m", "t_worst_s", "heading_err0_deg", "sigma_heading0_deg", "nrms_heading_deg",
                      "align_quality", "gnss_rejected_frac", "gate_resets", "reinitialisations")
BASE_CONFIG = """# the randomized scenario campaign (issue 13): every value comes from the scenario's [[cases]] entry
backend = "ekf"

[dataset]
name = "scenario"
kind = "scenario"
options = { seed = 1 }

[evaluation]
figures = false
"""


def scenario_seeds(n: int, seed_set: int = 0) -> list[int]:
    """The ``n`` scenario seeds of seed set ``seed_set``: ``seed_set × 100000 + 1 … + n``."""
    return [seed_set * 100000 + i for i in range(1, n + 1)]


def write_campaign(out_dir: Path, seeds: list[int], backends: list[str]) -> Path:
    """Write ``scenario.toml`` and ``spec.toml`` into ``out_dir``; returns the spec's path."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "scenario.toml", BASE_CONFIG)
    lines = ["[campaign]", 'name = "scenarios"', 'configs = ["scenario.toml"]',
             "backends = [" + ", ".join(f'"{b}"' for b in backends) + "]", ""]
    for s in seeds:
        lines.append("[[cases]]")
        for k, v in scenario_overrides(draw_spec(s)).items():
            lines.append(f'"{k}" = {_toml_value(v)}')
        lines.append("")
    path = out_dir / "spec.toml"
    atomic_write_text(path, "\n".join(lines))
    return path


def _toml_value(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, bool):
        return "true" if v else "false"
    return repr(v)


def _inside_3sigma(err: pd.DataFrame, sel: np.ndarray) -> dict:
    """Per position axis over the selected (converged) epochs: the share with |error| ≤ 3σ (``inside3s_*``)
    and the RMS of error / σ (``nrms_*``, 1 for honest sigmas; also ``nrms_heading_deg``), σ being the
    estimator's own reported sigma at the same solution row as the error (no interpolation:
    :func:`fgnav.evaluation.solution_errors` evaluates the solution rows nearest to the evaluation grid and
    interpolates only the 10 Hz truth). NaN-sigma epochs are left out."""
    out = {f"{k}_{a}": None for k in ("inside3s", "nrms") for a in AXES}
    out["nrms_heading_deg"] = None
    for a in (*AXES, "heading_deg"):
        e, s = err[a].to_numpy(float)[sel], err[f"sigma_{a}"].to_numpy(float)[sel]
        ok = np.isfinite(e) & np.isfinite(s) & (s > 0)
        if ok.any():
            if a in AXES:
                out[f"inside3s_{a}"] = float(np.mean(np.abs(e[ok]) <= 3.0 * s[ok]))
            out[f"nrms_{a}"] = float(np.sqrt(np.mean((e[ok] / s[ok]) ** 2)))
    return out


def _error_columns(res, t0: float) -> dict:
    """The 3σ columns (:func:`_inside_3sigma`) and, for the diagnosis: the largest converged horizontal error
    and its time after the first fix (``worst_horiz_m``, ``t_worst_s``), and the heading error and sigma at
    the first evaluated epoch (``heading_err0_deg``, ``sigma_heading0_deg``: for a filter, the alignment's
    honesty; for a smoother, the smoothed start)."""
    from ..evaluation import solution_errors

    sec = (res.metrics.get("sections") or {}).get("converged") or {}
    out = {"worst_horiz_m": None, "t_worst_s": None, "heading_err0_deg": None, "sigma_heading0_deg": None}
    if res.dataset.truth is None or not sec:
        return {**out, **_inside_3sigma(pd.DataFrame(columns=[*AXES, "heading_deg"]), np.zeros(0, bool))}
    err = solution_errors(res.solution, res.dataset, res.config.evaluation).reindex(
        columns=["t_s", *AXES, "heading_deg", *(f"sigma_{a}" for a in (*AXES, "heading_deg"))])
    t = err["t_s"].to_numpy(float)
    sel = (t >= sec["t_start_s"]) & (t <= sec["t_end_s"])
    if len(err):
        out.update(heading_err0_deg=_num(err["heading_deg"].iloc[0]),
                   sigma_heading0_deg=_num(err["sigma_heading_deg"].iloc[0]))
    horiz = np.hypot(err["north_m"].to_numpy(float), err["east_m"].to_numpy(float))[sel]
    if np.isfinite(horiz).any():
        k = int(np.nanargmax(horiz))
        out.update(worst_horiz_m=float(horiz[k]), t_worst_s=float(t[sel][k] - t0))
    return {**out, **_inside_3sigma(err, sel)}


def _num(x) -> float | None:
    x = float(x)
    return x if np.isfinite(x) else None


def _gnss_counts(info) -> dict:
    """GNSS position fixes rejected by the gate (``gnss_rejected``, and the share of all fixes offered) and the
    re-admissions after a run of rejections (``gate_resets``, every kind)."""
    c = info.counts
    rej, used = int(c.rejected.get("gnss_pos", 0)), int(c.updates.get("gnss_pos", 0))
    return {"gnss_rejected": rej, "gnss_rejected_frac": rej / (rej + used) if rej + used else None,
            "gate_resets": int(sum(c.gate_resets.values()))}


def scenario_columns(res, folder) -> dict:
    """The ``after_run`` hook: the scenario's facts and the campaign metrics of one run (table columns), and
    diagnostic columns: ``divergence_reasons`` (the first two divergences' times after the first fix and
    reasons), ``align_quality`` and :func:`_error_columns`, :func:`_gnss_counts`."""
    spec = res.dataset.meta.get("scenario", {})
    raw = ((res.gnss_metrics or {}).get("errors", {}).get("converged") or {}).get("horizontal_m") or {}
    info = res.solution.run_info
    t0 = float(res.dataset.gnss["t_s"].iloc[0]) if len(res.dataset.gnss) else 0.0
    why = "; ".join(f"{d.t_detected_s - t0:.0f} s: {d.reason}" for d in info.divergences[:2])
    return {"scenario_seed": spec.get("seed"), "platform": spec.get("platform"), "grade": spec.get("grade"),
            "gnss_condition": spec.get("gnss_condition"), "raw_horiz_rms_m": raw.get("rms"),
            "n_divergences": len(info.divergences), "divergence_reasons": why[:300],
            "align_quality": info.alignment.quality if info.alignment is not None else None,
            **_gnss_counts(info), **_error_columns(res, t0)}


@dataclass(frozen=True)
class ScenarioRun:
    """What :func:`run_scenarios` returns: the sweep result and the spec file it ran."""

    sweep: SweepResult
    spec_path: Path


def run_scenarios(out_dir: Path, seeds: list[int], backends: list[str], opts: EngineOptions) -> ScenarioRun:
    """Write the campaign and run its tasks on the engine (finished tasks are skipped)."""
    spec_path = write_campaign(out_dir, seeds, backends)
    spec = load_spec(spec_path)
    fn = partial(run_task, hooks=TaskHooks(after_run=scenario_columns))
    return ScenarioRun(run_campaign_tasks(spec.tasks, Path(out_dir), opts, fn=fn), spec_path)


# --- summary -------------------------------------------------------------------------------------------------------

def _runs(rows: list[dict]) -> pd.DataFrame:
    df = pd.DataFrame(rows)
    df["seed_"] = df[SEED_COLUMN].astype(int)
    ok = df["status"] == "ok"
    df["ok"] = ok
    div = pd.to_numeric(df.get("n_divergences"), errors="coerce").fillna(0)
    re = pd.to_numeric(df.get("reinitialisations"), errors="coerce").fillna(0)
    df["div_free"] = ok & (div == 0) & (re == 0)
    shares = [pd.to_numeric(df.get(f"inside3s_{a}"), errors="coerce") for a in AXES]
    df["inside3s"] = ok & np.logical_and.reduce([s >= INSIDE_3SIGMA_SHARE for s in shares])
    h = pd.to_numeric(df.get("horiz_rms_m"), errors="coerce")
    raw = pd.to_numeric(df.get("raw_horiz_rms_m"), errors="coerce")
    df["filter_le_raw"] = ok & (h <= raw)
    return df


def _fault_labels(spec) -> str:
    """The scenario's GNSS faults as short labels (``outage>=60s``, ``outage``, ``cluster``, ``jump``,
    ``offset``, ``outliers``), comma-separated; ``none`` without any."""
    f = spec.faults
    out = []
    if f.outages:
        out.append("outage>=60s" if max(d for _, d in f.outages) >= 60.0 else "outage")
    out += [name for name, on in (("cluster", f.cluster is not None), ("jump", f.jump is not None),
                                  ("offset", f.time_offset_s != 0.0), ("outliers", f.outlier_fraction > 0))
            if on]
    return ",".join(out) or "none"


def _facts(df: pd.DataFrame) -> pd.DataFrame:
    """Platform, grade, GNSS condition and faults per scenario seed (from the generator, also for failed runs)."""
    seeds = sorted(df["seed_"].unique())
    specs = [draw_spec(int(s)) for s in seeds]
    return pd.DataFrame({"seed_": seeds, "platform_": [s.platform for s in specs],
                         "grade_": [s.grade for s in specs], "gnss_": [s.gnss_condition for s in specs],
                         "faults_": [_fault_labels(s) for s in specs],
                         "outages_": [tuple(s.faults.outages) for s in specs]})


def _smoother_pairs(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (scenario, pair): ``le`` True when the smoother's RMS ≤ the filter's (failed: False)."""
    by = {b: g.set_index("seed_") for b, g in df.groupby("backend")}
    out = []
    for sm, fi in SMOOTHER_PAIRS:
        base, col = (sm.split(":")[0], "smoothed_horiz_rms_m") if ":" in sm else (sm, "horiz_rms_m")
        if base not in by or fi not in by or (col not in by[base].columns):
            continue
        a, b = by[base], by[fi]
        for s in a.index.intersection(b.index):
            x = pd.to_numeric(pd.Series([a.at[s, col]]), errors="coerce").iloc[0]
            y = pd.to_numeric(pd.Series([b.at[s, "horiz_rms_m"]]), errors="coerce").iloc[0]
            ok = bool(a.at[s, "ok"] and b.at[s, "ok"])
            out.append({"seed_": s, "pair": sm, "le": ok and bool(x <= y)})
    return pd.DataFrame(out, columns=["seed_", "pair", "le"])


def _pct(x) -> float:
    x = np.asarray(x, bool)
    return float(100.0 * x.mean()) if x.size else float("nan")


@dataclass(frozen=True)
class Summary:
    """The campaign's shares [%] and the per-platform/grade table (Markdown)."""

    n_scenarios: int
    divergence_free_pct: float
    filter_le_raw_pct: float
    smoother_le_filter_pct: float
    inside_3sigma_pct: float
    table_md: str
    n_failed: int

    failures: pd.DataFrame | None = None

    def last_line(self) -> str:
        return (f"scenarios {self.n_scenarios}, divergence-free {self.divergence_free_pct:.1f} %, filter <= raw "
                f"{self.filter_le_raw_pct:.1f} %, smoother <= filter {self.smoother_le_filter_pct:.1f} %, inside "
                f"3 sigma {self.inside_3sigma_pct:.1f} %")


TABLE_HEAD = ("| {key} | scenarios | runs | failed | divergence-free % | filter <= raw % | smoother <= filter % "
              "| inside 3σ % | median filter RMS m | median raw RMS m |")


def _row(label: str, g: pd.DataFrame, pairs: pd.DataFrame) -> str:
    p = pairs[pairs["seed_"].isin(g["seed_"])]
    f = g[g["backend"].isin(FILTERS)]
    med_f = pd.to_numeric(f["horiz_rms_m"], errors="coerce").median() if "horiz_rms_m" in f else np.nan
    med_r = pd.to_numeric(f["raw_horiz_rms_m"], errors="coerce").median() if "raw_horiz_rms_m" in f else np.nan
    return (f"| {label} | {g['seed_'].nunique()} | {len(g)} | {int((~g['ok']).sum())} | "
            f"{_pct(g['div_free']):.0f} | {_pct(f['filter_le_raw']):.0f} | {_pct(p['le']):.0f} | "
            f"{_pct(g['inside3s']):.0f} | {med_f:.2f} | {med_r:.2f} |")


def _table(df: pd.DataFrame, pairs: pd.DataFrame) -> str:
    """Markdown tables: by platform and grade, then by GNSS condition and by fault (a scenario with several
    faults counts under each)."""
    lines = [TABLE_HEAD.format(key="platform | grade"), "|" + "---|" * 11]
    for plat, grade in sorted(set(zip(df["platform_"], df["grade_"]))):
        lines.append(_row(f"{plat} | {grade}", df[(df["platform_"] == plat) & (df["grade_"] == grade)], pairs))
    lines += [_row("all | all", df, pairs), "", TABLE_HEAD.format(key="GNSS condition"), "|" + "---|" * 10]
    for cond in sorted(df["gnss_"].unique()):
        lines.append(_row(cond, df[df["gnss_"] == cond], pairs))
    labels = df["faults_"].str.split(",")
    for fault in ("none", "outage", "outage>=60s", "outliers", "cluster", "jump", "offset"):
        g = df[labels.apply(lambda x, f=fault: f in x)]
        if len(g):
            lines.append(_row(f"fault: {fault}", g, pairs))
    return "\n".join(lines)


#: an initial heading error above this [deg] and above 3 × its reported sigma is a wrong, over-confident start
HEADING_WRONG_DEG = 10.0
#: a run whose position errors are this many of its own sigmas (RMS over the three axes) is over-confident
NRMS_OVERCONFIDENT = 1.5
#: the largest error counts as an outage's drift up to this long after the outage ends [s]
OUTAGE_TAIL_S = 10.0


def _in_outage(r) -> bool:
    """The run's largest converged error lies inside a GNSS outage of its scenario (or ≤ OUTAGE_TAIL_S after)."""
    t = pd.to_numeric(pd.Series([r.get("t_worst_s")]), errors="coerce").iloc[0]
    return bool(np.isfinite(t)) and any(a <= t <= a + d + OUTAGE_TAIL_S for a, d in r.get("outages_") or ())


def cause(r, criterion: str) -> str:
    """The likely cause of a missed criterion, from the run's diagnostic columns (first match):
    ``error: <type>`` (the run failed), ``initial heading wrong`` (|heading error| at the first epoch above
    :data:`HEADING_WRONG_DEG` and 3σ), ``divergence: <reason>`` (the first divergence's reason, without its
    numbers), ``outage drift`` (RMS above the raw fixes', whose RMS has no epoch in the outages, and the largest
    error inside an outage: :func:`_in_outage`), ``sigmas over-confident`` (outside 3σ with the errors at most
    the raw fixes' and the position NRMS above :data:`NRMS_OVERCONFIDENT`), else ``large error``."""
    if criterion == "failed":
        return "error: " + str(r.get("error") or "").split(":")[0]
    h, sig = pd.to_numeric(pd.Series([r.get("heading_err0_deg"), r.get("sigma_heading0_deg")]), errors="coerce")
    if np.isfinite(h) and abs(h) > max(HEADING_WRONG_DEG, 3.0 * (sig if np.isfinite(sig) else 0.0)):
        return "initial heading wrong"
    if criterion == "divergence":
        reason = re.sub(r"^\d+ s: ", "", str(r.get("divergence_reasons") or ""))
        return "divergence: " + re.split(r" at t| \(|;", reason)[0]
    nrms = pd.to_numeric(pd.Series([r.get(f"nrms_{a}") for a in AXES]), errors="coerce").dropna().to_numpy()
    h_rms, raw = pd.to_numeric(pd.Series([r.get("horiz_rms_m"), r.get("raw_horiz_rms_m")]), errors="coerce")
    over = nrms.size > 0 and np.sqrt(np.mean(nrms**2)) > NRMS_OVERCONFIDENT
    if h_rms > raw and _in_outage(r):
        return "outage drift"
    if criterion == "outside 3σ" and h_rms <= raw and over:
        return "sigmas over-confident"
    return "large error"


def _missed(r) -> list[tuple[str, str]]:
    """The criteria one run misses, with a detail: [(criterion, detail)]."""
    if not r["ok"]:
        return [("failed", str(r.get("error", ""))[:200])]
    miss = []
    if not r["div_free"]:
        miss.append(("divergence", str(r.get("divergence_reasons", "") or "")[:200]))
    if r["backend"] in FILTERS and not r["filter_le_raw"]:
        miss.append(("filter>raw", ""))
    if not r["inside3s"]:
        miss.append(("outside 3σ", ""))
    return miss


def _fmt_axes(r, prefix: str, fmt: str) -> str:
    return "/".join(format(float(r.get(f"{prefix}_{a}")), fmt) if pd.notna(r.get(f"{prefix}_{a}")) else "-"
                    for a in AXES)


def failures(df: pd.DataFrame, pairs: pd.DataFrame) -> pd.DataFrame:
    """One row per (scenario, backend, criterion missed): ``divergence``, ``filter>raw``, ``smoother>filter``
    (the smoother's row), ``outside 3σ``, ``failed``; with the run's figures and its :func:`cause`."""
    cols = ["seed_", "backend", "platform_", "grade_", "gnss_", "faults_", "criterion", "cause", "horiz_rms_m",
            "raw_horiz_rms_m", *DIAGNOSTIC_COLUMNS, "nrms", "inside3s", "detail"]
    smoothers = [(p["seed_"], p["pair"]) for _, p in pairs[~pairs["le"]].iterrows()]
    todo = [(r, c, d, r["backend"]) for _, r in df.iterrows() for c, d in _missed(r)]
    for seed, pair in smoothers:  # isam2:smoothed: the row's RMS is its smoothed trajectory's
        g = df[(df["seed_"] == seed) & (df["backend"] == pair.split(":")[0])]
        r = g.iloc[0].copy() if len(g) else None
        if r is not None and ":" in pair:
            r["horiz_rms_m"] = r.get("smoothed_horiz_rms_m")
        todo += [(r, "smoother>filter", "", pair)] if r is not None else []
    out = [{**{k: r.get(k) for k in cols if k in r}, "backend": b, "criterion": c, "cause": cause(r, c),
            "nrms": _fmt_axes(r, "nrms", ".1f"), "inside3s": _fmt_axes(r, "inside3s", ".2f"), "detail": d}
           for r, c, d, b in todo]
    return pd.DataFrame(out, columns=cols)


CLASS_KEYS = ["criterion", "cause", "platform_"]
CLASS_COLUMNS = [*CLASS_KEYS, "runs", "scenarios", "backends", "grades", "gnss", "seeds", "median_rms_m",
                 "median_raw_m"]


def _joined(x) -> str:
    return ",".join(sorted(set(str(v) for v in x)))


def failure_classes(fail: pd.DataFrame, top: int = 12, n_seeds: int = 4) -> pd.DataFrame:
    """Counts of (criterion, cause, platform) among the failures, largest first: the failure classes (runs,
    scenarios, backends, grades, GNSS conditions, up to ``n_seeds`` example seeds, median RMS of the failing
    runs and of their raw fixes)."""
    if fail.empty:
        return pd.DataFrame(columns=CLASS_COLUMNS)
    g = fail.groupby(CLASS_KEYS)
    out = g.agg(runs=("seed_", "size"), scenarios=("seed_", "nunique"), backends=("backend", _joined),
                grades=("grade_", _joined), gnss=("gnss_", _joined),
                seeds=("seed_", lambda x: ",".join(str(int(v)) for v in sorted(set(x))[:n_seeds])),
                median_rms_m=("horiz_rms_m", lambda x: pd.to_numeric(x, errors="coerce").median()),
                median_raw_m=("raw_horiz_rms_m", lambda x: pd.to_numeric(x, errors="coerce").median()))
    out = out.reset_index()[CLASS_COLUMNS]
    return out.sort_values(["runs", "scenarios"], ascending=False).head(top).reset_index(drop=True)


def failure_table(classes: pd.DataFrame) -> str:
    """The failure classes as a Markdown table."""
    head = ("| criterion | cause | platform | runs | scenarios | backends | grades | GNSS | example seeds "
            "| median RMS m | median raw m |")
    lines = [head, "|" + "---|" * 11]
    for _, c in classes.iterrows():
        lines.append(f"| {c['criterion']} | {c['cause']} | {c['platform_']} | {c['runs']} | {c['scenarios']} | "
                     f"{c['backends']} | {c['grades']} | {c['gnss']} | {c['seeds']} | {c['median_rms_m']:.2f} | "
                     f"{c['median_raw_m']:.2f} |")
    return "\n".join(lines)


def summarize(rows: list[dict]) -> Summary:
    """The campaign's shares over all runs (see the module docstring), the tables by platform and grade and by
    GNSS condition, and the failures (:func:`failures`)."""
    df = _runs(rows)
    df = df.merge(_facts(df), on="seed_")
    pairs = _smoother_pairs(df)
    filt = df[df["backend"].isin(FILTERS)]
    return Summary(int(df["seed_"].nunique()), _pct(df["div_free"]), _pct(filt["filter_le_raw"]),
                   _pct(pairs["le"]), _pct(df["inside3s"]), _table(df, pairs), int((~df["ok"]).sum()),
                   failures(df, pairs))
