"""Smartphone benchmark (issue 6): the phone sets with their shipped configs, every backend, against the targets.

For ``hguide-motox`` (open sky) and ``nagoya-motox`` (urban canyon), both at Moto-X grade and run with the SAME
estimation settings (``tests/test_phone_pipeline_config.py`` enforces it), each backend runs through
``fgnav.pipeline.run(get_config(name, backend), out_dir=None)`` (the dataset is loaded once per set and handed in
raw, so ``[preprocess]`` is applied exactly as in ``fgnav run``). Printed per backend, section ``converged``:
horizontal RMS, roll/pitch RMS, heading RMS, and the verdict against the issue's targets:

- ``hguide-motox``: smoother heading <= 3 deg, filter <= 5 deg; roll and pitch <= 1 deg; horizontal <= 2 m;
- ``nagoya-motox``: smoother heading <= 1.5 deg, filter <= 3 deg.

Filters: ``ekf``, ``isam2`` (its causal fixed-lag output); smoothers: ``ekf-rts``, ``batch`` and ``isam2 (smoothed)``
(the smoothed trajectory the isam2 run computes at its end). A backend that is missing or fails is reported and the
benchmark goes on. Also printed: the raw-fix row and the automatic pre-processing choices (static-period turn-on
biases against the simulated ones, noise densities, clock offset, magnetometer verdict).

With ``--seeds 1,2,3`` every set is rebuilt with each dataset seed (``dataset.options.seed``: other IMU-error and
fix-error draws, same configuration): the over-fitting guard of issue 6, one row per set × seed × backend.

Run: ``python bench/bench_phone.py [set ...] [--backends ekf,ekf-rts,isam2,batch] [--seeds 1,2,3]`` (the Nagoya
set reads ``data/nagoya_urban``).
"""

from __future__ import annotations

import argparse
import dataclasses
import time
import traceback
import warnings

import numpy as np

import common  # noqa: F401  (puts the repository on sys.path)
from common import md_table

from fgnav import schema as S
from fgnav.backends import NAVIGATION_BACKENDS, SMOOTHER_BACKENDS
from fgnav.config import ConfigError
from fgnav.constants import DEG
from fgnav.evaluation.errors import interpolate_truth
from fgnav.frames import R_ecef_ned, lla_to_ecef
from fgnav.datasets import load_dataset
from fgnav.evaluation import evaluate
from fgnav.pipeline import get_config, run

SETS = ("hguide-motox", "nagoya-motox")
BACKENDS = NAVIGATION_BACKENDS
SMOOTHERS = {*SMOOTHER_BACKENDS, "isam2 (smoothed)"}
#: issue 6 targets [deg, m]; None = no target
TARGETS = {
    "hguide-motox": {"heading_smoother": 3.0, "heading_filter": 5.0, "roll": 1.0, "pitch": 1.0, "horizontal": 2.0},
    "nagoya-motox": {"heading_smoother": 1.5, "heading_filter": 3.0, "roll": None, "pitch": None, "horizontal": None},
}


def _figures(metrics: dict, section: str = "converged") -> dict:
    e = metrics["errors"][section]
    return {"horizontal": e["horizontal_m"]["rms"], "roll": e["roll_deg"]["rms"], "pitch": e["pitch_deg"]["rms"],
            "heading": e["heading_deg"]["rms"]}


def _cell(value, limit) -> str:
    if value is None:
        return "—"
    if limit is None:
        return f"{value:.2f}"
    return f"{value:.2f} {'ok' if value <= limit else 'MISS'} (≤ {limit:g})"


def _row(set_name: str, label: str, fig: dict, wall_s: float | None, seed=None) -> list:
    t = TARGETS.get(set_name, dict.fromkeys(("heading_smoother", "heading_filter", "roll", "pitch", "horizontal")))
    head_lim = t["heading_smoother"] if label in SMOOTHERS else t["heading_filter"]
    return [set_name if seed is None else f"{set_name} seed {seed}", label,
            _cell(fig["horizontal"], t["horizontal"]), _cell(fig["roll"], t["roll"]),
            _cell(fig["pitch"], t["pitch"]), _cell(fig["heading"], head_lim),
            "—" if wall_s is None else f"{wall_s:.1f}"]


def _preprocess_summary(set_name: str, data, info: dict) -> list[str]:
    lines = [f"pre-processing of {set_name}:"]
    if not info:
        return lines + ["  (all steps off)"]
    st = info.get("static")
    if st:
        if st.get("applied"):
            lines.append(f"  static period {st['period_s'][0] - data.imu['t_s'].iloc[0]:.1f}.."
                         f"{st['period_s'][1] - data.imu['t_s'].iloc[0]:.1f} s after the IMU start, "
                         f"{st['n_samples']} samples")
            drawn = data.meta.get("imu_errors", {})
            bg = np.asarray(st["gyro_bias_radps"])
            ba = np.asarray(st["acc_bias_mps2"])
            lines.append(f"  gyro turn-on bias seeded [deg/s]: {np.round(np.rad2deg(bg), 4).tolist()}"
                         + (f"  simulated: {np.round(np.rad2deg(drawn['gyro_turn_on']), 4).tolist()}"
                            if "gyro_turn_on" in drawn else ""))
            lines.append(f"  accel bias seeded (along gravity only) [m/s²]: {np.round(ba, 4).tolist()}"
                         + (f"  simulated: {np.round(drawn['acc_turn_on'], 4).tolist()}"
                            if "acc_turn_on" in drawn else ""))
            lines.append(f"  white noise from the static data (1-s variance): gyro "
                         f"{np.round(st['gyro_white_deg_rthr'], 1).tolist()} deg/√h, accel "
                         f"{np.round(st['acc_white_mps_rthr'], 3).tolist()} m/s/√h")
        else:
            lines.append(f"  static: not applied ({st.get('reason')})")
    for key in ("timebase", "phone_gnss", "clock", "denoise", "magnetometer"):
        if key in info:
            flat = {k: v for k, v in info[key].items() if not isinstance(v, (list, dict)) or k in
                    ("levels", "reasons", "course_source")}
            lines.append(f"  {key}: {flat}")
    return lines


#: moving-mean windows of the fix-error floor [s]
FLOOR_WINDOWS_S = (60.0, 240.0)


def fix_error_floor(data, t_from_s: float, windows_s=FLOOR_WINDOWS_S) -> dict:
    """Horizontal RMS [m] of the fixes' error (fix − truth, local NED) after a centred moving mean over each window,
    at the fixes from ``t_from_s``: the slowly varying part of the fix error that an INS unable to bridge that long
    cannot remove (a loosely coupled smoother keeps it)."""
    g = data.gnss
    t = g[S.T].to_numpy(float)
    tr = interpolate_truth(data.truth, t)
    lat, lon = tr[S.LAT].to_numpy(float) * DEG, tr[S.LON].to_numpy(float) * DEG
    d = lla_to_ecef(g[S.LAT].to_numpy(float) * DEG, g[S.LON].to_numpy(float) * DEG, g[S.H].to_numpy(float)) \
        - lla_to_ecef(lat, lon, tr[S.H].to_numpy(float))
    e_ne = np.einsum("nji,nj->ni", R_ecef_ned(lat, lon), d)[:, :2]
    ok = np.isfinite(e_ne).all(axis=1)
    keep = ok & (t >= t_from_s)
    dt = float(np.median(np.diff(t)))
    out = {}
    for w_s in windows_s:
        k = np.ones(max(int(round(w_s / dt)), 1))
        num = np.column_stack([np.convolve(np.where(ok, e_ne[:, i], 0.0), k, mode="same") for i in range(2)])
        lp = num / np.convolve(ok.astype(float), k, mode="same")[:, None]
        out[w_s] = float(np.sqrt(np.mean(np.sum(lp[keep] ** 2, axis=1))))
    return out


def _with_seed(cfg, seed):
    """``cfg`` with ``dataset.options.seed`` = ``seed`` (None: unchanged)."""
    if seed is None:
        return cfg
    return dataclasses.replace(cfg, dataset=dataclasses.replace(cfg.dataset,
                                                                options={**cfg.dataset.options, "seed": seed}))


def bench_set(set_name: str, backends, seed: int | None = None) -> list[list]:
    rows = []
    try:
        base_cfg = _with_seed(get_config(set_name), seed)
    except ConfigError as e:
        print(f"{set_name}: no config ({e})")
        return rows
    t0 = time.perf_counter()
    try:
        raw = load_dataset(base_cfg.dataset)
    except (OSError, ValueError) as e:
        print(f"{set_name}: dataset not available ({type(e).__name__}: {e})")
        return rows
    label = set_name if seed is None else f"{set_name} seed {seed}"
    print(f"{label}: loaded in {time.perf_counter() - t0:.1f} s ({raw.duration_s:.0f} s of data, "
          f"IMU {raw.imu_rate_hz:.1f} Hz, {len(raw.gnss)} fixes)", flush=True)
    summary_done = False
    for be in backends:
        t1 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                res = run(_with_seed(get_config(set_name, be), seed), out_dir=None, progress=False, data=raw)
        except Exception as e:  # noqa: BLE001  (a failing backend is reported, the benchmark goes on)
            last = traceback.extract_tb(e.__traceback__)[-1]
            msg = str(e).strip().splitlines()
            print(f"  {be}: FAILED {type(e).__name__}: {msg[0] if msg else ''} {' '.join(msg[1:3])} "
                  f"(at {last.filename.split('/')[-1]}:{last.lineno})", flush=True)
            rows.append([set_name if seed is None else f"{set_name} seed {seed}", be, "failed", "", "", "", ""])
            continue
        wall = time.perf_counter() - t1
        if not summary_done:
            print("\n".join(_preprocess_summary(set_name, res.dataset, res.metrics.get("preprocess", {}))))
            if res.gnss_metrics is not None:
                rows.append(_row(set_name, "raw fixes", _figures(res.gnss_metrics), None, seed))
            if res.dataset.truth is not None:
                floor = fix_error_floor(res.dataset, res.solution.alignment_time_s + 60.0)
                print("  fix error after a moving mean (horizontal RMS from alignment + 60 s): "
                      + ", ".join(f"{w:.0f} s {v:.2f} m" for w, v in floor.items()))
            summary_done = True
        rows.append(_row(set_name, be, _figures(res.metrics), wall, seed))
        print(f"  {be}: done in {wall:.1f} s", flush=True)
        if be == "isam2" and res.solution.smoothed is not None:
            m_s = evaluate(res.solution.smoothed, res.dataset, res.config.evaluation)
            rows.append(_row(set_name, "isam2 (smoothed)", _figures(m_s), None, seed))
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sets", nargs="*", default=list(SETS))
    ap.add_argument("--backends", default=",".join(BACKENDS))
    ap.add_argument("--seeds", default="", help="comma-separated dataset seeds (default: the config's)")
    args = ap.parse_args()
    seeds = [int(x) for x in args.seeds.split(",") if x] or [None]
    rows = []
    for s in args.sets:
        for seed in seeds:
            rows += bench_set(s, [b for b in args.backends.split(",") if b], seed)
    print()
    print("Section 'converged' (alignment + 60 s to the end), RMS; targets of issue 6 in brackets")
    print(md_table(["set", "backend", "horizontal [m]", "roll [deg]", "pitch [deg]", "heading [deg]", "wall [s]"],
                   rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
