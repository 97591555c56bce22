"""Monte Carlo consistency: N seeds of a simulated set, the average NEES and NIS per time step against the
two-sided χ² bounds for N runs, per backend (Bar-Shalom, Li & Kirubarajan 2001, §5.4.2).

For N independent runs and a quantity of n degrees of freedom, the N-run average ε̄_k = (1/N) Σ_i ε_i,k of a
consistent estimator satisfies N ε̄_k ~ χ²(N n), so the 95 % two-sided bounds on ε̄_k are
[χ²_{0.025}(N n) / N, χ²_{0.975}(N n) / N]. NEES per run and step: ε = Σ_j (e_j / σ_j)² over the three axes of
position, velocity and attitude, with the solution's diagonal sigmas (the convention of
:func:`fgnav.evaluation.metrics.consistency_metrics`, from its error frame); NIS: the innovations table's
``nis`` (e^T S⁻¹ e with the full S) of each accepted GNSS position / velocity update (n = 3).

The built-in set ``sim-matched`` (``sim-matched-<grade>`` for the ln200 or motox grade) is a simulated car drive (:func:`fgnav.sim.trajectory.car_drive`) whose IMU is
the HG4930 grade without scale-factor and misalignment errors (white noise, Gauss-Markov bias, turn-on bias —
exactly the 15-state model) and whose GNSS fixes have white errors with honestly reported sigmas; its config
carries the simulator's noise (``ImuErrorModel.to_noise_config``), no constraints, and no deflection of the
vertical (``alignment.vertical_deflection_arcsec = 0``: the simulator's gravity is the mechanization's model). Any other config runs with
its own loader, seed by seed (``dataset.options.seed``); it is consistent only if its noise is the true one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..util import atomic_write_text
from .engine import EngineOptions, write_table
from .spec import Task
from .tasks import TaskHooks, run_task, task_dir

MATCHED_NAME = "sim-matched"
NEES_FILE, NIS_FILE = "nees.parquet", "nis.parquet"
NEES_QUANTITIES = ("position", "velocity", "attitude")
NIS_KINDS = ("gnss_pos", "gnss_vel")
CONFIDENCE = 0.95
#: white GNSS errors of the matched set (per horizontal axis / vertical) [m], [m/s]
MATCHED_GNSS_SIGMA_M = (0.3, 0.6)
MATCHED_GNSS_VEL_SIGMA_MPS = (0.03, 0.06)
#: antenna lever arm of the matched set, body FRD [m]
MATCHED_LEVER_ARM_B_M = (0.5, 0.0, -1.2)


@dataclass(frozen=True)
class MonteCarloSpec:
    """N runs (seeds ``first_seed`` ..) of ``config`` (a sim config or ``sim-matched``) per backend;
    ``duration_s`` of the matched drive; ``overrides`` (dotted keys) applied to every run."""

    config: str = MATCHED_NAME
    n_runs: int = 20
    backends: tuple = ("ekf", "isam2")
    first_seed: int = 1
    duration_s: float = 600.0
    overrides: dict = field(default_factory=dict)


# --- the matched set ------------------------------------------------------------------------------------------

#: the grades a matched set can use: ``sim-matched`` (hg4930) and ``sim-matched-<grade>``
MATCHED_GRADES = ("hg4930", "ln200", "motox")


def matched_grade(name: str) -> str | None:
    """The IMU grade of a matched set name (``sim-matched`` -> hg4930, ``sim-matched-motox`` -> motox), else None."""
    if name == MATCHED_NAME:
        return "hg4930"
    grade = name[len(MATCHED_NAME) + 1:] if name.startswith(MATCHED_NAME + "-") else None
    return grade if grade in MATCHED_GRADES else None


def _matched_models(grade: str = "hg4930"):
    """The simulator's IMU model (the grade with only the errors the 15-state model carries: white noise,
    Gauss-Markov bias, random turn-on bias; no scale factor, misalignment, quantisation, jitter, fixed turn-on
    mean) and the GNSS error model (white, honest sigmas) of a matched set."""
    from ..sim import gnss as simgnss
    from ..sim import imu as simimu

    imu = simimu.grade(grade).replace(
        gyro_misalign_sigma_rad=0.0, acc_misalign_sigma_rad=0.0, gyro_sf_sigma=0.0, acc_sf_sigma=0.0,
        gyro_quant_rad=0.0, acc_quant_mps=0.0, gyro_lsb_radps=0.0, acc_lsb_mps2=0.0, dt_jitter_s=0.0,
        stamp_noise_s=0.0, drop_probability=0.0, gyro_turn_on_mean_radps=(0.0, 0.0, 0.0),
        acc_turn_on_mean_mps2=(0.0, 0.0, 0.0), name=f"{grade}-matched")
    gnss = simgnss.GnssErrorModel(name="white", white_sigma_h_m=MATCHED_GNSS_SIGMA_M[0],
                                  white_sigma_u_m=MATCHED_GNSS_SIGMA_M[1], vel_sigma_h_mps=MATCHED_GNSS_VEL_SIGMA_MPS[0],
                                  vel_sigma_u_mps=MATCHED_GNSS_VEL_SIGMA_MPS[1], sigma_floor_m=0.01,
                                  source="white errors, reported sigmas = the true ones")
    return imu, gnss


def matched_config_text(duration_s: float, seed: int = 1, reported_sigma_factor: float = 1.0,
                        name: str = MATCHED_NAME) -> str:
    """The TOML config of a matched set: the simulator's noise, floors below the true sigmas, no constraints.

    ``reported_sigma_factor`` multiplies the position sigmas the fixes report (1 = honest; a tuning test sets it
    wrong so that ``aiding.gnss.pos_sigma_scale`` = 1 / factor is the truth to recover).
    """
    from ..config import (AidingConfig, AlignmentConfig, Config, ConstraintConfig, DatasetConfig, GnssAidingConfig,
                          replace, resolved_toml)

    grade = matched_grade(name)
    if grade is None:
        raise ValueError(f"unknown matched set {name!r}; use {MATCHED_NAME} or {MATCHED_NAME}-<grade>, grade one "
                         f"of {list(MATCHED_GRADES)}")
    imu, _ = _matched_models(grade)
    cfg = Config(
        backend="ekf",
        dataset=DatasetConfig(name=name, kind="sim", options={
            "seed": seed, "duration_s": float(duration_s), "reported_sigma_factor": float(reported_sigma_factor)}),
        imu=imu.to_noise_config(),
        aiding=AidingConfig(gnss=GnssAidingConfig(pos_sigma_floor_m=0.01, vel_sigma_floor_mps=0.005),
                            constraints=ConstraintConfig(policy="off", zupt=False, nhc=False)),
        # the simulator makes its specific force with the mechanization's own gravity: no deflection of the vertical
        alignment=AlignmentConfig(vertical_deflection_arcsec=0.0),
    )
    cfg = replace(cfg, evaluation=replace(cfg.evaluation, figures=False, converged_after_alignment_s=0.0))
    return (f"# {name}: {grade} IMU with only the modelled errors, white GNSS {MATCHED_GNSS_SIGMA_M} m; config "
            f"noise = the simulator's (fgnav.campaigns.montecarlo); runs through fgnav sweep / tune only\n"
            + resolved_toml(cfg))


def _matched_fixes(traj, opt: dict, gnss_model, seed: int, lever, t0_s: float):
    """The matched drive's fixes: white errors (``gnss_sigma_m`` [h, u], ``gnss_vel_sigma_mps`` [h, u], default
    :data:`MATCHED_GNSS_SIGMA_M`, :data:`MATCHED_GNSS_VEL_SIGMA_MPS`) every 1 / ``gnss_rate_hz`` s from
    ``t0_s`` + 1 s, none inside the outages (``outages_s``, ``outage_gap_s``, ``outage_first_s``:
    :func:`fgnav.campaigns.tune_drive.outage_windows`)."""
    from ..sim import gnss as simgnss
    from .tune_drive import outage_windows

    sh, su = (float(x) for x in opt.get("gnss_sigma_m", MATCHED_GNSS_SIGMA_M))
    vh, vu = (float(x) for x in opt.get("gnss_vel_sigma_mps", MATCHED_GNSS_VEL_SIGMA_MPS))
    model = gnss_model.replace(white_sigma_h_m=sh, white_sigma_u_m=su, vel_sigma_h_mps=vh, vel_sigma_u_mps=vu,
                               sigma_floor_m=min(gnss_model.sigma_floor_m, sh),
                               vel_sigma_floor_mps=min(gnss_model.vel_sigma_floor_mps, vh))
    rate = float(opt.get("gnss_rate_hz", 1.0))
    t_fix = t0_s + 1.0 + np.arange(int(np.floor((traj.t_end_s - t0_s - 1.0) * rate + 1e-6)) + 1) / rate
    windows = outage_windows(t0_s, traj.t_end_s, opt.get("outages_s", ()), float(opt.get("outage_gap_s", 60.0)),
                             float(opt.get("outage_first_s", 200.0)))
    return simgnss.simulate_fixes(traj, t_fix, model, seed + 1000, lever_arm_b_m=lever, outages=windows)


def matched_dataset(cfg):
    """Data factory: the matched drive for ``cfg.dataset.options`` (seed, duration_s, reported_sigma_factor,
    lever_arm_b_m and the fix options of :func:`_matched_fixes`); None for any other dataset (its own loader)."""
    from .. import schema as S
    from ..constants import DEG
    from ..datasets.synthetic import SIM_ANCHOR_LLA, SIM_T0_S
    from ..sim import imu as simimu
    from ..sim import trajectory as simtraj
    from ..types import Dataset

    grade = matched_grade(cfg.dataset.name)
    if grade is None:
        return None
    opt = cfg.dataset.options
    seed, duration_s = int(opt.get("seed", 1)), float(opt.get("duration_s", 600.0))
    imu_model, gnss_model = _matched_models(grade)
    a = SIM_ANCHOR_LLA
    traj = simtraj.car_drive((a[0] * DEG, a[1] * DEG, a[2]), t_start_s=SIM_T0_S, duration_s=duration_s)
    imu, _ = simimu.simulate_imu(traj, imu_model, seed)
    lever = np.array(opt.get("lever_arm_b_m", MATCHED_LEVER_ARM_B_M), float)
    fixes = _matched_fixes(traj, opt, gnss_model, seed, lever, SIM_T0_S)
    k = float(opt.get("reported_sigma_factor", 1.0))
    fixes[S.POS_SIGMA] = fixes[S.POS_SIGMA] * k
    truth = S.validate_truth(traj.truth(np.arange(traj.t_start_s, traj.t_end_s + 1e-9, 0.1)), source="sim truth")
    return Dataset(name=cfg.dataset.name, imu=imu, gnss=fixes, truth=truth, lever_arm_b_m=lever, R_v_b=np.eye(3),
                   t_display0_s=SIM_T0_S, meta={"source": f"{cfg.dataset.name} seed {seed}", "seed": seed})


# --- per run: NEES and NIS series -----------------------------------------------------------------------------

def nees_series(res) -> pd.DataFrame:
    """Per evaluation epoch of one run: ``t_s`` and the NEES (3 dof each) of position, velocity, attitude."""
    from ..evaluation.errors import SIGMA_OF
    from ..evaluation.metrics import NEES_GROUPS, solution_errors

    err = solution_errors(res.solution, res.dataset, res.config.evaluation, resample=True)
    t0 = res.solution.alignment_time_s
    err = err[err["t_s"] >= t0] if np.isfinite(t0) else err
    out = {"t_s": err["t_s"].to_numpy(float)}
    for g, cols in NEES_GROUPS.items():
        e = err[cols].to_numpy(float)
        sig = err[[SIGMA_OF[c] for c in cols]].to_numpy(float)
        out[f"nees_{g}"] = np.sum((e / sig) ** 2, axis=1)  # ε = Σ_j (e_j/σ_j)², diagonal covariance
    return pd.DataFrame(out)


def nis_series(res) -> pd.DataFrame:
    """Per accepted GNSS update of one run: ``t_s``, ``kind`` and its NIS (``dof`` components)."""
    inn = res.solution.innovations
    if inn is None or len(inn) == 0:
        return pd.DataFrame({"t_s": [], "kind": [], "nis": [], "dof": []})
    acc = inn[inn["accepted"].astype(bool) & inn["kind"].isin(NIS_KINDS)]
    g = acc.groupby(["t_s", "kind"], sort=True)
    return g.agg(nis=("nis", "first"), dof=("component", "size")).reset_index()


def write_series(res, folder: Path) -> dict:
    """TaskHooks.after_run: the run's NEES and NIS series into its folder; the table gets their means."""
    from ..util import atomic_write_bytes

    nees, nis = nees_series(res), nis_series(res)
    for name, df in ((NEES_FILE, nees), (NIS_FILE, nis)):
        atomic_write_bytes(Path(folder) / name, df.to_parquet(engine="pyarrow", index=False))
    return {f"mean_nees_{g}": float(np.nanmean(nees[f"nees_{g}"])) if len(nees) else None for g in NEES_QUANTITIES}


MC_HOOKS = TaskHooks(data_factory=matched_dataset, after_run=write_series)


def mc_task(task: Task, out_dir: str) -> dict:
    """The Monte Carlo task on a worker (module level: it pickles by reference)."""
    return run_task(task, out_dir, MC_HOOKS)


# --- across runs: averages and χ² bounds ----------------------------------------------------------------------

def chi2_bounds(n_runs: np.ndarray, dof: np.ndarray, confidence: float = CONFIDENCE) -> tuple[np.ndarray, np.ndarray]:
    """Two-sided bounds on the N-run average of a χ²(dof) quantity: χ²_{α/2}(N dof)/N, χ²_{1-α/2}(N dof)/N."""
    from scipy.stats import chi2

    a = 1.0 - confidence
    n_runs, dof = np.asarray(n_runs, float), np.asarray(dof, float)
    return chi2.ppf(a / 2.0, n_runs * dof) / n_runs, chi2.ppf(1.0 - a / 2.0, n_runs * dof) / n_runs


def _steps(frames: list[pd.DataFrame], value: str, dof_of) -> pd.DataFrame:
    """Per time step (rounded to 1 ms): number of runs, mean, the bounds for that many runs, inside or not."""
    df = pd.concat(frames, ignore_index=True)
    df = df[np.isfinite(df[value].to_numpy(float))]
    df = df.assign(t_s=np.round(df["t_s"].to_numpy(float), 3))
    g = df.groupby("t_s")[value].agg(["mean", "size"]).reset_index().rename(columns={"size": "n_runs"})
    dof = dof_of(df, g)
    lo, hi = chi2_bounds(g["n_runs"].to_numpy(), dof)
    return g.assign(dof=dof, lower=lo, upper=hi, inside=(g["mean"] >= lo) & (g["mean"] <= hi))


def consistency_steps(out_dir: Path, tasks: list[Task], rows: dict) -> pd.DataFrame:
    """The per-step table: backend, quantity (``nees_position`` .. ``nis_gnss_vel``), t_s, n_runs, mean, dof,
    lower, upper, inside — over the runs that finished."""
    parts = []
    for backend in sorted({t.backend for t in tasks}):
        ok = [t for t in tasks if t.backend == backend and rows.get(t.task_id, {}).get("status") == "ok"]
        if not ok:
            continue
        nees = [pd.read_parquet(task_dir(out_dir, t) / NEES_FILE) for t in ok]
        nis = [pd.read_parquet(task_dir(out_dir, t) / NIS_FILE) for t in ok]
        for q in NEES_QUANTITIES:
            s = _steps([f[["t_s", f"nees_{q}"]] for f in nees], f"nees_{q}", lambda d, g: np.full(len(g), 3.0))
            parts.append(s.assign(backend=backend, quantity=f"nees_{q}"))
        for kind in NIS_KINDS:
            frames = [f[f["kind"] == kind][["t_s", "nis", "dof"]] for f in nis]
            if not any(len(f) for f in frames):
                continue

            def dof_of(d, g):
                return d.groupby("t_s")["dof"].max().reindex(g["t_s"]).to_numpy(float)

            parts.append(_steps(frames, "nis", dof_of).assign(backend=backend, quantity=f"nis_{kind}"))
    if not parts:
        return pd.DataFrame(columns=["backend", "quantity", "t_s", "n_runs", "mean", "dof", "lower", "upper",
                                     "inside"])
    cols = ["backend", "quantity", "t_s", "n_runs", "mean", "dof", "lower", "upper", "inside"]
    return pd.concat(parts, ignore_index=True)[cols]


def consistency_summary(steps: pd.DataFrame) -> pd.DataFrame:
    """Per backend and quantity: steps, runs (max), fraction of steps inside the bounds, mean of the average."""
    if steps.empty:
        return pd.DataFrame(columns=["backend", "quantity", "n_steps", "n_runs", "fraction_inside", "mean"])
    g = steps.groupby(["backend", "quantity"], sort=False)
    return g.agg(n_steps=("t_s", "size"), n_runs=("n_runs", "max"), fraction_inside=("inside", "mean"),
                 mean=("mean", "mean")).reset_index()


def summary_markdown(summary: pd.DataFrame, confidence: float = CONFIDENCE) -> str:
    lines = [f"| backend | quantity | steps | runs | inside {100 * confidence:.0f} % bounds | mean (expected = dof) |",
             "|---|---|---:|---:|---:|---:|"]
    for r in summary.itertuples():
        lines.append(f"| {r.backend} | {r.quantity} | {r.n_steps} | {r.n_runs} | {100 * r.fraction_inside:.1f} % | "
                     f"{r.mean:.2f} |")
    return "\n".join(lines)


def consistency_figure(steps: pd.DataFrame, out_dir: Path) -> str | None:
    """Average NEES / NIS per step with the χ² bounds: one column per backend, one row per quantity."""
    from .report import _plt, _save

    if steps.empty:
        return None
    plt = _plt()
    backends = sorted(steps["backend"].unique())
    quantities = [q for q in (*(f"nees_{q}" for q in NEES_QUANTITIES), *(f"nis_{k}" for k in NIS_KINDS))
                  if q in set(steps["quantity"])]
    fig, axes = plt.subplots(len(quantities), len(backends), figsize=(5.5 * len(backends), 1.9 * len(quantities)),
                             sharex=True, squeeze=False)
    t0 = float(steps["t_s"].min())
    for j, b in enumerate(backends):
        for i, q in enumerate(quantities):
            ax = axes[i, j]
            s = steps[(steps["backend"] == b) & (steps["quantity"] == q)]
            t = s["t_s"].to_numpy(float) - t0
            ax.fill_between(t, s["lower"], s["upper"], color="0.85", label=f"{100 * CONFIDENCE:.0f} % bounds")
            ax.plot(t, s["mean"], lw=0.8, label="N-run average")
            ax.set_yscale("log")
            ax.set_ylabel(q.replace("_", " "))
            ax.grid(alpha=0.3)
            ax.set_title(f"{b}, {q.replace('_', ' ')}: {100 * s['inside'].mean():.0f} % of steps inside"
                         if len(s) else b, fontsize=9)
        axes[-1, j].set_xlabel("time since first step [s]")
    axes[0, 0].legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, out_dir, "consistency")


@dataclass
class MonteCarloResult:
    """The Monte Carlo campaign's rows (:class:`~.sweep.SweepResult`), per-step table and summary."""

    sweep: object
    steps: pd.DataFrame
    summary: pd.DataFrame

    @property
    def summary_markdown(self) -> str:
        return summary_markdown(self.summary)


def mc_tasks(spec: MonteCarloSpec, out_dir: Path) -> tuple[Task, ...]:
    """One task per seed and backend; ``sim-matched`` gets its config written into the campaign folder."""
    from ..pipeline import resolve_config_path

    if spec.n_runs < 1:
        raise ValueError(f"--monte-carlo needs N >= 1 runs, got {spec.n_runs}")
    if matched_grade(spec.config) is not None:
        path = atomic_write_text(out_dir / f"{spec.config}.toml",
                                 matched_config_text(spec.duration_s, name=spec.config))
    else:
        path = resolve_config_path(spec.config)
    seeds = range(spec.first_seed, spec.first_seed + spec.n_runs)
    return tuple(Task(str(Path(path).resolve()), b, s, dict(spec.overrides)) for b in spec.backends for s in seeds)


def run_monte_carlo(spec: MonteCarloSpec, out_dir: str | Path, opts: EngineOptions = EngineOptions()
                    ) -> MonteCarloResult:
    """Run (resumably) the N × backends runs, then the per-step consistency table, figure and report."""
    from .report import failures_markdown, write_report
    from .sweep import run_campaign_tasks

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tasks = mc_tasks(spec, out_dir)
    sweep = run_campaign_tasks(tasks, out_dir, opts, fn=mc_task)
    rows = {r["task_id"]: r for r in sweep.rows}
    steps = consistency_steps(out_dir, list(tasks), rows)
    summary = consistency_summary(steps)
    sweep.files += list(write_table(steps.to_dict("records"), out_dir, "consistency_steps"))
    sweep.files += list(write_table(summary.to_dict("records"), out_dir, "consistency_summary"))
    fig = consistency_figure(steps, out_dir)
    body = [("Summary", f"{spec.n_runs} runs of `{spec.config}` per backend ({', '.join(spec.backends)}); average "
                        f"NEES (3 dof per quantity) and NIS (3 dof per GNSS update) per time step against the "
                        f"two-sided {100 * CONFIDENCE:.0f} % chi-square bounds for the runs present at the step "
                        f"(N·avg ~ chi2(N·dof)).\n\n" + summary_markdown(summary))]
    if fig is not None:
        body.append(("Figure", f"![average NEES and NIS per step with the chi-square bounds]({fig})"))
    body.append(("Failures", failures_markdown(sweep.rows)))
    sweep.files += write_report(f"fgnav Monte Carlo — {spec.config}", body, out_dir)
    return MonteCarloResult(sweep, steps, summary)
