"""Campaign benchmarks (issue 16).

    python bench/bench_campaign.py speed [--overrides 20] [--t-end-s T]
        40 tasks (hguide-hill x ekf/isam2 x 20 overrides of the gyro white noise) on an embedded LocalCluster of
        2 worker processes, against the same tasks run one after another in this process; prints the wall-time
        ratio (target <= 0.65). The whole drive unless --t-end-s. The serial loop is warmed first (imports, numba
        cache); the parallel time includes starting the cluster and its workers' imports (what a user waits for),
        so the ratio is conservative: on short tasks that start-up dominates. Small runs on the loaded 2-core
        machine (load average 4-6 from other sessions), December 2026: 10 tasks of 300 s of data (1.9 s each)
        ratio 1.55; 8 whole-drive tasks (4.1 s each) 1.47 — a warm worker runs a task in about 1.3x the
        in-process time, the rest is cluster start-up and the other sessions' load. Not a measurement of the
        target; run the full 40 tasks on a quiet machine.
    python bench/bench_campaign.py tune-sim [--trials 40] [--grades motox,hg4930] [--seeds 2,3]
        fgnav tune without truth (innovation likelihood) on the tuning drive of each IMU grade
        (fgnav.campaigns.tune_drive: sim-matched-<grade> with RTK-class fixes, zero lever arm, outages at HG4930
        grade), searching truth / 10 .. x 10 (cut at the config's physical bound, 100 deg/sqrt(h)): gyro ARW and
        accelerometer VRW must come within 30 % of the simulator's values for every grade and simulator seed. Seed 1
        was used while designing the drives; the reported seeds are others. Measured (40 trials, seeds 2 and 3,
        December 2026, loaded machine, 16-25 min per study): motox ARW / VRW +8 / +3 % and -8 / +13 %, hg4930 +1 /
        +20 % and -10 / +13 % (met).
    python bench/bench_campaign.py tune-rtklib [--trials 40]
        rtklib-car started from the datasheet noise (0.228 deg/sqrt(h), 0.0412 m/s/sqrt(h)): tuning without truth
        must reach a converged horizontal RMS within 10 % of the hand-measured config's. Run of 20 trials (December
        2026): the datasheet start trial 2.43 m horizontal RMS (no re-initialisation); best 1.50 m against the hand
        config's 1.50 m (met).
    python bench/bench_campaign.py all
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT, md_table  # noqa: E402

from fgnav.campaigns.engine import EngineOptions  # noqa: E402
from fgnav.campaigns.spec import Task  # noqa: E402
from fgnav.campaigns.sweep import run_campaign_tasks  # noqa: E402
from fgnav.campaigns.tasks import run_task  # noqa: E402
from fgnav.campaigns.tune import Param, TuneSpec, run_tune  # noqa: E402

#: how bench/run_all.py runs this script (full run, --quick run)
RUN_ALL_ARGS = {"full": ["all"], "quick": ["speed", "--overrides", "2", "--t-end-s", "120"]}
SPEED_TARGET = 0.65
TUNE_SIM_TOL = 0.30
#: a phone-class and a tactical/industrial-class IMU; seed 1 was used while designing the drives, 2 and 3 not
TUNE_SIM_GRADES = ("motox", "hg4930")
TUNE_SIM_SEEDS = (2, 3)
TUNE_RTKLIB_TOL = 0.10


def speed_tasks(n_overrides: int, t_end_s: float | None) -> tuple[Task, ...]:
    """hguide-hill x (ekf, isam2) x n gyro-ARW values (0.15 .. 0.6 deg/sqrt(h))."""
    cfg = str(ROOT / "configs" / "hguide-hill.toml")
    arw = [0.15 + 0.45 * i / max(1, n_overrides - 1) for i in range(n_overrides)]
    common = {"evaluation.figures": False, **({"dataset.t_end_s": t_end_s} if t_end_s is not None else {})}
    return tuple(Task(cfg, b, None, {**common, "imu.gyro_arw_deg_rthr": round(a, 4)})
                 for b in ("ekf", "isam2") for a in arw)


def bench_speed(n_overrides: int, t_end_s: float | None) -> None:
    tasks = speed_tasks(n_overrides, t_end_s)
    work = Path(tempfile.mkdtemp(prefix="bench-campaign-"))
    try:
        run_task(tasks[0], work / "warm")  # numba compile cache and imports warm before either timing
        t0 = time.perf_counter()
        rows = [run_task(t, work / "serial") for t in tasks]
        serial_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        res = run_campaign_tasks(tasks, work / "parallel", EngineOptions(workers=2, progress=False))
        parallel_s = time.perf_counter() - t0
    finally:
        shutil.rmtree(work, ignore_errors=True)
    bad = sum(r["status"] != "ok" for r in rows) + len(res.failed)
    ratio = parallel_s / serial_s
    span = "whole drive" if t_end_s is None else f"to t = {t_end_s:.0f} s"
    print(f"## campaign speed: {len(tasks)} tasks (hguide-hill {span}, ekf/isam2 x {n_overrides} overrides), "
          f"{bad} failed")
    print(md_table(["run", "wall [s]"], [["one after another (this process)", f"{serial_s:.1f}"],
                                         ["LocalCluster, 2 worker processes", f"{parallel_s:.1f}"]]))
    print(f"\nratio parallel / serial: {ratio:.2f} (target <= {SPEED_TARGET}: "
          f"{'met' if ratio <= SPEED_TARGET else 'NOT met'})")


def bench_tune_sim(n_trials: int, grades: tuple[str, ...], seeds: tuple[int, ...]) -> None:
    from fgnav.campaigns.montecarlo import _matched_models
    from fgnav.campaigns.tune import parse_params
    from fgnav.campaigns.tune_drive import tuning_drive

    rows, ok, t0 = [], True, time.perf_counter()
    for grade in grades:
        true = _matched_models(grade)[0].to_noise_config()
        keys = {"imu.gyro_arw_deg_rthr": true.gyro_arw_deg_rthr, "imu.acc_vrw_mps_rthr": true.acc_vrw_mps_rthr}
        for seed in seeds:
            out = Path(tempfile.mkdtemp(prefix=f"bench-tune-sim-{grade}-{seed}-"))
            params = parse_params(f"sim-matched-{grade}", ",".join(keys), out_dir=out)  # truth / 10 .. x 10
            drive = {**tuning_drive(grade), "seed": seed}
            spec = TuneSpec(f"sim-matched-{grade}", params, n_trials=n_trials,
                            overrides={f"dataset.options.{k}": v for k, v in drive.items()})
            t1 = time.perf_counter()
            res = run_tune(spec, out, EngineOptions(workers=2, progress=False))
            n_ok = sum(r.get("status") == "ok" for r in res.rows)
            for p in params:
                err = res.best_params[p.key] / keys[p.key] - 1
                ok &= abs(err) <= TUNE_SIM_TOL
                rows.append([grade, str(seed), p.key, f"{keys[p.key]:.4g}", f"{p.low:.4g} .. {p.high:.4g}",
                             f"{res.best_params[p.key]:.4g}", f"{err:+.0%}",
                             f"{n_ok}/{len(res.rows)}, {time.perf_counter() - t1:.0f} s"])
    print(f"## tune without truth (innovation likelihood) on the tuning drives of fgnav.campaigns.tune_drive, "
          f"{n_trials} trials each ({time.perf_counter() - t0:.0f} s)")
    print(md_table(["grade", "sim seed", "parameter", "true", "searched", "tuned", "error", "trials ok, time"], rows))
    print(f"\nevery density within {TUNE_SIM_TOL:.0%} of the truth: {'met' if ok else 'NOT met'}")


def bench_tune_rtklib(n_trials: int) -> None:
    from fgnav.pipeline import get_config, run

    hand = run(get_config("rtklib-car"), out_dir=None, progress=False).metrics["errors"]["converged"]
    datasheet = {"imu.gyro_arw_deg_rthr": 0.228, "imu.acc_vrw_mps_rthr": 0.0412}
    params = (Param("imu.gyro_arw_deg_rthr", 0.1, 10.0), Param("imu.acc_vrw_mps_rthr", 0.02, 3.0),
              Param("imu.gyro_bias_sigma_deg_per_h", 3.0, 300.0))
    spec = TuneSpec("rtklib-car", params, n_trials=n_trials, start={**datasheet, "imu.gyro_bias_sigma_deg_per_h": 10.0})
    out = Path(tempfile.mkdtemp(prefix="bench-tune-rtklib-"))
    res = run_tune(spec, out, EngineOptions(workers=2, progress=False))
    tuned = run(get_config(str(out / "best.toml")), out_dir=None, progress=False).metrics["errors"]["converged"]
    h_hand, h_tuned = hand["horizontal_m"]["rms"], tuned["horizontal_m"]["rms"]
    print(f"## tune without truth on rtklib-car from the datasheet noise ({n_trials} trials); results in {out}")
    print(md_table(["config", "converged horizontal RMS [m]"], [["hand-measured", f"{h_hand:.2f}"],
                                                                ["tuned (no truth)", f"{h_tuned:.2f}"]]))
    print("best: " + ", ".join(f"{k} = {v:.4g}" for k, v in res.best_params.items()))
    ok = h_tuned <= (1 + TUNE_RTKLIB_TOL) * h_hand
    print(f"\nwithin {TUNE_RTKLIB_TOL:.0%} of the hand-measured config: {'met' if ok else 'NOT met'}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["speed", "tune-sim", "tune-rtklib", "all"])
    ap.add_argument("--overrides", type=int, default=20, help="overrides per backend (speed)")
    ap.add_argument("--t-end-s", type=float, default=None, help="hguide-hill display-clock end (speed; default all)")
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--grades", default=",".join(TUNE_SIM_GRADES), help="tune-sim: IMU grades")
    ap.add_argument("--seeds", default=",".join(map(str, TUNE_SIM_SEEDS)), help="tune-sim: simulator seeds")
    a = ap.parse_args(argv)
    if a.what in ("speed", "all"):
        bench_speed(a.overrides, a.t_end_s)
    if a.what in ("tune-sim", "all"):
        bench_tune_sim(a.trials, tuple(a.grades.split(",")), tuple(int(x) for x in a.seeds.split(",")))
    if a.what in ("tune-rtklib", "all"):
        bench_tune_rtklib(a.trials)
    return 0


if __name__ == "__main__":
    sys.exit(main())
