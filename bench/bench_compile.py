"""Cold compile of the numba kernels, per kernel group (issue 15: the first run after an install).

    python bench/bench_compile.py                    # every group, 3 cold runs each, medians
    python bench/bench_compile.py --runs 5 propagate

Each run is a fresh child process with an empty ``NUMBA_CACHE_DIR`` that imports the group's module and calls its
kernels once (CPU seconds of that call: type inference, lowering, LLVM, writing the cache), then a second child on
the same cache (loading from it). Groups: ``propagate`` (the EKF propagation kernel with its mechanization and
error-model callees, :func:`fgnav.backends.ekf.warmup.kernel_args`), ``traj32`` / ``traj64`` (the output conversion
for float32 / float64 covariance blocks), ``all`` (:func:`fgnav.backends.ekf.warmup.warm_up_kernels`, what
``fgnav warm-up`` compiles). Each child first compiles a trivial function, so numba's own start-up is not counted.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

from common import ROOT, md_table

#: the child: compile (or load) one group, print its CPU seconds
CHILD = r"""
import json, sys, time
import numba
numba.njit(lambda x: x + 1.0)(1.0)
group = sys.argv[1]
t0 = time.process_time()
if group == "propagate":
    from fgnav.backends.ekf.kernel import _propagate
    from fgnav.backends.ekf.warmup import kernel_args
    _propagate(*kernel_args())
elif group in ("traj32", "traj64"):
    from fgnav.backends.ekf.output import warm_up_traj
    warm_up_traj(group == "traj32", group == "traj64")
else:
    from fgnav.backends.ekf.warmup import warm_up_kernels
    warm_up_kernels()
print(json.dumps({"cpu_s": time.process_time() - t0}))
"""

GROUPS = ("propagate", "traj32", "traj64", "all")


def one(group: str, env: dict) -> tuple[float, float]:
    """(cold CPU s, cached CPU s) of ``group`` in two children sharing a new, empty cache folder."""
    with tempfile.TemporaryDirectory(prefix="fgnav-nbcache-") as folder:
        child_env = {**env, "NUMBA_CACHE_DIR": folder}
        out = [json.loads(subprocess.run([sys.executable, "-c", CHILD, group], env=child_env, check=True,
                                         capture_output=True, text=True).stdout)["cpu_s"] for _ in range(2)]
    return out[0], out[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("groups", nargs="*", default=list(GROUPS), help=f"of {list(GROUPS)}")
    ap.add_argument("--runs", type=int, default=3, help="cold runs per group (medians)")
    args = ap.parse_args()
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    rows = []
    for group in args.groups:
        runs = [one(group, env) for _ in range(args.runs)]
        cold = [c for c, _ in runs]
        rows.append([group, f"{statistics.median(cold):.2f}", " ".join(f"{c:.2f}" for c in cold),
                     f"{statistics.median(w for _, w in runs):.2f}"])
        print(f"{group}: {rows[-1][2]} s", file=sys.stderr)
    load = os.getloadavg()
    print(f"# cold numba compile per kernel group ({args.runs} run(s), medians; load average {load[0]:.1f} on "
          f"{os.cpu_count()} CPUs)\n")
    print(md_table(["group", "cold CPU s", "runs", "from the cache CPU s"], rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
