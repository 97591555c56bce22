"""End to end: the whole ``fgnav run`` process, from start-up to the last file written (issue 15).

    python bench/bench_e2e.py                         # 1605 s drive at 200 Hz; ekf (full-rate), isam2, batch; hguide-hill
    python bench/bench_e2e.py --runs 3 --profile      # medians of 3 runs, and a cProfile of each case
    python bench/bench_e2e.py --cases ekf --duration 600

The drive is generated once (seeded: ``fgnav.sim`` car drive, LN-200-grade IMU at 200 Hz, SPP-grade GNSS at 1 Hz)
and written in the KF-GINS text formats (``bench/generate_sets.py``: imu.txt, gnss.txt, truth.nav), with a config
of kind ``files`` that reads those files, so every run parses the text formats as a user's drive would. Each case
runs ``python -m fgnav run`` as a child process; printed per case: wall time, × real time end to end, peak RSS of
the child (``os.wait4``) and the stage table from ``metrics.json`` (``timing.stages_s``, written by
:mod:`fgnav.timing`); ``start-up`` is the wall time not inside any timed stage (interpreter, top-level imports,
printing). Medians over ``--runs``. Also timed: ``fgnav --help``.
"""

from __future__ import annotations

import argparse
import json
import os
import pstats
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from common import ROOT, md_table

#: the sim set behind the drive (LN-200 IMU at its native 200 Hz, SPP GNSS)
SIM_TOML = """backend = "ekf"
[dataset]
name = "e2e-sim"
kind = "sim"
options = {{ seed = {seed}, duration_s = {duration}, imu_grade = "ln200", gnss_model = "spp" }}
"""

#: the noise model of the drive config: the LN-200 grade of fgnav.sim (configs/nagoya-ln200.toml)
IMU_TOML = """[imu]
gyro_arw_deg_rthr = 0.07
acc_vrw_mps_rthr = 0.02942
gyro_bias_sigma_deg_per_h = 0.1
acc_bias_sigma_mg = 0.03
bias_tau_s = 3600.0
gyro_turn_on_sigma_deg_per_h = 1.0
acc_turn_on_sigma_mg = 0.3
rate_hz = 200.0
"""

#: case name -> (config, backend, extra TOML appended to the drive config)
CASES = {
    "ekf": ("drive", "ekf", '[ekf]\noutput = "imu"\n'),
    "isam2": ("drive", "isam2", ""),
    "batch": ("drive", "batch", ""),
    "hguide-ekf": ("hguide-hill", "ekf", None),
    "hguide-isam2": ("hguide-hill", "isam2", None),
}


def make_drive(folder: Path, seed: int, duration_s: float) -> tuple[float, str]:
    """Generate the drive into ``folder`` (once: delete the folder to regenerate); returns its duration [s] and the
    text of the drive config (without the case's extra keys)."""
    sys.path.insert(0, str(ROOT / "bench"))
    from generate_sets import generate  # noqa: PLC0415 (bench helper; imports fgnav)

    folder.mkdir(parents=True, exist_ok=True)
    sim = folder / "e2e-sim.toml"
    sim.write_text(SIM_TOML.format(seed=seed, duration=float(duration_s)))
    meta_path = folder / "e2e-sim" / "meta.json"
    if not meta_path.is_file():
        t0 = time.perf_counter()
        generate(str(sim), None, folder)
        print(f"generated the drive in {time.perf_counter() - t0:.1f} s: {folder / 'e2e-sim'}", file=sys.stderr)
    meta = json.loads(meta_path.read_text())
    week, lever = meta["kfgins_gps_week"], meta["lever_arm_b_m"]
    base = (f'backend = "ekf"\n[dataset]\nname = "e2e-drive"\nkind = "files"\n'
            f'[dataset.imu]\npath = "e2e-sim/imu.txt"\nformat = "kfgins"\nweek = {week}\nrate_hz = 200.0\n'
            f'[dataset.gnss]\npath = "e2e-sim/gnss.txt"\nformat = "kfgins"\nweek = {week}\nlever_arm_b_m = {lever}\n'
            f'[dataset.truth]\npath = "e2e-sim/truth.nav"\nformat = "kfgins-nav"\n'
            f'lever_arm_b_m = {meta["truth_lever_arm_b_m"]}\n' + IMU_TOML)
    return float(meta["duration_s"]), base


def case_config(folder: Path, base_text: str, name: str) -> str:
    cfg, _, extra = CASES[name]
    if cfg != "drive":
        return cfg
    path = folder / f"drive-{name}.toml"
    path.write_text(base_text + (extra or ""))
    return str(path)


def run_child(argv: list[str], env: dict) -> tuple[float, float, int, str, float]:
    """Run ``argv``; returns (wall [s], peak RSS [MB], exit status, stderr tail, CPU [s]: user + system of the
    child and the helper processes it waited for)."""
    t0 = time.perf_counter()
    p = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = p.stderr.read().decode(errors="replace")
    _, status, usage = os.wait4(p.pid, 0)
    wall = time.perf_counter() - t0
    p.returncode = os.waitstatus_to_exitcode(status)
    return wall, usage.ru_maxrss / 1024.0, p.returncode, err[-2000:], usage.ru_utime + usage.ru_stime


def one_case(name: str, config: str, out: Path, env: dict, profile: Path | None) -> dict:
    _, backend, _ = CASES[name]
    if out.exists():
        shutil.rmtree(out)
    prefix = [sys.executable] + (["-m", "cProfile", "-o", str(profile)] if profile else [])
    argv = prefix + ["-m", "fgnav", "run", config, "--backend", backend, "--out", str(out), "--quiet"]
    wall, rss, rc, err, cpu = run_child(argv, env)
    if rc != 0:
        raise RuntimeError(f"{name}: exit {rc}: {err}")
    metrics = json.loads((out / "metrics.json").read_text())
    stages = metrics.get("timing", {}).get("stages_s", {})
    peaks = metrics.get("timing", {}).get("peak_rss_mb_after", {})
    return {"wall_s": wall, "rss_mb": rss, "cpu_s": cpu, "stages": stages, "peaks": peaks,
            "cpu_stages": metrics.get("timing", {}).get("stages_cpu_s", {}), "errors": metrics.get("errors")}


def _stage_names(records) -> list[str]:
    """Every stage name in the records, in :data:`fgnav.timing.STAGE_ORDER` (then first-seen) order."""
    from fgnav.timing import STAGE_ORDER  # noqa: PLC0415 (bench: the repository is on sys.path via common)

    seen: list[str] = []
    for rec in records:
        seen += [k for k in rec if k not in seen]
    return [k for k in STAGE_ORDER if k in seen] + [k for k in seen if k not in STAGE_ORDER]


def stage_table(results: dict[str, list[dict]], durations: dict[str, float]) -> str:
    names = _stage_names(r["stages"] for runs in results.values() for r in runs)
    header = ["case", "wall s", "× real time", "peak RSS MB", "start-up s", *[f"{k} s" for k in names]]
    rows = []
    for case, runs in results.items():
        wall = statistics.median(r["wall_s"] for r in runs)
        rss = statistics.median(r["rss_mb"] for r in runs)
        med = {k: statistics.median(r["stages"].get(k, 0.0) for r in runs) for k in names}
        startup = statistics.median(r["wall_s"] - sum(r["stages"].values()) for r in runs)
        rows.append([case, f"{wall:.2f}", f"{durations[case] / wall:.0f}", f"{rss:.0f}", f"{startup:.2f}",
                     *[f"{med[k]:.2f}" for k in names]])
    return md_table(header, rows)


def cpu_table(results: dict[str, list[dict]]) -> str:
    """CPU seconds per stage (medians; the main process's threads, not the figure helpers) and of the whole
    process tree: what each stage costs whatever the load (the wall times above grow with the machine's load)."""
    names = _stage_names(r["cpu_stages"] for runs in results.values() for r in runs)
    rows = []
    for case, runs in results.items():
        med = {k: statistics.median(r["cpu_stages"].get(k, 0.0) for r in runs) for k in names}
        rows.append([case, f"{statistics.median(r['cpu_s'] for r in runs):.2f}", *[f"{med[k]:.2f}" for k in names]])
    return md_table(["case", "CPU s (all processes)", *[f"{k} s" for k in names]], rows)


def memory_table(results: dict[str, list[dict]]) -> str:
    """Peak RSS [MB] of the child at the end of each stage (last run): where the memory grows."""
    names = _stage_names(runs[-1]["peaks"] for runs in results.values())
    rows = [[case, *[f"{runs[-1]['peaks'].get(k, float('nan')):.0f}" for k in names]] for case, runs in results.items()]
    return md_table(["case", *[f"after {k}" for k in names]], rows)


def profile_top(path: Path, n: int) -> str:
    """The ``n`` functions with the largest own time, and the ``n`` largest cumulative times (fgnav's only)."""
    st = pstats.Stats(str(path))
    own = sorted(st.stats.items(), key=lambda kv: -kv[1][2])[:n]
    cum = sorted(((k, v) for k, v in st.stats.items() if "fgnav" in k[0]), key=lambda kv: -kv[1][3])[:n]

    def label(k):
        f, line, fn = k
        return f"{fn} ({Path(f).name}:{line})"

    rows = [["own", label(k), f"{v[2]:.2f}", v[1]] for k, v in own]
    rows += [["cumulative", label(k), f"{v[3]:.2f}", v[1]] for k, v in cum]
    return md_table(["kind", "function", "s", "calls"], rows)


def time_help(env: dict, runs: int) -> float:
    walls = [run_child([sys.executable, "-m", "fgnav", "--help"], env)[0] for _ in range(max(runs, 3))]
    return statistics.median(walls)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1, help="runs per case (medians)")
    ap.add_argument("--cases", default=",".join(CASES), help=f"comma-separated, of {list(CASES)}")
    ap.add_argument("--duration", type=float, default=1605.0, help="drive duration [s] (default 1605)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--work", default=None, help="folder for the drive and the runs (default: a temp folder)")
    ap.add_argument("--profile", action="store_true", help="one extra cProfile run per case; print the top items")
    ap.add_argument("--top", type=int, default=12, help="profile items per case")
    args = ap.parse_args()
    work = Path(args.work) if args.work else Path(tempfile.gettempdir()) / "fgnav-bench-e2e"
    cases = [c.strip() for c in args.cases.split(",") if c.strip()]
    bad = [c for c in cases if c not in CASES]
    if bad:
        ap.error(f"unknown case(s) {bad}")
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    drive_s, base = make_drive(work, args.seed, args.duration)
    durations = {c: (drive_s if CASES[c][0] == "drive" else 0.0) for c in cases}
    results: dict[str, list[dict]] = {}
    for c in cases:
        cfg = case_config(work, base, c)
        results[c] = [one_case(c, cfg, work / f"out-{c}", env, None) for _ in range(args.runs)]
        if not durations[c]:
            durations[c] = hguide_duration(work / f"out-{c}")
        print(f"{c}: {[round(r['wall_s'], 2) for r in results[c]]} s", file=sys.stderr)
    load = os.getloadavg()
    print(f"# fgnav end to end ({args.runs} run(s) per case, medians; load average {load[0]:.1f} {load[1]:.1f} "
          f"{load[2]:.1f} on {os.cpu_count()} CPUs)\n")
    print(f"drive: {drive_s:.0f} s at 200 Hz in KF-GINS text formats ({work / 'e2e-sim'})\n")
    print(stage_table(results, durations))
    print("\nCPU seconds per stage (medians):\n")
    print(cpu_table(results))
    print("\npeak RSS [MB] at the end of each stage:\n")
    print(memory_table(results))
    print(f"\n`fgnav --help`: {time_help(env, args.runs):.2f} s")
    if args.profile:
        for c in cases:
            prof = work / f"profile-{c}.out"
            one_case(c, case_config(work, base, c), work / f"out-{c}-profile", env, prof)
            print(f"\n## profile: {c}\n\n{profile_top(prof, args.top)}")
    return 0


def hguide_duration(out: Path) -> float:
    """Duration [s] of a shipped set's run (from its solution's time span)."""
    import numpy as np  # noqa: PLC0415 (only for the shipped sets)

    t = np.loadtxt(out / "solution.csv", delimiter=",", skiprows=1, usecols=0)
    return float(t[-1] - t[0])


if __name__ == "__main__":
    raise SystemExit(main())
