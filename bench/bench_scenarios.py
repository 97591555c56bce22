"""The randomized scenario campaign of issue 13 ("any drive, out of the box").

    python bench/bench_scenarios.py [--quick] [--n N] [--seed-set K | --seed-base B]
                                    [--backends ekf,ekf-rts,isam2,batch] [--workers W] [--out runs/scenarios]

Draws N scenarios (default 300; ``--quick`` 50) from seed set K (seeds K*100000 + 1 ... + N; a new K draws a
fresh set; ``--seed-base B``: seeds B + 1 ... B + N) with :func:`fgnav.sim.scenarios.scenario` — city car with
and without a standstill start, highway, pedestrian with steps, phone in a car at a random mounting; consumer,
industrial and tactical IMUs; open sky or the Nagoya urban errors, outages, outliers, jumps, a time offset — and
runs each backend on each through the ``fgnav sweep`` engine (one task = one ``fgnav run``; ``<out>/spec.toml``
reruns them with ``fgnav sweep``; finished tasks are skipped on a rerun into the same folder). Every run's config
is :func:`fgnav.sim.scenarios.scenario_config`: only what a user would state. Prints the tables by platform and
grade and by GNSS condition and fault, the failure classes by criterion, likely cause and platform with example
seeds (``<out>/failures.csv`` lists every failing run, criterion and diagnostic column) and, as its last line,
``scenarios N, divergence-free P %, filter <= raw P %, smoother <= filter P %, inside 3 sigma P %``
(definitions: :mod:`fgnav.campaigns.scenarios`). Issue-13 targets: 99, 99, 95, 95 %.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import ROOT  # noqa: E402

from fgnav.campaigns.engine import EngineOptions  # noqa: E402
from fgnav.campaigns.scenarios import (failure_classes, failure_table, run_scenarios, scenario_seeds,  # noqa: E402
                                      summarize)

BACKENDS = "ekf,ekf-rts,isam2,batch"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="50 scenarios instead of 300")
    ap.add_argument("--n", type=int, default=None, help="number of scenarios (overrides --quick)")
    seeds = ap.add_mutually_exclusive_group()
    seeds.add_argument("--seed-set", type=int, default=0, help="seed set K: seeds K*100000 + 1 ... (default 0)")
    seeds.add_argument("--seed-base", type=int, default=None, help="seeds B + 1 ... B + N (a fresh set)")
    ap.add_argument("--backends", default=BACKENDS, help=f"comma-separated (default {BACKENDS})")
    ap.add_argument("--workers", type=int, default=None, help="worker processes (default: one per CPU)")
    ap.add_argument("--scheduler", default=None, help="a running dask scheduler tcp://HOST:PORT")
    ap.add_argument("--out", default=None, help="campaign folder (default runs/scenarios-<set>-<n>)")
    args = ap.parse_args(argv)
    n = args.n if args.n is not None else (50 if args.quick else 300)
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    if args.seed_base is not None:
        seed_list, label = [args.seed_base + i for i in range(1, n + 1)], f"base{args.seed_base}"
    else:
        seed_list, label = scenario_seeds(n, args.seed_set), str(args.seed_set)
    out = Path(args.out) if args.out else ROOT / "runs" / f"scenarios-{label}-{n}"
    t0 = time.perf_counter()
    run = run_scenarios(out, seed_list, backends,
                        EngineOptions(scheduler=args.scheduler, workers=args.workers, progress=False))
    s = summarize(run.sweep.rows)
    print(f"# scenario campaign: {n} scenarios x {', '.join(backends)}, seeds {seed_list[0]}..{seed_list[-1]}, "
          f"{run.sweep.n_run} runs now, {run.sweep.n_skipped} finished before, {time.perf_counter() - t0:.0f} s; "
          f"table {out / 'campaign.csv'}, spec {run.spec_path}")
    print(s.table_md)
    s.failures.to_csv(out / "failures.csv", index=False)
    classes = failure_classes(s.failures)
    if len(classes):
        print(f"\nfailure classes (largest first; every failing run, criterion and diagnostic column: "
              f"{out / 'failures.csv'}):")
        print(failure_table(classes))
    if s.n_failed:
        print(f"\n{s.n_failed} failed run(s); first errors:")
        for r in [r for r in run.sweep.rows if r.get("status") != "ok"][:5]:
            print(f"- {r.get('backend')} seed {r.get('set.dataset.options.seed')}: {r.get('error')}")
    print(s.last_line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
