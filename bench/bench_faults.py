"""The fault matrix on a longer simulated drive: prints one row per (fault, backend); asserts nothing.

Same drive recipe, IMU grade (hg4930, 100 Hz) and GNSS model (white, σ_h 0.5 m) as ``tests/test_faults.py``, with
more driving blocks (``--blocks``, default 30: about 30 min). Columns: outcome (``ok`` or the exception type),
warnings (count; ``g``: IMU gap, ``d``: divergence warning), rejected GNSS positions, re-initialisations, rows
marked ``valid = False``, max horizontal error over the VALID rows inside the fault window and from 30 s after it
to the end, the no-fault run's max, wall time.

Run: ``python bench/bench_faults.py [--blocks 30] [--seed 5] [--backends ekf,ekf-rts,isam2,batch] [--only NaN]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from common import md_table  # noqa: E402
from test_faults import T0_S, errors_h, gnss_pos_rejections, make_drive, reinit_count, run_backend  # noqa: E402

from fgnav.backends import NAVIGATION_BACKENDS  # noqa: E402
from fgnav.sim import faults as F  # noqa: E402


def cases(t_end_s: float) -> dict:
    t_mid = T0_S + 0.5 * (t_end_s - T0_S)
    return {
        "none": lambda d: (d, F.Fault("none", "-", T0_S, T0_S)),
        "outage 10 s": lambda d: F.gnss_outage(d, T0_S + 100.0, 10.0),
        "outage 60 s": lambda d: F.gnss_outage(d, T0_S + 100.0, 60.0),
        "outage 10 min": lambda d: F.gnss_outage(d, T0_S + 190.0, 600.0),
        "GNSS never returns": lambda d: F.gnss_outage(d, t_mid, None),
        "outliers 10 % 10-200 m": lambda d: F.gnss_outliers(d, 0.1, seed=7, t_from_s=T0_S + 60.0),
        "time offset 0.2 s": lambda d: F.gnss_time_offset(d, 0.2),
        "IMU dropout 3 samples": lambda d: F.imu_dropout(d, T0_S + 100.005, n_samples=3),
        "IMU dropout 2 s": lambda d: F.imu_dropout(d, T0_S + 100.005, duration_s=2.0),
        "IMU dropout 10 s": lambda d: F.imu_dropout(d, T0_S + 100.005, duration_s=10.0),
        "IMU spike burst 0.5 s": lambda d: F.imu_spike_burst(d, T0_S + 110.0, 0.5, seed=3),
        "IMU saturation 1 s": lambda d: F.imu_saturation(d, T0_S + 110.0, 1.0),
        "IMU NaN segment 0.2 s": lambda d: F.imu_corrupt_segment(d, T0_S + 110.0, 0.2),
        "GNSS zero intervals": lambda d: F.gnss_zero_intervals(d, [T0_S + 100.0, T0_S + 150.0]),
        "IMU zero intervals": lambda d: F.imu_zero_intervals(d, [T0_S + 100.0, T0_S + 150.0]),
        "information void 30 s": lambda d: F.information_void(d, T0_S + 120.0, 30.0),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=30)
    ap.add_argument("--seed", type=int, default=5)
    ap.add_argument("--backends", default=",".join(NAVIGATION_BACKENDS))
    ap.add_argument("--only", default="", help="run only the faults whose name contains this text (and 'none')")
    args = ap.parse_args()
    drive = make_drive(args.blocks, args.seed)
    t_end = drive.traj.t_end_s
    print(f"drive: {t_end - T0_S:.0f} s, {len(drive.data.imu)} IMU rows, {len(drive.data.gnss)} fixes, "
          f"seed {args.seed}")
    backends = args.backends.split(",")
    base_max = {}
    rows = []
    for name, make in cases(t_end).items():
        if args.only and name != "none" and args.only.lower() not in name.lower():
            continue
        data, fault = make(drive.data)
        for b in backends:
            tic = time.perf_counter()
            run = run_backend(b, data, drive.cfg)
            wall = time.perf_counter() - tic
            flags = "".join(f for f, p in (("g", r"gap"), ("d", r"diverg")) if run.warned(p))
            if run.exc is not None:
                rows.append([name, b, type(run.exc).__name__, len(run.warnings), "-", "-", "-", "-", "-",
                             f"{base_max.get(b, float('nan')):.2f}", f"{wall:.1f}"])
                continue
            t, eh, _, _ = errors_h(drive.traj, run.sol.traj)
            traj = run.sol.traj
            valid = traj["valid"].to_numpy(bool) if "valid" in traj else np.ones(t.size, bool)
            n_invalid = int((~valid).sum())
            keep = (t >= run.sol.alignment_time_s + 30.0) & valid
            t, eh = t[keep], eh[keep]
            nan_rows = int(np.sum(~np.isfinite(eh)))
            inside = (t >= fault.t_start_s) & (t <= fault.t_end_s)
            after = t >= fault.t_end_s + 30.0
            if name == "none":
                base_max[b] = float(np.nanmax(eh))
            rows.append([name, b, "ok" if nan_rows == 0 else f"{nan_rows} NaN rows", f"{len(run.warnings)}{flags}",
                         gnss_pos_rejections(run.sol), reinit_count(run.sol), n_invalid,
                         f"{np.nanmax(eh[inside]):.2f}" if inside.any() else "-",
                         f"{np.nanmax(eh[after]):.2f}" if after.any() else "-",
                         f"{base_max.get(b, float('nan')):.2f}", f"{wall:.1f}"])
        print(f"  {name}: done", file=sys.stderr)
    print(md_table(["fault", "backend", "outcome", "warnings", "rejected pos", "reinit", "invalid rows",
                    "max err in [m]",
                    "max err after +30 s [m]", "no-fault max [m]", "wall [s]"], rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
