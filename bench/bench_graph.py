"""Benchmarks of the factor-graph backends (isam2, batch); every figure is printed.

    python bench/bench_graph.py speed [--hours 1.0]     one hour of 200 Hz IMU + 1 Hz GNSS (simulated, tactical IMU)
    python bench/bench_graph.py nhc                      NHC as C++ between-factor vs Python CustomFactor
    python bench/bench_graph.py datasets [NAME ...]      filter vs smoother on the shared datasets
    python bench/bench_graph.py urban [NAME ...] [--seeds 1 2 3]   every backend via the pipeline on the urban sets
    python bench/bench_graph.py all

Targets (issue 5): isam2 ≥ 100× real time, per-epoch latency p95 ≤ 5 ms and max ≤ 50 ms, flat over the hour
(p50/p95/max per 10-minute block), batch ≤ 120 s, peak memory ≤ 1 GB. Each backend of the speed benchmark runs in
its own process so that its peak resident memory (``ru_maxrss``) is its own (data generation included).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import resource
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests"))

from fgnav.backends import NAVIGATION_BACKENDS  # noqa: E402
from fgnav.config import Config  # noqa: E402

DATASETS = ["hguide-hill", "hguide-hill-outage", "nagoya-ln200", "nagoya-motox"]


def _maxrss_mb() -> float:
    """Peak resident memory of this process [MB] (VmHWM: unlike ru_maxrss it is not inherited across exec)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return float(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _speed_config(nhc_factor: str = "between", smoother: str = "fixed_lag", output: str = "keyframe") -> Config:
    from test_graph_sim import TACTICAL
    cfg = Config(backend="isam2", imu=replace(TACTICAL, rate_hz=200.0))
    cons = replace(cfg.aiding.constraints, policy="always", zupt_gnss_speed_mps=0.2)
    return replace(cfg, aiding=replace(cfg.aiding, constraints=cons),
                   graph=replace(cfg.graph, nhc_factor=nhc_factor, smoother=smoother, output=output))


def _make_drive_child(duration_s: float, path: Path) -> None:
    """Generate the drive in a separate process (keeps this process small)."""
    subprocess.run([sys.executable, __file__, "_child", "make", str(duration_s), str(path)], check=True, cwd=ROOT)


def _make_drive(duration_s: float, path: Path, seed: int = 7) -> None:
    from test_graph_sim import simulate_drive
    data = simulate_drive(duration_s=duration_s, seed=seed, imu_rate_hz=200.0)
    with open(path, "wb") as f:
        pickle.dump(data, f)


def _child(backend: str, data_path: str, nhc_factor: str, smoother: str, output: str = "keyframe") -> None:
    """Run one backend on a pickled drive; print one JSON line with the figures."""
    from fgnav.backends.graph import run_batch, run_isam2
    with open(data_path, "rb") as f:
        data = pickle.load(f)
    rss0 = _maxrss_mb()
    cfg = _speed_config(nhc_factor, smoother, output)
    tic = time.perf_counter()
    cpu0 = time.process_time()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = (run_isam2 if backend == "isam2" else run_batch)(data, cfg, progress=False)
    wall = time.perf_counter() - tic
    run = sol.run_info
    info, lat = run.extra, run.timing.latency   # typed fields, and the graph's own detail
    out = {"backend": backend, "wall_s": wall, "duration_s": data.duration_s,
           "causal_s": run.timing.causal_wall_time_s, "smoothing_s": info.get("smoothing_wall_time_s"),
           "causal_cpu_s": info.get("causal_cpu_time_s"), "smoothing_cpu_s": info.get("smoothing_cpu_time_s"),
           "batch_cpu_s": info.get("batch_cpu_time_s"), "wall_cpu_s": time.process_time() - cpu0,
           "batch_lm_s": info.get("batch_wall_time_s"), "n_keyframes": info["n_keyframes"],
           "n_factors": info["n_factors"], "latency_solver_ms": info.get("latency_solver_ms"),
           "latency_epoch_ms": None if lat is None else {"p50": lat.p50_ms, "p95": lat.p95_ms, "max": lat.max_ms},
           "latency_cpu_ms": info.get("latency_solver_cpu_ms"), "blocks": info.get("latency_blocks"),
           "maxrss_before_mb": rss0, "maxrss_mb": _maxrss_mb(), "factor_counts": info.get("factor_counts"),
           "n_rows": len(sol.traj), "n_rows_smoothed": len(sol.smoothed.traj) if sol.smoothed is not None else 0}
    print("RESULT " + json.dumps(out))


def _run_child(backend: str, data_path: Path, nhc_factor: str = "between", smoother: str = "fixed_lag",
               output: str = "keyframe") -> dict:
    cmd = [sys.executable, __file__, "_child", backend, str(data_path), nhc_factor, smoother, output]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[7:])
    raise RuntimeError(f"child {backend} failed:\n{proc.stderr[-3000:]}")


def bench_speed(hours: float) -> None:
    duration = hours * 3600.0
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "drive.pkl"
        tic = time.perf_counter()
        _make_drive_child(duration, path)
        print(f"## speed: {duration:.0f} s simulated drive, 200 Hz IMU, 1 Hz GNSS, NHC every second "
              f"(generated in {time.perf_counter() - tic:.1f} s)")
        r = _run_child("isam2", path)
        lat, ep = r["latency_solver_ms"], r["latency_epoch_ms"]
        rt = r["duration_s"] / r["causal_s"]
        print(f"isam2 causal pass: {r['causal_s']:.1f} s wall for {r['duration_s']:.0f} s of data = {rt:.0f}x real time "
              f"(target >= 100x); CPU {r['causal_cpu_s']:.1f} s = {r['duration_s'] / r['causal_cpu_s']:.0f}x; "
              f"keyframes {r['n_keyframes']}, factors {r['n_factors']}")
        print(f"  load average while running: {os.getloadavg()[0]:.1f} (2 cores shared with other sessions)")
        print(f"  solver latency per keyframe: p50 {lat['p50']:.2f} ms, p95 {lat['p95']:.2f} ms, max {lat['max']:.2f} ms "
              f"(targets p95 <= 5 ms, max <= 50 ms)")
        print(f"  whole keyframe (preintegration + factors + solver + output): p50 {ep['p50']:.2f} ms, "
              f"p95 {ep['p95']:.2f} ms, max {ep['max']:.2f} ms")
        cpu = r["latency_cpu_ms"]
        print(f"  solver CPU time per keyframe: p50 {cpu['p50']:.2f} ms, p95 {cpu['p95']:.2f} ms, max {cpu['max']:.2f} ms "
              f"(insensitive to other processes on the shared cores)")
        print("  per 10-minute block:  block | n | wall p50 / p95 / max ms | CPU p50 / p95 / max ms | iSAM2 factor "
              "slots / live factors at the block's end")
        for b in r["blocks"]:
            print(f"    {b['block']:2d} | {b['n']:5d} | {b['p50_ms']:.2f} / {b['p95_ms']:.2f} / {b['max_ms']:.2f} | "
                  f"{b['cpu_p50_ms']:.2f} / {b['cpu_p95_ms']:.2f} / {b['cpu_max_ms']:.2f} | "
                  f"{b.get('solver_factor_slots')} / {b.get('solver_factors_live')}")
        print("  (the fixed-lag smoother reuses the slots marginalisation empties (ISAM2Params.findUnusedFactorSlots): "
              "kept, they grow by 5 per keyframe and slow its batch re-eliminations, about 1 update in 5)")
        print(f"  final smoothing of the whole graph: {r['smoothing_s']:.1f} s wall, {r['smoothing_cpu_s']:.1f} s CPU; "
              f"isam2 total wall {r['wall_s']:.1f} s")
        print(f"  peak memory (process, incl. data): {r['maxrss_mb']:.0f} MB (after loading data "
              f"{r['maxrss_before_mb']:.0f} MB) (target <= 1024 MB)")
        ri = _run_child("isam2", path, output="imu")
        print(f"isam2 with graph.output = imu (every IMU row with sigmas, filtered {ri['n_rows']} and smoothed "
              f"{ri['n_rows_smoothed']} rows): total {ri['wall_s']:.1f} s wall / {ri['wall_cpu_s']:.1f} s CPU "
              f"(causal {ri['causal_s']:.1f} s wall / {ri['causal_cpu_s']:.1f} s CPU) vs keyframe output "
              f"{r['wall_s']:.1f} s / {r['wall_cpu_s']:.1f} s CPU; peak memory {ri['maxrss_mb']:.0f} MB")
        b = _run_child("batch", path)
        print(f"batch: total {b['wall_s']:.1f} s wall / {b['wall_cpu_s']:.1f} s CPU (causal initialisation "
              f"{b['causal_s']:.1f} s + LM and marginals {b['batch_lm_s']:.1f} s wall, {b['batch_cpu_s']:.1f} s CPU) "
              f"(target <= 120 s); peak memory {b['maxrss_mb']:.0f} MB")


def bench_nhc() -> None:
    """Cost of the NHC formulation vs trajectory length, in the fixed-lag filter and in the whole-graph solve."""
    print("## NHC formulation: C++ BetweenFactorPose3 (rank-2 information) vs Python CustomFactor")
    print("| NHC factor | drive s | keyframes | filter solver wall p50 / p95 / max ms | filter solver CPU p50 / p95 / "
          "max ms | final smoothing s | batch LM s |")
    print("|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for dur in (300.0, 1200.0):
            path = Path(tmp) / f"drive{dur:.0f}.pkl"
            _make_drive_child(dur, path)
            for nf in ("between", "custom"):
                r = _run_child("isam2", path, nf)
                b = _run_child("batch", path, nf)
                lat, cpu = r["latency_solver_ms"], r["latency_cpu_ms"]
                print(f"| {nf} | {dur:.0f} | {r['n_keyframes']} | {lat['p50']:.2f} / {lat['p95']:.2f} / "
                      f"{lat['max']:.2f} | {cpu['p50']:.2f} / {cpu['p95']:.2f} / {cpu['max']:.2f} | "
                      f"{r['smoothing_s']:.2f} | {b['batch_lm_s']:.2f} |")


def _override(cfg, key: str, value):
    """``cfg`` with the dotted ``key`` (e.g. ``aiding.constraints.estimate_nhc_point``) set to ``value``."""
    head, _, rest = key.partition(".")
    if not rest:
        return replace(cfg, **{head: value})
    return replace(cfg, **{head: _override(getattr(cfg, head), rest, value)})


def _dataset_row(name: str, overrides: dict) -> list[str]:
    from fgnav.backends import get_backend
    from fgnav.datasets import load_dataset
    from fgnav.evaluation import evaluate
    from fgnav.pipeline import get_config
    cfg = get_config(name, "isam2")
    for k, v in overrides.items():
        cfg = _override(cfg, k, v)
    data = load_dataset(cfg.dataset)
    rows = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tic = time.perf_counter()
        sol = get_backend("isam2")(data, cfg, False)
        t_isam = time.perf_counter() - tic
        tic = time.perf_counter()
        bat = get_backend("batch")(data, replace(cfg, backend="batch"), False)
        t_bat = time.perf_counter() - tic
        for label, s, wall in (("isam2 filter", sol, t_isam), ("isam2 smoothed", sol.smoothed, t_isam),
                               ("batch", bat, t_bat)):
            s.alignment_time_s = sol.alignment_time_s
            m = evaluate(s, data, cfg.evaluation)
            c = m["errors"]["converged"]
            h = c["horizontal_m"]
            o = m.get("outages")
            out = (f"{o['mean_max_horizontal_m']:.2f} / {o['worst_max_horizontal_m']:.2f}" if o and
                   o.get("mean_max_horizontal_m") is not None else "-")
            vel = max(c[k]["rms"] for k in ("vel_north_mps", "vel_east_mps", "vel_up_mps"))
            rows.append(f"| {name} | {label} | {h['rms']:.2f} | {h['p95']:.2f} | {c['up_m']['rms']:.2f} | {vel:.3f} | "
                        f"{c['roll_deg']['rms']:.3f} | {c['pitch_deg']['rms']:.3f} | {c['heading_deg']['rms']:.3f} | "
                        f"{out} | {wall:.1f} |")
    return rows


def _mean_split(sol, data, t_from_s: float) -> tuple[float, float]:
    """Horizontal error of ``sol`` from ``t_from_s`` split into |mean| and the RMS about the mean [m]."""
    import numpy as np
    from fgnav import schema as S
    from fgnav.evaluation.errors import compute_errors
    e = compute_errors(sol, data.truth)
    e = e[e[S.T] >= t_from_s]
    n, ea = e["north_m"].to_numpy(), e["east_m"].to_numpy()
    return float(np.hypot(n.mean(), ea.mean())), float(np.sqrt(np.mean((n - n.mean())**2 + (ea - ea.mean())**2)))


def _fix_error_floor(data, t_from_s: float, clip_m: float = 10.0) -> tuple[float, float, float]:
    """Mean north / east error of the raw fixes from ``t_from_s`` (fixes within ``clip_m`` of the truth: multipath
    episodes excluded) and its horizontal norm [m]: a constant error common to every fix is unobservable to a
    loosely-coupled GNSS/INS, so a smoother's horizontal RMS cannot fall below about this norm."""
    import numpy as np
    from fgnav import schema as S
    from fgnav.sim.gnss import error_series
    fe = error_series(data.gnss, data.truth)
    fe = fe[fe[S.T] >= t_from_s]
    n, ea = fe["err_north_m"].to_numpy(), fe["err_east_m"].to_numpy()
    ok = np.hypot(n, ea) < clip_m
    return float(n[ok].mean()), float(ea[ok].mean()), float(np.hypot(n[ok].mean(), ea[ok].mean()))


def bench_urban(names: list[str], overrides: dict, seeds: list[int] | None = None) -> None:
    """Filter and smoother of every backend through ``fgnav.pipeline.run`` (pre-processing as in ``fgnav run``).

    Besides RMS / p95 / heading, every row splits the horizontal error into its mean over the section (|mean|) and
    the RMS about that mean; the ``fixes`` row gives the mean error of the raw fixes over the same section — the
    part no loosely-coupled backend can remove (``_fix_error_floor``). ``seeds``: the dataset option ``seed``.
    """
    from fgnav.datasets import load_dataset
    from fgnav.evaluation import evaluate
    from fgnav.pipeline import get_config, run
    if overrides:
        print(f"config overrides: {overrides}")
    print("## urban sets: every backend via fgnav.pipeline.run (section converged; issue 5 targets nagoya-ln200: "
          "filter RMS <= 1.8 / p95 <= 2.5 m, smoother <= 1.5 / 2.0 m; nagoya-motox: filter <= 2.0, smoother <= 1.6 m)")
    print("| dataset | seed | solution | horiz RMS m | horiz p95 m | heading ° | |mean| m | RMS about mean m | wall s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, seed in ((n, s) for n in names for s in (seeds or [None])):
        dcfg = get_config(name).dataset
        if seed is not None:
            dcfg = replace(dcfg, options={**dict(dcfg.options), "seed": seed})
        raw = load_dataset(dcfg)
        floor_done = False
        for be in NAVIGATION_BACKENDS:
            cfg = replace(get_config(name, be), dataset=dcfg)
            for k, v in overrides.items():
                cfg = _override(cfg, k, v)
            tic = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = run(cfg, out_dir=None, progress=False, data=raw)
            wall = time.perf_counter() - tic
            t_from = res.solution.alignment_time_s + res.config.evaluation.converged_after_alignment_s
            seed_s = "-" if seed is None else str(seed)
            if not floor_done:
                fn, fe_, fh = _fix_error_floor(res.dataset, t_from)
                print(f"| {name} | {seed_s} | fixes: mean error N {fn:.2f} / E {fe_:.2f} m | | | | {fh:.2f} | | |")
                floor_done = True
            sols = [(be if be != "isam2" else "isam2 filter", res.solution, res.metrics)]
            if be == "isam2" and res.solution.smoothed is not None:
                sm = res.solution.smoothed
                sm.alignment_time_s = res.solution.alignment_time_s
                sols.append(("isam2 smoothed", sm, evaluate(sm, res.dataset, res.config.evaluation)))
            for label, sol, m in sols:
                c = m["errors"]["converged"]
                mean_h, about = _mean_split(sol, res.dataset, t_from)
                print(f"| {name} | {seed_s} | {label} | {c['horizontal_m']['rms']:.2f} | {c['horizontal_m']['p95']:.2f} | "
                      f"{c['heading_deg']['rms']:.3f} | {mean_h:.2f} | {about:.2f} | {wall:.1f} |", flush=True)


def bench_datasets(names: list[str], overrides: dict) -> None:
    if overrides:
        print(f"config overrides: {overrides}")
    print("## filter vs smoother (section: converged = alignment + 60 s to the end; outages: mean / worst of the "
          "per-outage maximum horizontal error)")
    print("| dataset | solution | horiz RMS m | horiz p95 m | up RMS m | vel RMS m/s (worst axis) | roll ° | pitch ° | "
          "heading ° | outage max mean / worst m | wall s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name in names:
        try:
            for row in _dataset_row(name, overrides):
                print(row)
        except (FileNotFoundError, NotImplementedError, ValueError, RuntimeError) as e:
            first = next((ln.strip() for ln in str(e).splitlines() if ln.strip()), "")
            print(f"| {name} | not run: {type(e).__name__}: {first[:150]} |")
        sys.stdout.flush()


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("what", choices=["speed", "nhc", "datasets", "urban", "all", "_child"])
    ap.add_argument("rest", nargs="*")
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--seeds", type=int, nargs="+", default=None, help="urban: dataset seeds (option 'seed')")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="config override for the datasets benchmark, e.g. aiding.constraints.estimate_nhc_point=True")
    a = ap.parse_args(argv)
    if a.what == "_child":
        if a.rest[0] == "make":
            _make_drive(float(a.rest[1]), Path(a.rest[2]))
        else:
            _child(*a.rest)
        return
    if a.what in ("speed", "all"):
        bench_speed(a.hours)
    if a.what in ("nhc", "all"):
        bench_nhc()
    import ast
    overrides = {k: ast.literal_eval(v) for k, v in (kv.split("=", 1) for kv in a.set)}
    if a.what in ("datasets", "all"):
        bench_datasets(a.rest or DATASETS, overrides)
    if a.what in ("urban", "all"):
        bench_urban(a.rest or ["nagoya-ln200", "nagoya-motox"], overrides, a.seeds)


if __name__ == "__main__":
    main()
