"""``fgnav tune``: noise parameters searched by Optuna's TPE sampler, each trial one pipeline run as a dask task.

The client keeps the study (ask/tell): it asks as many trials as there are workers, submits each as a task
(:func:`fgnav.campaigns.tasks.run_task` with the trial's values as dotted-key overrides), tells the study each
value as it arrives and asks the next. Parameters are searched in log space (noise densities, bias
instabilities, sigma scales and constraint sigmas are all positive scale quantities).

Objectives (minimised):
- ``nll`` (default, no truth needed): the innovation negative log-likelihood of the causal run (Mehra 1970,
  1972), averaged per scalar innovation over every GNSS/constraint innovation, accepted or gated
  (:func:`innovation_nll`). On a drive designed for it (:mod:`fgnav.campaigns.tune_drive`) it recovers the IMU
  white-noise densities;
- ``nis``: Σ over measurement kinds of |ln(mean NIS per dof)| (0 when every kind is consistent on average);
- any error column of the campaign table (with truth), e.g. ``horiz_rms_m``, ``heading_rms_deg``.

Outputs in the tune folder: ``best.toml`` (the config with the best values, every default filled in, ready for
``fgnav run``), ``trials.parquet`` / ``trials.csv`` and ``figures/importance.png`` (PED-ANOVA parameter importance
and the optimisation history), ``report.html``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..config import ConfigError, config_from_dict, resolved_toml
from ..util import atomic_write_text
from .engine import EngineOptions, dask_client, write_table
from .montecarlo import matched_config_text, matched_dataset, matched_grade
from .spec import Task, config_dict, set_dotted
from .tasks import METRIC_COLUMNS, TaskHooks, run_task

OBJECTIVES = ("nll", "nis")
LOG_2PI = math.log(2.0 * math.pi)


@dataclass(frozen=True)
class Param:
    """A searched config key and its range (log-uniform by default)."""

    key: str
    low: float
    high: float
    log: bool = True


@dataclass(frozen=True)
class TuneSpec:
    """What ``fgnav tune`` searches: config (path, dataset name or ``sim-matched``), params, trials, objective."""

    config: str
    params: tuple
    n_trials: int = 40
    objective: str = "nll"
    backend: str | None = None
    seed: int = 0
    overrides: dict = field(default_factory=dict)
    #: values of the first trial (e.g. the datasheet noise); the sampler takes over from there
    start: dict | None = None


def _lookup(data: dict, key: str):
    node = data
    for p in key.split("."):
        if not isinstance(node, dict) or p not in node:
            return None
        node = node[p]
    return node


def _config_path(config: str, out_dir: Path | None = None) -> Path:
    from ..pipeline import resolve_config_path

    if matched_grade(config) is not None:
        if out_dir is None:
            import tempfile
            out_dir = Path(tempfile.mkdtemp(prefix="fgnav-tune-"))
        return atomic_write_text(Path(out_dir) / f"{config}.toml", matched_config_text(600.0, name=config))
    return resolve_config_path(config)


def parse_params(config: str, text: str, backend: str | None = None, out_dir: Path | None = None
                 ) -> tuple[Param, ...]:
    """``KEY[=LOW:HIGH],...`` -> params; without a range, the config's value / 10 .. × 10 (resolved config), the
    upper end cut at the key's physical bound (:data:`fgnav.config.base.UNIT_BOUNDS`: a phone's 34 deg/√h gyro
    noise × 10 is beyond 100 deg/√h, and trials there would fail). Both ends must load. ``out_dir`` receives the
    config of a matched set (a temporary folder without it)."""
    from ..config import read_toml, to_dict  # the typed loader's first step (TOML with ``extends`` resolved)
    from ..config.base import _bound_of

    data = read_toml(_config_path(config, out_dir))
    cfg = config_from_dict(data)
    resolved = to_dict(replace(cfg, backend=backend) if backend else cfg)
    params = []
    for item in (s.strip() for s in text.split(",") if s.strip()):
        key, _, rng = item.partition("=")
        value = _lookup(resolved, key)
        if rng:
            try:
                lo, hi = (float(x) for x in rng.split(":"))
            except ValueError:
                raise ConfigError(f"--params {item!r}: the range must be LOW:HIGH") from None
        elif isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
            lo, hi = value / 10.0, min(value * 10.0, _bound_of(key)[0])
        else:
            raise ConfigError(f"--params: config key '{key}' has no positive number to search around "
                              f"(value {value!r}); give a range KEY=LOW:HIGH")
        if not 0 < lo < hi:
            raise ConfigError(f"--params: config key '{key}': need 0 < LOW < HIGH, got {lo}:{hi}")
        for end in (lo, hi):
            trial = copy.deepcopy(data)
            set_dotted(trial, key, end)
            config_from_dict(trial, "--params")  # a key the config does not have or a bad end fails here
        params.append(Param(key, lo, hi))
    if not params:
        raise ConfigError("--params: name at least one config key")
    return tuple(params)


def innovation_nll(inn) -> tuple[float | None, int]:
    """Innovation negative log-likelihood of a causal run, per scalar innovation, and the number of them.

    Mehra (1970, 1972), the prediction-error / maximum-likelihood estimator of Q and R: with ν_k the one-step
    innovation and S_k = H P⁻ Hᵀ + R its covariance, −ln L = ½ Σ_k (ln det 2π S_k + ν_kᵀ S_k⁻¹ ν_k). The
    innovations table carries only the diagonal s_j² of S, so each component counts as its own Gaussian,
    ½ Σ_j (ν_j² / s_j² + ln 2π s_j²): a composite (marginal) likelihood. Every term is a proper score of the
    one-step predicted density of that component, so its expected minimum is still at the true (Q, R); dropping
    the cross-component correlation costs efficiency, not consistency. Gated innovations count too, with the
    prior S, so that a trial cannot win by rejecting measurements.
    """
    if inn is None or len(inn) == 0:
        return None, 0
    z = inn["normalized"].to_numpy(float)
    s = inn["sigma"].to_numpy(float)
    ok = np.isfinite(z) & np.isfinite(s) & (s > 0)
    n = int(ok.sum())
    if n == 0:
        return None, 0
    total = 0.5 * float(np.sum(z[ok] ** 2 + LOG_2PI + 2.0 * np.log(s[ok])))  # −ln N(ν_j; 0, s_j²)
    return total / n, n


def innovation_objectives(res, folder: Path) -> dict:
    """TaskHooks.after_run: ``obj_nll`` (:func:`innovation_nll`) and ``obj_nis`` of the run's innovations."""
    inn = res.solution.innovations
    nll, n = innovation_nll(inn)
    if n == 0:
        return {"obj_nll": None, "obj_nis": None, "n_innovations": 0}
    acc = inn[inn["accepted"].astype(bool)]
    nis = sum(abs(math.log(max(float((g["normalized"] ** 2).mean()), 1e-12))) for _, g in acc.groupby("kind"))
    return {"obj_nll": nll, "obj_nis": float(nis), "n_innovations": n}


TUNE_HOOKS = TaskHooks(data_factory=matched_dataset, after_run=innovation_objectives)


def trial_task(task: Task, out_dir: str) -> dict:
    """One trial on a worker (module level: it pickles by reference)."""
    return run_task(task, out_dir, TUNE_HOOKS)


def likelihood_scan(config: str, key: str, values, out_dir: str | Path, overrides: dict | None = None,
                    backend: str | None = None) -> list[float | None]:
    """``obj_nll`` (:func:`innovation_nll`) of the causal run for each value of config key ``key``, one run
    after another in this process (no dask); ``overrides`` (dotted keys) apply to every run."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    config_path = _config_path(config, out_dir)
    backend = backend or config_from_dict(_read_toml_path(config_path)).backend
    rows = [trial_task(Task(str(config_path), backend, None, {**(overrides or {}), key: float(v)}),
                       str(out_dir / "scan")) for v in values]
    return [r.get("obj_nll") if r.get("status") == "ok" else None for r in rows]


def objective_column(objective: str) -> str:
    if objective in OBJECTIVES:
        return f"obj_{objective}"
    if objective in METRIC_COLUMNS:
        return objective
    raise ConfigError(f"--objective {objective!r}: choose one of {list(OBJECTIVES)} (no truth needed) or an error "
                      f"column {sorted(METRIC_COLUMNS)}")


@dataclass
class TuneResult:
    """The study's outcome: best values and objective, the trial rows and the files written."""

    out_dir: Path
    best_params: dict | None
    best_value: float | None
    rows: list[dict]
    files: list[Path] = field(default_factory=list)

    @property
    def summary(self) -> str:
        n_ok = sum(r.get("status") == "ok" for r in self.rows)
        best = ", ".join(f"{k} = {v:.4g}" for k, v in (self.best_params or {}).items())
        return (f"{len(self.rows)} trials ({n_ok} ok); best objective {self.best_value}: {best}\n"
                f"best config: {self.out_dir / 'best.toml'}; trials: {self.out_dir / 'trials.parquet'}; "
                f"report: {self.out_dir / 'report.html'}")


def _ask(study, spec: TuneSpec):
    trial = study.ask()
    values = {p.key: trial.suggest_float(p.key, p.low, p.high, log=p.log) for p in spec.params}
    return trial, values


def _study_loop(client, spec: TuneSpec, config_path: Path, out_dir: Path, study, progress: bool) -> list[dict]:
    """Ask/tell with at most one running trial per worker; returns the trial rows in completion order."""
    from distributed import as_completed
    from optuna.trial import TrialState
    from tqdm import tqdm

    col = objective_column(spec.objective)
    n_parallel = max(1, len(client.scheduler_info().get("workers", {})))
    running, rows, submitted = {}, [], 0
    ac = as_completed()

    def submit():
        nonlocal submitted
        trial, values = _ask(study, spec)
        task = Task(str(config_path), spec.backend, None, {**spec.overrides, **values})
        fut = client.submit(trial_task, task, str(out_dir / "trials"), pure=False)
        running[fut] = (trial, values)
        ac.add(fut)
        submitted += 1

    while submitted < min(n_parallel, spec.n_trials):
        submit()
    with tqdm(total=spec.n_trials, desc="trials", unit="trial", disable=not progress) as bar:
        for fut in ac:
            trial, values = running.pop(fut)
            try:
                row = fut.result()
            except Exception as e:  # a lost worker: the trial failed, the study goes on
                row = {"status": "failed", "error": f"{type(e).__name__}: {e}"}
            value = row.get(col) if row.get("status") == "ok" else None
            if value is None or not math.isfinite(float(value)):
                study.tell(trial, state=TrialState.FAIL)
            else:
                study.tell(trial, float(value))
            rows.append({"trial": trial.number, **{f"param.{k}": v for k, v in values.items()},
                         "objective": value, **{k: v for k, v in row.items() if not k.startswith("set.")}})
            bar.update(1)
            if submitted < spec.n_trials:
                submit()
    return rows


def importance_figure(study, out_dir: Path) -> str | None:
    """PED-ANOVA importance of each parameter (bar chart) beside the optimisation history."""
    import optuna

    from .report import _plt, _save

    done = [t for t in study.trials if t.value is not None]
    if len(done) < 2:
        return None
    try:
        # PED-ANOVA (Watanabe et al. 2023): needs no scikit-learn, unlike fANOVA
        imp = optuna.importance.get_param_importances(study,
                                                      evaluator=optuna.importance.PedAnovaImportanceEvaluator())
    except (ValueError, RuntimeError):  # too few distinct trials
        imp = {}
    plt = _plt()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 3.6))
    if imp:
        keys = list(imp)[::-1]
        a1.barh(keys, [imp[k] for k in keys])
    a1.set_xlabel("PED-ANOVA importance")
    a1.set_title("parameter importance")
    n = [t.number for t in done]
    v = np.array([t.value for t in done])
    a2.plot(n, v, "o", ms=3, label="trial")
    a2.plot(n, np.minimum.accumulate(v), "-", label="best so far")
    a2.set_xlabel("trial")
    a2.set_ylabel("objective")
    a2.legend()
    a2.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, out_dir, "importance")


def write_best(spec: TuneSpec, config_path: Path, best: dict, out_dir: Path) -> Path:
    """``best.toml``: the config with the best values, resolved (every default filled in)."""
    cfg = config_from_dict(config_dict(Task(str(config_path), spec.backend, None, {**spec.overrides, **best})))
    head = "# fgnav tune: best trial; searched " + ", ".join(f"{k} = {v:.6g}" for k, v in best.items()) + "\n"
    return atomic_write_text(out_dir / "best.toml", head + resolved_toml(cfg))


def _read_toml_path(path: Path) -> dict:
    from ..config import read_toml  # the typed loader's first step (TOML with ``extends`` resolved)

    return read_toml(path)


def run_tune(spec: TuneSpec, out_dir: str | Path, opts: EngineOptions = EngineOptions()) -> TuneResult:
    """Run the study; write the best config, the trial table, the importance figure and a report."""
    # deferred: optuna only for `fgnav tune`
    import optuna

    from .report import write_report

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    objective_column(spec.objective)
    config_path = _config_path(spec.config, out_dir)
    if not spec.backend:
        spec = replace(spec, backend=config_from_dict(_read_toml_path(config_path)).backend)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(seed=spec.seed, n_startup_trials=max(2, min(10, spec.n_trials // 3)))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    if spec.start:
        study.enqueue_trial(dict(spec.start))
    with dask_client(opts) as client:
        rows = _study_loop(client, spec, config_path, out_dir, study, opts.progress)
    rows.sort(key=lambda r: r["trial"])
    res = TuneResult(out_dir, None, None, rows)
    res.files += list(write_table(rows, out_dir, "trials"))
    if any(t.value is not None for t in study.trials):
        res.best_params, res.best_value = dict(study.best_params), float(study.best_value)
        res.files.append(write_best(spec, config_path, res.best_params, out_dir))
    fig = importance_figure(study, out_dir)
    lines = [f"{len(rows)} trials of `{spec.config}`, objective `{spec.objective}` (minimised), TPE seed "
             f"{spec.seed}; searched (log-uniform): " + ", ".join(f"`{p.key}` in [{p.low:.4g}, {p.high:.4g}]"
                                                                  for p in spec.params),
             "", f"Best objective {res.best_value}: " + ", ".join(f"`{k}` = {v:.4g}" for k, v in
                                                                  (res.best_params or {}).items())]
    sections = [("Summary", "\n".join(lines))]
    if fig:
        sections.append(("Figure", f"![parameter importance and optimisation history]({fig})"))
    res.files += write_report(f"fgnav tune — {spec.config}", sections, out_dir)
    return res
