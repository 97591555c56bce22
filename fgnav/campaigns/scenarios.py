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
    inside 3 sigma    runs with ≥ 95 % of converged epochs inside 3σ on north, east and up
"""

from __future__ import annotations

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


def _inside_3sigma(res) -> dict:
    """Share of converged epochs with |error| ≤ 3σ per position axis (NaN-sigma epochs left out)."""
    from ..evaluation import solution_errors

    sec = (res.metrics.get("sections") or {}).get("converged") or {}
    out = {f"inside3s_{a}": None for a in AXES}
    if res.dataset.truth is None or not sec:
        return out
    err = solution_errors(res.solution, res.dataset, res.config.evaluation)
    t = err["t_s"].to_numpy(float)
    sel = (t >= sec["t_start_s"]) & (t <= sec["t_end_s"])
    for a, sig in zip(AXES, ("sigma_north_m", "sigma_east_m", "sigma_up_m")):
        e, s = err[a].to_numpy(float)[sel], err[sig].to_numpy(float)[sel]
        ok = np.isfinite(e) & np.isfinite(s)
        out[f"inside3s_{a}"] = float(np.mean(np.abs(e[ok]) <= 3.0 * s[ok])) if ok.any() else None
    return out


def scenario_columns(res, folder) -> dict:
    """The ``after_run`` hook: the scenario's facts and the campaign metrics of one run (table columns)."""
    spec = res.dataset.meta.get("scenario", {})
    raw = ((res.gnss_metrics or {}).get("errors", {}).get("converged") or {}).get("horizontal_m") or {}
    info = res.solution.run_info
    return {"scenario_seed": spec.get("seed"), "platform": spec.get("platform"), "grade": spec.get("grade"),
            "gnss_condition": spec.get("gnss_condition"), "raw_horiz_rms_m": raw.get("rms"),
            "n_divergences": len(info.divergences), **_inside_3sigma(res)}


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


def _facts(df: pd.DataFrame) -> pd.DataFrame:
    """Platform, grade and GNSS condition per scenario seed (from the generator, also for failed runs)."""
    seeds = sorted(df["seed_"].unique())
    specs = [draw_spec(int(s)) for s in seeds]
    return pd.DataFrame({"seed_": seeds, "platform_": [s.platform for s in specs],
                         "grade_": [s.grade for s in specs], "gnss_": [s.gnss_condition for s in specs]})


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

    def last_line(self) -> str:
        return (f"scenarios {self.n_scenarios}, divergence-free {self.divergence_free_pct:.1f} %, filter <= raw "
                f"{self.filter_le_raw_pct:.1f} %, smoother <= filter {self.smoother_le_filter_pct:.1f} %, inside "
                f"3 sigma {self.inside_3sigma_pct:.1f} %")


def _table(df: pd.DataFrame, pairs: pd.DataFrame) -> str:
    head = ("| platform | grade | scenarios | runs | failed | divergence-free % | filter <= raw % | smoother <= filter % "
            "| inside 3σ % | median filter RMS m | median raw RMS m |")
    lines = [head, "|" + "---|" * 11]
    keys = sorted(set(zip(df["platform_"], df["grade_"]))) + [("all", "all")]
    for plat, grade in keys:
        g = df if plat == "all" else df[(df["platform_"] == plat) & (df["grade_"] == grade)]
        p = pairs[pairs["seed_"].isin(g["seed_"])]
        f = g[g["backend"].isin(FILTERS)]
        med_f = pd.to_numeric(f["horiz_rms_m"], errors="coerce").median() if "horiz_rms_m" in f else np.nan
        med_r = pd.to_numeric(f["raw_horiz_rms_m"], errors="coerce").median() if "raw_horiz_rms_m" in f else np.nan
        lines.append(f"| {plat} | {grade} | {g['seed_'].nunique()} | {len(g)} | {int((~g['ok']).sum())} | "
                     f"{_pct(g['div_free']):.0f} | {_pct(f['filter_le_raw']):.0f} | {_pct(p['le']):.0f} | "
                     f"{_pct(g['inside3s']):.0f} | {med_f:.2f} | {med_r:.2f} |")
    return "\n".join(lines)


def summarize(rows: list[dict]) -> Summary:
    """The campaign's shares over all runs (see the module docstring) and the table by platform and grade."""
    df = _runs(rows)
    df = df.merge(_facts(df), on="seed_")
    pairs = _smoother_pairs(df)
    filt = df[df["backend"].isin(FILTERS)]
    return Summary(int(df["seed_"].nunique()), _pct(df["div_free"]), _pct(filt["filter_le_raw"]),
                   _pct(pairs["le"]), _pct(df["inside3s"]), _table(df, pairs), int((~df["ok"]).sum()))
