"""Benchmarks of the ``ekf`` / ``ekf-rts`` backends (issue 4); every figure is printed.

    python bench/bench_ekf.py exact          sim-noise-free: errors with GNSS, and after 300 s without GNSS
    python bench/bench_ekf.py consistency    NEES/dof and rms(err/sigma) over N seeds of a noisy simulated drive
    python bench/bench_ekf.py hguide         hguide-hill accuracy from alignment + 60 s (ekf and ekf-rts)
    python bench/bench_ekf.py outage         hguide-hill-outage per-outage max horizontal error, with/without NHC
    python bench/bench_ekf.py outage-exact   error-free IMU + GNSS, 60 s outages: per-outage max horizontal drift
                                             [mm] of the EKF, of a free INS from the true state and from the EKF's
    python bench/bench_ekf.py speed          one hour of 200 Hz IMU + 1 Hz GNSS: × real time, peak memory
    python bench/bench_ekf.py all

Targets (issue 4): exactness < 1 cm / 0.001 deg with GNSS and < 5 cm after 300 s without; NEES/dof in [0.5, 2]
and rms(err/sigma) in [0.5, 1.5] over >= 20 seeds; hguide-hill horizontal RMS <= 0.25 m, up <= 0.6 m, velocity
<= 0.05 m/s, roll/pitch <= 0.03 deg, heading <= 0.2 deg; hguide-hill-outage mean of per-outage max horizontal
error <= 2 m (worst <= 3 m) with NHC; error-free data with 60 s outages (issue 13): per-outage max horizontal drift
<= ~2 mm; speed >= 120x real time (<= 30 s per hour), peak memory <= 1 GB.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))

from fgnav.backends.ekf import run, run_rts  # noqa: E402
from fgnav.config import Config, DatasetConfig, load_config, replace  # noqa: E402
from fgnav.datasets import load_dataset  # noqa: E402
from fgnav.evaluation import evaluate  # noqa: E402

CONFIGS = ROOT / "configs"


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _with(cfg: Config, section: str, **changes) -> Config:
    """Replace fields of a (possibly nested, dotted) section."""
    parts = section.split(".")
    objs = [cfg]
    for p in parts:
        objs.append(getattr(objs[-1], p))
    new = replace(objs[-1], **changes)
    for obj, p in zip(reversed(objs[:-1]), reversed(parts)):
        new = replace(obj, **{p: new})
    return new


def _conv(m: dict) -> dict:
    e = m["errors"]["converged"]
    vel3 = float(np.sqrt(sum(e[c]["rms"] ** 2 for c in ("vel_north_mps", "vel_east_mps", "vel_up_mps"))))
    return {"horiz_rms_m": e["horizontal_m"]["rms"], "up_rms_m": e["up_m"]["rms"], "vel_rms_3d_mps": vel3,
            "vel_rms_per_axis_mps": [e[c]["rms"] for c in ("vel_north_mps", "vel_east_mps", "vel_up_mps")],
            "roll_rms_deg": e["roll_deg"]["rms"], "pitch_rms_deg": e["pitch_deg"]["rms"],
            "heading_rms_deg": e["heading_deg"]["rms"],
            "nees_per_dof": m["consistency"]["converged"]["nees_per_dof"]}


def _fmt(d: dict) -> str:
    return ", ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}" for k, v in d.items())


# --- exactness ---------------------------------------------------------------------------------------------------

def _sim_traj(cfg: Config):
    """The continuous trajectory a ``sim`` set (default anchor and start) was synthesized from."""
    from fgnav.constants import DEG  # noqa: PLC0415
    from fgnav.datasets.synthetic import SIM_ANCHOR_LLA, SIM_T0_S  # noqa: PLC0415
    from fgnav.sim import trajectory as simt  # noqa: PLC0415
    opt = {"duration_s": 1800.0, "heading0_deg": 30.0, **cfg.dataset.options}
    a = SIM_ANCHOR_LLA
    return simt.car_drive((a[0] * DEG, a[1] * DEG, a[2]), t_start_s=SIM_T0_S, duration_s=opt["duration_s"],
                          heading0_deg=opt["heading0_deg"])


def bench_exact() -> None:
    from test_ekf import _errors  # noqa: PLC0415
    cfg = load_config(CONFIGS / "sim-noise-free.toml")
    ds = load_dataset(cfg.dataset)
    print(f"## exactness: sim-noise-free ({ds.duration_s:.0f} s, {ds.imu_rate_hz:.0f} Hz perfect IMU, "
          f"perfect GNSS)")
    traj = _sim_traj(cfg)
    sol = run(ds, cfg, progress=False)
    t, ep, ev, ea, _ = _errors(sol, traj, sol.alignment_time_s + 60.0)
    print(f"with GNSS, from alignment + 60 s ({t.size} epochs): max |pos err| {np.abs(ep).max() * 100:.3f} cm "
          f"(3-D max {np.linalg.norm(ep, axis=1).max() * 100:.3f} cm), max |att err| {np.abs(ea).max():.5f} deg "
          f"(target < 1 cm, < 0.001 deg)")
    t_out = sol.alignment_time_s + 300.0
    ds.outages = [(t_out, t_out + 300.0)]
    cfg_free = _with(cfg, "aiding.constraints", policy="off", zupt=False)
    sol2 = run(ds, cfg_free, progress=False)
    t2, ep2, *_ = _errors(sol2, traj, t_out, t_out + 300.0 - 1e-6)
    e3 = np.linalg.norm(ep2, axis=1)
    print(f"300 s without GNSS (no constraints) from alignment + 300 s: 3-D error at the end {e3[-1] * 100:.2f} cm, "
          f"max {e3.max() * 100:.2f} cm (target < 5 cm)")


# --- consistency -------------------------------------------------------------------------------------------------

def bench_consistency(n_seeds: int, duration_s: float) -> None:
    from test_ekf import MATCHED_IMU, WHITE_GNSS, _cfg, _errors  # noqa: PLC0415
    from test_ekf_support import make_dataset, short_drive  # noqa: PLC0415
    traj = short_drive(duration_s, static_s=30.0)
    cfg = _cfg(MATCHED_IMU.to_noise_config(), constraints=dict(policy="off"))
    res = []
    t0 = time.perf_counter()
    for seed in range(n_seeds):
        ds, _ = make_dataset(traj, MATCHED_IMU, WHITE_GNSS, seed=1000 + seed)
        sol = run(ds, cfg, progress=False)
        res.append(_errors(sol, traj, sol.alignment_time_s + 30.0))
    print(f"## consistency: {n_seeds} seeds x {duration_s:.0f} s simulated drive (HG4930 white noise + "
          f"Gauss-Markov + turn-on bias at 100 Hz; GNSS white 0.3/0.6 m, 0.03/0.06 m/s), 15 states, from "
          f"alignment + 30 s [{time.perf_counter() - t0:.0f} s]")
    for g, name in enumerate(("position", "velocity", "attitude")):
        z = np.concatenate([r[1 + g] / r[4][g] for r in res])
        nees = float(np.mean(np.sum(z**2, axis=1)) / 3.0)
        rms = np.sqrt(np.mean(z**2, axis=0))
        print(f"{name}: NEES/dof {nees:.2f} (target [0.5, 2]); rms(err/sigma) N/E/D or roll/pitch/heading "
              f"{rms.round(2).tolist()} (target [0.5, 1.5])")


# --- hguide ------------------------------------------------------------------------------------------------------

def _hguide_cfg(name: str, nhc_point: bool = True) -> Config:
    """The shipped config; ``nhc_point=False``: with the NHC point fixed at the IMU (not estimated)."""
    cfg = load_config(CONFIGS / f"{name}.toml")
    return _with(cfg, "aiding.constraints", estimate_nhc_point=bool(nhc_point))


def bench_hguide() -> None:
    warnings.simplefilter("ignore")
    print("## hguide-hill (alignment + 60 s to the end, 1 Hz; reference = the n380's own causal solution)")
    for label, cfg in (("configs/hguide-hill.toml (lever arm, mounting and NHC point estimated)",
                        _hguide_cfg("hguide-hill")),
                       ("same with the NHC point fixed at the IMU", _hguide_cfg("hguide-hill", nhc_point=False))):
        ds = load_dataset(cfg.dataset)
        for backend, fn in (("ekf", run), ("ekf-rts", run_rts)):
            sol = fn(ds, cfg, progress=False)
            m = evaluate(sol, ds, cfg.evaluation)
            print(f"{label} / {backend} [{sol.wall_time_s:.2f} s]: {_fmt(_conv(m))}")
        i = sol.info
        print(f"  estimated: lever arm {np.round(i.get('lever_arm_estimated_b_m'), 3).tolist()} m, mounting rpy "
              f"{np.round(i.get('mounting_estimated_rpy_deg'), 2).tolist()} deg, NHC point "
              f"{np.round(i['nhc_point_estimated_b_m'], 2).tolist() if i.get('nhc_point_estimated_b_m') else None}"
              f" m; rejected {i['rejected_counts']}")
    print("targets: horizontal <= 0.25 m, up <= 0.6 m, velocity <= 0.05 m/s, roll/pitch <= 0.03 deg, "
          "heading <= 0.2 deg")


def bench_outage() -> None:
    warnings.simplefilter("ignore")
    print("## hguide-hill-outage: 60 s outages every 180 s; per-outage max horizontal error [m]")
    base = _hguide_cfg("hguide-hill-outage")
    ds = load_dataset(base.dataset)
    for label, cfg in (("NHC (mounting + NHC point estimated) + IMU ZUPT", base),
                       ("no NHC, IMU ZUPT", _with(base, "aiding.constraints", nhc=False)),
                       ("NHC, thesis policy (NHC only in outages, mounting/NHC point calibrated by NHC at every slot)",
                        _with(base, "aiding.constraints", policy="thesis")),
                       ("NHC, thesis policy, installation from a calibration pass (ekf.installation_calibration"
                        " = 'pass')", _with(_with(base, "aiding.constraints", policy="thesis"), "ekf",
                                             installation_calibration="pass")),
                       ("NHC, policy always, installation from a calibration pass",
                        _with(base, "ekf", installation_calibration="pass")),
                       ("NHC with the NHC point fixed at the IMU", _hguide_cfg("hguide-hill-outage", False))):
        for backend, fn in (("ekf", run), ("ekf-rts", run_rts)):
            sol = fn(ds, cfg, progress=False)
            m = evaluate(sol, ds, cfg.evaluation)
            o = m["outages"]
            per = [round(p["max_horizontal_m"], 2) for p in o["per_outage"]]
            print(f"{label} / {backend}: per outage {per}, mean {o['mean_max_horizontal_m']:.2f}, "
                  f"worst {o['worst_max_horizontal_m']:.2f}")
    print("target (with NHC): mean <= 2 m, worst <= 3 m")


# --- speed -------------------------------------------------------------------------------------------------------

def _speed_child(hours: float, backend: str, output: str, n_states: int, repeats: int, cov_dt: float) -> dict:
    warnings.simplefilter("ignore")
    t0 = time.perf_counter()
    dcfg = DatasetConfig(name="sim-speed", kind="sim",
                         options={"seed": 3, "duration_s": 3600.0 * hours, "imu_grade": "hg4930",
                                  "imu_rate_hz": 200.0, "gnss_model": "spp"})
    ds = load_dataset(dcfg)
    t_gen = time.perf_counter() - t0
    cfg = Config()
    cfg = _with(cfg, "ekf", output=output, n_states=n_states, cov_interval_s=cov_dt)
    cfg = replace(cfg, imu=replace(cfg.imu, gyro_arw_deg_rthr=0.04, acc_vrw_mps_rthr=0.03))
    fn = run if backend == "ekf" else run_rts
    fn(ds, cfg, progress=False)  # warm-up (numba cache)
    times, cpu = [], []
    for _ in range(repeats):
        t1, c1 = time.perf_counter(), time.process_time()
        sol = fn(ds, cfg, progress=False)
        times.append(time.perf_counter() - t1)
        cpu.append(time.process_time() - c1)
    rss_after = _maxrss_mb()
    import tracemalloc  # noqa: PLC0415
    tracemalloc.start()
    fn(ds, cfg, progress=False)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return {"data_s": ds.duration_s, "imu_rate_hz": ds.imu_rate_hz, "gen_s": t_gen, "times_s": times,
            "median_s": float(np.median(times)), "cpu_median_s": float(np.median(cpu)), "peak_mb": rss_after,
            "load_avg_1min": os.getloadavg()[0], "backend_peak_mb": peak / 2**20,
            "n_out": len(sol.traj)}


def bench_speed(hours: float, repeats: int) -> None:
    print(f"## speed: {hours:.2f} h simulated drive, 200 Hz IMU (HG4930), 1 Hz GNSS; median of {repeats} runs after "
          f"a warm-up; each case in its own process (peak RSS includes data generation)")
    for backend, output, n, cov_dt in (("ekf", "gnss", 15, 0.0), ("ekf", "gnss", 21, 0.0), ("ekf", "gnss", 27, 0.0),
                                       ("ekf", "gnss", 27, 0.02), ("ekf", "imu", 15, 0.0),
                                       ("ekf-rts", "gnss", 15, 0.0), ("ekf-rts", "gnss", 27, 0.0)):
        cmd = [sys.executable, __file__, "_speed_child", "--hours", str(hours), "--backend", backend, "--output",
               output, "--n-states", str(n), "--repeats", str(repeats), "--cov-interval", str(cov_dt)]
        out = subprocess.run(cmd, capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{backend} n_states={n} output={output} cov_interval_s={cov_dt}: median {r['median_s']:.1f} s for {r['data_s']:.0f} s "
              f"of data = {r['data_s'] / r['median_s']:.0f}x real time (runs {np.round(r['times_s'], 1).tolist()}; "
              f"CPU {r['cpu_median_s']:.1f} s = {r['data_s'] / r['cpu_median_s']:.0f}x; load avg "
              f"{r['load_avg_1min']:.1f}), "
              f"peak RSS {r['peak_mb']:.0f} MB (process, incl. simulating the data), backend's own peak "
              f"allocation {r['backend_peak_mb']:.0f} MB (tracemalloc), {r['n_out']} output rows")
    print("target: >= 120x real time (<= 30 s per hour), peak memory <= 1 GB")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["exact", "consistency", "hguide", "outage", "outage-exact", "speed", "all",
                                     "_speed_child"])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--duration", type=float, default=600.0)
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--backend", default="ekf")
    ap.add_argument("--output", default="gnss")
    ap.add_argument("--n-states", type=int, default=15)
    ap.add_argument("--cov-interval", type=float, default=0.0)
    a = ap.parse_args(argv)
    if a.what == "_speed_child":
        print(json.dumps(_speed_child(a.hours, a.backend, a.output, a.n_states, a.repeats, a.cov_interval)))
        return
    if a.what in ("exact", "all"):
        bench_exact()
    if a.what in ("consistency", "all"):
        bench_consistency(a.seeds, a.duration)
    if a.what in ("hguide", "all"):
        bench_hguide()
    if a.what in ("outage", "all"):
        bench_outage()
    if a.what in ("outage-exact", "all"):
        from outage_exact import bench_outage_exact  # noqa: PLC0415
        bench_outage_exact(_sim_traj)
    if a.what in ("speed", "all"):
        bench_speed(a.hours, a.repeats)


if __name__ == "__main__":
    main()
