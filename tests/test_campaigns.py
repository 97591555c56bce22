"""Campaigns on dask.distributed: spec expansion, a two-worker LocalCluster sweep with a failing task, a real
scheduler and worker as separate processes on 127.0.0.1, resume after a campaign is interrupted midway, Monte
Carlo χ² bounds, and tuning that recovers a GNSS sigma scale. Small data: the first 100 s of hguide-hill and
short ``sim-matched`` drives."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy.stats import chi2

from fgnav.campaigns.engine import EngineOptions
from fgnav.campaigns.spec import build_config, load_spec, spec_from_dict
from fgnav.config import ConfigError

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
SHORT = {"dataset.t_end_s": 100.0, "evaluation.converged_after_alignment_s": 10.0, "evaluation.figures": False}


def _spec_text(backends, grid: dict, name="t") -> str:
    lines = ["[campaign]", f'name = "{name}"', 'configs = ["hguide-hill"]',
             "backends = [" + ", ".join(f'"{b}"' for b in backends) + "]", "[overrides]"]
    lines += [f'"{k}" = {json.dumps(v)}' for k, v in SHORT.items()]
    lines += ["[grid]"] + [f'"{k}" = {json.dumps(v)}' for k, v in grid.items()]
    return "\n".join(lines) + "\n"


def _write_spec(tmp_path, backends, grid, name="t") -> Path:
    p = tmp_path / "spec.toml"
    p.write_text(_spec_text(backends, grid, name), encoding="utf-8")
    return p


def _table(out: Path) -> pd.DataFrame:
    pq, csv = pd.read_parquet(out / "campaign.parquet"), pd.read_csv(out / "campaign.csv")
    assert list(pq["task_id"]) == list(csv["task_id"])
    return pq


def test_spec_expands_grid_cases_random_and_seeds(tmp_path):
    data = {"campaign": {"configs": ["hguide-hill"], "backends": ["ekf", "isam2"], "seeds": [1, 2]},
            "grid": {"imu.gyro_arw_deg_rthr": [0.1, 0.2, 0.3]},
            "cases": [{"aiding.gnss.pos_sigma_scale": 1.0}, {"aiding.gnss.pos_sigma_scale": 2.0}],
            "random": {"n": 2, "seed": 5, "params": {"imu.acc_vrw_mps_rthr": {"low": 0.05, "high": 0.2,
                                                                              "log": True}}}}
    spec = spec_from_dict(data, tmp_path, "s.toml")
    assert len(spec.tasks) == 2 * 2 * 3 * 2 * 2
    assert len({t.task_id for t in spec.tasks}) == len(spec.tasks)
    draws = sorted({t.overrides["imu.acc_vrw_mps_rthr"] for t in spec.tasks})
    assert len(draws) == 2 and all(0.05 <= d <= 0.2 for d in draws)
    again = spec_from_dict(data, tmp_path, "s.toml")  # seeded: the same draws
    assert [t.task_id for t in again.tasks] == [t.task_id for t in spec.tasks]
    cfg = build_config(spec.tasks[-1])
    assert cfg.backend == "isam2" and cfg.dataset.options["seed"] == 2 and cfg.imu.gyro_arw_deg_rthr == 0.3


def test_bad_override_key_names_the_key(tmp_path):
    spec = spec_from_dict({"campaign": {"configs": ["hguide-hill"], "backends": ["ekf"]},
                           "overrides": {"imu.gyro_arw_deg_rthrr": 0.3}}, tmp_path)
    with pytest.raises(ConfigError, match=r"imu\.gyro_arw_deg_rthrr"):
        build_config(spec.tasks[0])
    with pytest.raises(ConfigError, match="campaign.backends"):
        spec_from_dict({"campaign": {"configs": ["hguide-hill"], "backends": ["kalman"]}}, tmp_path)


def test_example_spec_parses():
    from fgnav.campaigns.spec import EXAMPLE_SPEC, spec_from_dict
    import tomllib

    spec = spec_from_dict(tomllib.loads(EXAMPLE_SPEC), ROOT, "example")
    assert {t.backend for t in spec.tasks} == {"ekf", "isam2"} and len(spec.tasks) == 8
    for t in spec.tasks:
        build_config(t)


def test_two_worker_sweep_failing_task_reported_others_complete_and_rerun_skips(tmp_path):
    from fgnav.campaigns.sweep import run_sweep

    # pos_sigma_scale = -1 is a bad value: that task fails with the key in its message, the others complete
    spec = load_spec(_write_spec(tmp_path, ["ekf", "isam2"], {"aiding.gnss.pos_sigma_scale": [1.0, -1.0]}))
    out = tmp_path / "camp"
    res = run_sweep(spec, out, EngineOptions(workers=2, progress=False))
    t = _table(out)
    assert len(t) == 4
    bad = t[t["status"] == "failed"]
    assert len(bad) == 2 and bad["error"].str.contains("aiding.gnss.pos_sigma_scale").all()
    ok = t[t["status"] == "ok"]
    assert len(ok) == 2 and (ok["horiz_rms_m"] > 0).all() and (ok["horiz_rms_m"] < 5.0).all()
    assert ok["worker_pid"].nunique() >= 1 and os.getpid() not in set(ok["worker_pid"])
    isam = ok[ok["backend"] == "isam2"].iloc[0]
    assert np.isfinite(isam["smoothed_horiz_rms_m"])  # filter vs smoother per task
    assert not list((out / "tasks").glob(".*tmp*"))    # no temporary folder left
    for tid in ok["task_id"]:
        assert (out / "tasks" / tid / "metrics.json").is_file() and (out / "tasks" / tid / "task.json").is_file()
    page = (out / "report.html").read_text(encoding="utf-8")
    assert "data:image/png;base64" in page and "must be &gt; 0" in page
    # re-run: the finished tasks are skipped, the failed ones retried (and fail again)
    res2 = run_sweep(spec, out, EngineOptions(workers=2, progress=False))
    assert res2.n_skipped == 2 and res2.n_run == 2 and len(res2.failed) == 2
    assert res.rows[0]["task_id"] == res2.rows[0]["task_id"]


def _start(cmd: list[str], pattern: str, timeout_s: float = 60.0):
    """Start a process (own session) and wait until its stderr shows ``pattern``; returns (proc, match)."""
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, env=ENV,
                            start_new_session=True)
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        line = proc.stderr.readline()
        m = re.search(pattern, line)
        if m:
            return proc, m
        if proc.poll() is not None:
            break
    _stop(proc)
    raise RuntimeError(f"{cmd[:3]} did not print {pattern!r}")


def _stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)  # the process group this test started (worker + nanny)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)


def test_sweep_on_a_separate_scheduler_and_worker(tmp_path):
    dask = [sys.executable, "-m", "dask"]  # the `dask` command of this interpreter
    sched, m = _start([*dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
                      r"Scheduler at:\s+(tcp://127\.0\.0\.1:\d+)")
    address = m.group(1)
    worker = None
    try:
        worker, _ = _start([*dask, "worker", address, "--nthreads", "1", "--nworkers", "1", "--no-dashboard"],
                           r"Starting established connection|Registered to")
        spec = _write_spec(tmp_path, ["ekf"], {"imu.gyro_arw_deg_rthr": [0.2, 0.3]})
        out = tmp_path / "remote"
        proc = subprocess.run([sys.executable, "-m", "fgnav", "sweep", str(spec), "--scheduler", address, "--out",
                               str(out), "--quiet"], capture_output=True, text=True, env=ENV, timeout=300)
        assert proc.returncode == 0, proc.stderr[-2000:]
        t = _table(out)
        assert (t["status"] == "ok").all() and len(t) == 2
        assert t["worker_pid"].nunique() == 1  # the one external worker ran both
    finally:
        if worker is not None:
            _stop(worker)
        _stop(sched)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


#: tasks of the interrupted campaign: enough that a Ctrl-C after the first one cannot let the single worker finish
#: them all while the cluster shuts down (with 4, a machine at load 8-15 finished every one)
RESUME_TASKS = 8


def test_resume_after_interrupting_a_campaign_midway(tmp_path):
    spec = _write_spec(tmp_path, ["ekf"], {"imu.gyro_arw_deg_rthr": [round(0.1 * (k + 1), 1) for k in range(RESUME_TASKS)]})
    out = tmp_path / "resume"
    cmd = [sys.executable, "-m", "fgnav", "sweep", str(spec), "--workers", "1", "--out", str(out), "--quiet"]
    # the campaign gets SIGINT's default disposition, as from a terminal: an ignored SIGINT in this process (one
    # that a library or a forked helper of an earlier test left) would otherwise be inherited
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV,
                            start_new_session=True, preexec_fn=_default_sigint)
    try:
        t_end = time.monotonic() + 240.0
        while time.monotonic() < t_end and len(list((out / "tasks").glob("*/task.json"))) < 1:
            time.sleep(0.2)
        os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C to the campaign (and its LocalCluster)
        proc.wait(60)
    finally:
        _stop(proc)
    done_before = {p.parent.name: p.stat().st_mtime_ns for p in (out / "tasks").glob("*/task.json")}
    assert 1 <= len(done_before) < RESUME_TASKS
    t = _table(out)
    assert set(t["status"]) <= {"ok", "pending", "failed"} and (t["status"] == "ok").sum() >= 1
    rerun = subprocess.run(cmd, capture_output=True, text=True, env=ENV, timeout=300)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert f"({len(done_before)} finished earlier, skipped)" in rerun.stdout
    for tid, mtime in done_before.items():  # finished tasks were not run again
        assert (out / "tasks" / tid / "task.json").stat().st_mtime_ns == mtime
    t = _table(out)
    assert len(t) == RESUME_TASKS and (t["status"] == "ok").all()


def test_chi2_bounds_are_the_textbook_ones():
    from fgnav.campaigns.montecarlo import chi2_bounds

    lo, hi = chi2_bounds(np.array([1, 50]), np.array([3, 3]))
    assert lo[0] == pytest.approx(chi2.ppf(0.025, 3)) and hi[0] == pytest.approx(chi2.ppf(0.975, 3))
    # 50 runs of 3 dof: [2.36, 3.72] (Bar-Shalom et al. 2001, Example 5.4.2-style values)
    assert lo[1] == pytest.approx(chi2.ppf(0.025, 150) / 50) and 2.3 < lo[1] < 2.4 and 3.7 < hi[1] < 3.8


def test_monte_carlo_matched_set_is_consistent(tmp_path):
    from fgnav.campaigns.montecarlo import MonteCarloSpec, run_monte_carlo

    spec = MonteCarloSpec(n_runs=4, backends=("ekf",), duration_s=240.0)
    res = run_monte_carlo(spec, tmp_path / "mc", EngineOptions(workers=2, progress=False))
    s = res.summary.set_index("quantity")
    min_inside = 0.8  # 95 % bounds, 4 runs of a short drive: at least 80 % of the steps inside
    for q in ("nees_position", "nees_velocity", "nis_gnss_pos", "nis_gnss_vel"):
        assert s.loc[q, "n_runs"] == 4 and s.loc[q, "fraction_inside"] >= min_inside, q
    assert (tmp_path / "mc" / "consistency_steps.parquet").is_file()
    assert "data:image/png;base64" in (tmp_path / "mc" / "report.html").read_text(encoding="utf-8")


def test_tune_recovers_a_gnss_sigma_scale(tmp_path):
    from fgnav.campaigns.tune import Param, TuneSpec, run_tune
    from fgnav.config import load_config

    # the fixes report half their true sigma: the innovation likelihood is best at pos_sigma_scale = 2
    true_scale = 2.0
    spec = TuneSpec("sim-matched", (Param("aiding.gnss.pos_sigma_scale", 0.5, 8.0),), n_trials=10,
                    overrides={"dataset.options.duration_s": 240.0,
                               "dataset.options.reported_sigma_factor": 1.0 / true_scale})
    res = run_tune(spec, tmp_path / "tune", EngineOptions(workers=2, progress=False))
    rel_tol = 0.25  # 10 TPE trials on a 4-minute drive (about 120 fixes after alignment)
    best = res.best_params["aiding.gnss.pos_sigma_scale"]
    assert abs(best / true_scale - 1.0) < rel_tol, best
    cfg = load_config(tmp_path / "tune" / "best.toml")
    assert cfg.aiding.gnss.pos_sigma_scale == pytest.approx(best)
    trials = pd.read_parquet(tmp_path / "tune" / "trials.parquet")
    assert len(trials) == 10 and (trials["status"] == "ok").all()


def test_tune_params_parse_ranges_and_reject_unknown_keys():
    from fgnav.campaigns.tune import parse_params

    p = parse_params("hguide-hill", "imu.gyro_arw_deg_rthr, aiding.gnss.pos_sigma_scale=0.5:4")
    assert (p[0].low, p[0].high) == pytest.approx((0.03, 3.0))  # hguide-hill's 0.3 deg/sqrt(h) / 10 .. x 10
    assert (p[1].key, p[1].low, p[1].high, p[1].log) == ("aiding.gnss.pos_sigma_scale", 0.5, 4.0, True)
    with pytest.raises(ConfigError, match=r"imu\.nope"):
        parse_params("hguide-hill", "imu.nope=1:2")
    with pytest.raises(ConfigError, match="LOW < HIGH"):
        parse_params("hguide-hill", "imu.gyro_arw_deg_rthr=2:1")
