"""KITTI of the gtsam wheel with noisy positions (issue 13 targets): converged horizontal RMS per backend and seed.

``configs/kitti.toml`` (the ``kitti`` kind + the ``car`` profile, nothing tuned) with σ = 1.5 m white noise on
the 1 Hz positions (``options = { position_noise_m = 1.5, seed = N }``), scored against the noise-free positions
from alignment + 60 s. Targets: no re-initialisation; filters (ekf, isam2) ≤ 1.5 m; smoothers (ekf-rts, batch)
≤ 0.8 m. Prints one row per backend (the raw fixes first) and, as its last line, how many runs meet their target.

Run: ``python bench/bench_kitti.py [--seeds 1,2,3,4,5] [--backends gnss,ekf,ekf-rts,isam2,batch]``.
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from dataclasses import replace

from common import ROOT, md_table

#: horizontal RMS targets [m] per backend (the raw fixes have none)
TARGET_M = {"ekf": 1.5, "isam2": 1.5, "ekf-rts": 0.8, "batch": 0.8}
#: the noise on the positions [m]
NOISE_M = 1.5


def run_one(backend: str, seed: int) -> tuple[float, int]:
    """(converged horizontal RMS [m], re-initialisations) of ``backend`` on KITTI with noise seed ``seed``."""
    from fgnav.pipeline import get_config, run

    cfg = get_config(str(ROOT / "configs" / "kitti.toml"), backend)
    cfg = replace(cfg, dataset=replace(cfg.dataset, options={"position_noise_m": NOISE_M, "seed": seed}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = run(cfg, None, progress=False, figures=False)
    e = r.metrics["errors"]["converged"]
    return math.hypot(e["north_m"]["rms"], e["east_m"]["rms"]), int(r.metrics["run"].get("reinitialisations") or 0)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--backends", default="gnss,ekf,ekf-rts,isam2,batch")
    a = ap.parse_args(argv)
    seeds = [int(s) for s in a.seeds.split(",")]
    rows, met, total = [], 0, 0
    for b in a.backends.split(","):
        res = [run_one(b, s) for s in seeds]
        target = TARGET_M.get(b)
        if target is not None:
            ok = [h <= target and n == 0 for h, n in res]
            met, total = met + sum(ok), total + len(ok)
        rows.append([b, " / ".join(f"{h:.2f}" for h, _ in res), " / ".join(str(n) for _, n in res),
                     "-" if target is None else f"{target:.1f}"])
        print(f"{b}: {rows[-1][1]} m, re-initialisations {rows[-1][2]}", file=sys.stderr, flush=True)
    print(f"# KITTI (gtsam wheel), {NOISE_M} m position noise, seeds {a.seeds}: converged horizontal RMS")
    print(md_table(["backend", "horizontal RMS m", "re-initialisations", "target m"], rows))
    print(f"runs meeting their target (RMS and no re-initialisation): {met} of {total}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
