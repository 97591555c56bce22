"""Throughput, latency, memory and cost growth of every backend on one simulated hour (issue 7); prints figures.

    python bench/bench_throughput.py [--quick] [--minutes 60] [--repeats 3] [--backends gnss,ekf,ekf-rts,isam2,batch]

Data: a :mod:`fgnav.sim` segment car drive (``fgnav.datasets.synthetic.load_sim``: 120 s standstill, figure-8,
then blocks of turns, hills and stops), ``--minutes`` long (60; ``--quick``: 10), IMU at industrial-MEMS grade
(``fgnav.sim.imu.HG4930``, resampled to 200 Hz), single-point GNSS at 1 Hz (``gnss_model = "spp"``), seed 1.
The filter-side IMU model is the grade's ``to_noise_config()``; everything else is the default configuration.
The drive is generated once and cached in ``bench/results/cache/`` (git-ignored).

Measured, each backend in its own process (so that ``ru_maxrss`` is that backend's peak):

- throughput: median wall time of ``--repeats`` runs; × real time = data duration / median wall time;
- peak resident memory of the process (data loaded included) and the resident memory after loading the data;
- cost growth: the same backend on the first 10, 30 and 60 minutes of the drive (``--quick``: 4, 7, 10),
  median wall times in the same process after one untimed warm-up run on the shortest length (numba compilation,
  first gtsam calls), and the exponent log(t_long / t_short) / log(L_long / L_short);
- iSAM2 latency per 10-minute block: the solver-update time per keyframe (``info["latency_blocks"]`` of the isam2
  backend) and, from an as-fast-as-possible :func:`fgnav.replay.replay`, the end-to-end compute time per epoch
  (factors, solver, output rows) for ``isam2`` and ``ekf``.

A backend that is missing or fails is reported as such and the others go on.
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
import platform
import statistics
import subprocess
import sys
import time
import traceback
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from common import ROOT, md_table, peak_rss_mb

from fgnav.backends import BACKEND_NAMES, ONLINE_BACKENDS

BACKENDS = BACKEND_NAMES
CACHE = ROOT / "bench" / "results" / "cache"
BLOCK_S = 600.0
#: child processes that run longer than this are stopped [s]
CHILD_TIMEOUT_S = 3600.0


def drive_config(minutes: float):
    """The run configuration of the benchmark drive (see the module docstring)."""
    from fgnav.config import Config, DatasetConfig
    from fgnav.sim.imu import HG4930

    grade = HG4930.replace(rate_hz=200.0)
    ds = DatasetConfig(name=f"sim-hg4930-{minutes:g}min", kind="sim",
                       options={"seed": 1, "duration_s": 60.0 * minutes, "imu_grade": "hg4930",
                                "imu_rate_hz": 200.0, "gnss_model": "spp"})
    return Config(dataset=ds, imu=grade.to_noise_config())


def cached_drive(minutes: float) -> Path:
    """Generate (once) and pickle the benchmark drive; returns the cache file."""
    from fgnav.datasets import load_dataset

    CACHE.mkdir(parents=True, exist_ok=True)
    path = CACHE / f"sim-hg4930-{minutes:g}min-seed1.pkl"
    if not path.is_file():
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            data = load_dataset(drive_config(minutes).dataset)
        tmp = path.with_suffix(".tmp")
        tmp.write_bytes(pickle.dumps(data))
        tmp.replace(path)
        print(f"generated {path.name}: {len(data.imu)} IMU rows, {len(data.gnss)} fixes in "
              f"{time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return path


def _prefix(data, minutes: float):
    """The first ``minutes`` of the drive (IMU, GNSS and truth)."""
    from fgnav import schema as S

    t0 = float(data.imu[S.T].iloc[0])
    t1 = t0 + 60.0 * minutes + 1e-6
    out = replace(data)
    for attr in ("imu", "gnss", "truth"):
        df = getattr(data, attr)
        if df is not None:
            t = df[S.T].to_numpy()
            setattr(out, attr, df.loc[t <= t1].reset_index(drop=True))
    return out


def _blocks(t_s: np.ndarray, x_ms: np.ndarray, block_s: float = BLOCK_S) -> list[dict]:
    b = np.floor((t_s - t_s[0]) / block_s).astype(int)
    return [{"block": int(i), "n": int((b == i).sum()), "p50_ms": float(np.percentile(x_ms[b == i], 50)),
             "p95_ms": float(np.percentile(x_ms[b == i], 95)), "max_ms": float(x_ms[b == i].max())}
            for i in np.unique(b)]


def child(backend: str, cache: Path, minutes_list: list[float], repeats: int, replay_latency: bool) -> dict:
    """One backend in this process: growth points (the longest is the throughput figure), memory, latency."""
    from fgnav.backends import get_backend

    data = pickle.loads(cache.read_bytes())
    out: dict = {"backend": backend, "rss_after_load_mb": peak_rss_mb(), "growth": []}
    cfg = replace(drive_config(max(minutes_list)), backend=backend)
    try:
        fn = get_backend(backend)
    except NotImplementedError as e:
        return {**out, "status": f"not available: {e}"}
    # one untimed warm-up run (numba compilation, first gtsam calls) on the shortest drive
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            fn(_prefix(data, min(minutes_list)), cfg, False)
    except Exception as e:  # the timed runs report it
        out["warmup_error"] = f"{type(e).__name__}: {e}"
    out["warmup_s"] = time.perf_counter() - t0
    for minutes in sorted(minutes_list):
        d = _prefix(data, minutes)
        times, sol = [], None
        try:
            for _ in range(repeats):
                t0 = time.perf_counter()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    sol = fn(d, cfg, False)
                times.append(time.perf_counter() - t0)
        except Exception as e:  # reported in the table; the other lengths go on
            out.setdefault("errors", []).append(f"{minutes:g} min: {type(e).__name__}: {str(e)[:300]}")
            continue
        med = statistics.median(times)
        out["growth"].append({"minutes": minutes, "data_s": d.duration_s, "wall_s": times, "median_s": med,
                              "x_real_time": d.duration_s / med, "rows": len(sol.traj)})
        if minutes == max(minutes_list) and backend == "isam2":
            run = sol.run_info
            lat = run.timing.latency
            out["latency_blocks_solver"] = run.extra.get("latency_blocks")
            out["latency_solver_ms"] = run.extra.get("latency_solver_ms")
            out["latency_epoch_ms"] = (None if lat is None else
                                       {"p50": lat.p50_ms, "p95": lat.p95_ms, "max": lat.max_ms})
    out["peak_rss_mb"] = peak_rss_mb()
    if replay_latency and backend in ONLINE_BACKENDS:
        from fgnav.replay import LatencyModel, replay

        d = _prefix(data, max(minutes_list))
        t, c = [], []
        t0 = time.perf_counter()
        for row in replay(cfg, backend, data=d, latency=LatencyModel(gnss_delay_s=0.1)):
            if row["type"] == "summary":
                out["replay_summary"] = {k: row[k] for k in ("latency_s", "compute_ms", "n_epochs", "n_estimates",
                                                             "messages")}
            else:
                t.append(row["epoch_t_s"])
                c.append(row["compute_s"])
        out["replay_wall_s"] = time.perf_counter() - t0
        t, c = np.asarray(t), 1e3 * np.asarray(c)
        # one compute time per epoch (rows of the same epoch share it)
        first = np.concatenate([[True], np.diff(t) != 0]) if t.size else np.zeros(0, bool)
        out["latency_blocks_replay"] = _blocks(t[first], c[first]) if first.any() else []
    out["status"] = "ok" if not out.get("errors") else "failed: " + "; ".join(out["errors"])
    return out


def run_child(backend: str, cache: Path, minutes_list, repeats: int, replay_latency: bool) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve()), "_child", backend, str(cache),
           ",".join(f"{m:g}" for m in minutes_list), str(repeats), "1" if replay_latency else "0"]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=CHILD_TIMEOUT_S, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"backend": backend, "status": f"timeout after {CHILD_TIMEOUT_S:.0f} s"}
    if p.returncode != 0:
        tail = (p.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"backend": backend, "status": f"failed (exit {p.returncode}): {tail}"}
    return json.loads(p.stdout.strip().splitlines()[-1])


def fmt(v, d=1):
    return "—" if v is None else f"{v:.{d}f}"


def report(results: list[dict], minutes: float, minutes_list, repeats: int, gen_info: str) -> str:
    lines = [f"## Throughput, memory and cost growth (bench/bench_throughput.py)",
             f"Data: fgnav.sim segment car drive, {minutes:g} min, HG4930-grade IMU (industrial MEMS) at 200 Hz, "
             f"SPP GNSS at 1 Hz, seed 1 ({gen_info}). Machine: {platform.machine()}, {os.cpu_count()} cores, "
             f"Python {platform.python_version()}. Wall times: median of {repeats} run(s) in one process per "
             f"backend; × real time = data duration / median wall time.", ""]
    rows = []
    for r in results:
        g = {x["minutes"]: x for x in r.get("growth", [])}
        top = g.get(max(minutes_list)) if g else None
        rows.append([r["backend"], r["status"] if len(r["status"]) <= 60 else r["status"][:57] + "...",
                     fmt(top["median_s"], 2) if top else "—", fmt(top["x_real_time"], 0) if top else "—",
                     fmt(r.get("peak_rss_mb"), 0), fmt(r.get("rss_after_load_mb"), 0)])
    lines.append(md_table(["backend", "status", f"wall [s] ({max(minutes_list):g} min)", "× real time",
                           "peak RSS [MB]", "RSS after loading data [MB]"], rows))
    failed = [r for r in results if r["status"] != "ok"]
    if failed:
        lines += [""] + [f"- {r['backend']}: {r['status']}" for r in failed]
    lo, hi = min(minutes_list), max(minutes_list)
    rows = []
    for r in results:
        g = {x["minutes"]: x for x in r.get("growth", [])}
        if not g:
            continue
        cells = [r["backend"]] + [fmt(g[m]["median_s"], 2) if m in g else "—" for m in sorted(minutes_list)]
        cells += [fmt(g[m]["median_s"] / m * 60.0, 2) if m in g else "—" for m in (lo, hi)]
        expo = (np.log(g[hi]["median_s"] / g[lo]["median_s"]) / np.log(hi / lo)
                if lo in g and hi in g and g[lo]["median_s"] > 0 else None)
        cells.append(fmt(expo, 2))
        rows.append(cells)
    if rows:
        lines += ["", "Cost growth with drive length (median wall time [s]; exponent 1 = linear):", ""]
        lines.append(md_table(["backend"] + [f"{m:g} min" for m in sorted(minutes_list)]
                              + [f"s per hour of data ({lo:g} min)", f"s per hour of data ({hi:g} min)",
                                 "exponent"], rows))
    for r in results:
        for key, title in (("latency_blocks_solver", "solver update per keyframe (info['latency_blocks'])"),
                           ("latency_blocks_replay", "end-to-end compute per epoch in fgnav.replay")):
            blocks = r.get(key)
            if blocks:
                lines += ["", f"{r['backend']} latency per 10-minute block, {title}:", ""]
                lines.append(md_table(["block", "epochs", "p50 [ms]", "p95 [ms]", "max [ms]"],
                                      [[f"{b['block'] * 10}-{b['block'] * 10 + 10} min", b["n"], fmt(b["p50_ms"], 2),
                                        fmt(b["p95_ms"], 2), fmt(b["max_ms"], 2)] for b in blocks]))
        le = r.get("latency_epoch_ms")
        if le:
            lines.append(f"\n{r['backend']} whole {max(minutes_list):g}-min run, per keyframe (factors + solver + "
                         f"output, info['latency_epoch_ms']): p50 {fmt(le.get('p50'), 2)} ms, p95 "
                         f"{fmt(le.get('p95'), 2)} ms, max {fmt(le.get('max'), 2)} ms.")
        rs = r.get("replay_summary")
        if rs:
            lat = rs["latency_s"]
            lines.append(f"\n{r['backend']} replay (as fast as possible, GNSS delay 0.1 s, {rs['n_epochs']} epochs): "
                         f"latency p50 {fmt(1e3 * lat['p50'])} ms, p95 {fmt(1e3 * lat['p95'])} ms, max "
                         f"{fmt(1e3 * lat['max'])} ms (data clock: waiting for the data + compute); compute p50 "
                         f"{fmt(rs['compute_ms']['p50'], 2)} ms, p95 {fmt(rs['compute_ms']['p95'], 2)} ms, max "
                         f"{fmt(rs['compute_ms']['max'], 2)} ms; replay wall time {fmt(r.get('replay_wall_s'))} s.")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "_child":
        backend, cache, mins, repeats, rl = argv[1:6]
        try:
            res = child(backend, Path(cache), [float(m) for m in mins.split(",")], int(repeats), rl == "1")
        except Exception as e:  # reported by the parent; the other backends go on
            traceback.print_exc()
            res = {"backend": backend, "status": f"failed: {type(e).__name__}: {e}"}
        print(json.dumps(res))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="10-minute drive, growth 4/7/10 min, one repeat")
    ap.add_argument("--minutes", type=float, default=None, help="drive length [min] (default 60; quick 10)")
    ap.add_argument("--repeats", type=int, default=None, help="runs per timing (default 3; quick 1)")
    ap.add_argument("--backends", default=",".join(BACKENDS))
    ap.add_argument("--json", default=None, help="also write the raw figures to this file")
    a = ap.parse_args(argv)
    minutes = a.minutes if a.minutes is not None else (10.0 if a.quick else 60.0)
    repeats = a.repeats if a.repeats is not None else (1 if a.quick else 3)
    # lengths of the growth series (the 120 s standstill at the start is included in every length)
    minutes_list = [round(minutes * f, 3) for f in ((0.4, 0.7, 1.0) if a.quick else (1 / 6, 0.5, 1.0))]
    t0 = time.perf_counter()
    cache = cached_drive(minutes)
    gen_info = f"cached in {cache.relative_to(ROOT)}, prepared in {time.perf_counter() - t0:.1f} s"
    results = []
    for b in [x.strip() for x in a.backends.split(",") if x.strip()]:
        t1 = time.perf_counter()
        r = run_child(b, cache, minutes_list, repeats, replay_latency=b in ONLINE_BACKENDS)
        print(f"{b}: {r['status']} ({time.perf_counter() - t1:.0f} s)", file=sys.stderr)
        results.append(r)
    text = report(results, minutes, minutes_list, repeats, gen_info)
    print(text)
    if a.json:
        Path(a.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
