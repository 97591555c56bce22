"""Regenerate the benchmark sets and write them in KF-GINS text formats (one command).

    python bench/make_datasets.py                      # every set, their configured seeds, into runs/datasets
    python bench/make_datasets.py nagoya-motox --seed 7 --out /tmp/sets

Prints per set: rows, rates, duration, truth source and the wall time of loading + writing, and the time to
synthesize a 30-minute 200 Hz perfect IMU (the simulator's speed figure).
"""

from __future__ import annotations

import argparse
import json
import time
import warnings

from common import ROOT  # noqa: F401  (puts the repository on sys.path)

from generate_sets import generate

from fgnav.constants import DEG
from fgnav.sim import car_drive, perfect_imu

SETS = ["sim-noise-free", "nagoya-ln200", "nagoya-motox", "hguide-motox", "rtklib-car", "hguide-hill-outage"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", default=SETS)
    ap.add_argument("--seed", type=int, default=None, help="override options.seed (synthetic sets only)")
    ap.add_argument("--out", default="runs/datasets")
    args = ap.parse_args()
    print("| set | IMU rows | IMU Hz | GNSS rows | GNSS Hz | duration s | outages | seconds |")
    print("|---|---|---|---|---|---|---|---|")
    for name in args.names:
        t0 = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            paths = generate(name, args.seed if name != "hguide-hill-outage" else None, args.out)
        dt = time.perf_counter() - t0
        meta = json.loads(open(paths["meta"]).read())
        n_out = sum(1 for ln in open(paths["outages"]) if ln.strip())
        print(f"| {name} | {meta['imu_rows']} | {meta.get('imu_rate_hz', float('nan')):.2f} | {meta['gnss_rows']} | "
              f"{meta.get('gnss_rate_hz', float('nan')):.2f} | {meta['duration_s']:.1f} | {n_out} | {dt:.1f} |")
    traj = car_drive((51.08 * DEG, -114.13 * DEG, 1100.0), duration_s=1800.0)
    t0 = time.perf_counter()
    imu = perfect_imu(traj, 200.0)
    print(f"\nperfect IMU, 30-min car drive at 200 Hz: {len(imu)} rows in {time.perf_counter() - t0:.2f} s")
    print(f"files in {args.out}/<set>/ (imu.txt, gnss.txt, truth.nav, gnss.csv, truth.csv, outages.txt, meta.json)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
