"""Where the resident memory of one ``fgnav run`` grows (issue 15): run the pipeline in this process with a sampler
thread that reads the resident set size every ``--every-ms`` milliseconds.

    python bench/profile_memory.py /tmp/fgnav-bench-e2e/drive-ekf.toml --backend ekf   # the bench_e2e drive
    python bench/profile_memory.py hguide-hill --jump-mb 2

Printed: per timing stage (:mod:`fgnav.timing`), the largest RSS seen while it ran and the fgnav frames of the main
thread at that moment; then every rise of more than ``--jump-mb`` between two samples with the innermost frames
(where the memory came from: an allocation, a library loaded, an import). RSS, not Python allocations: numba/LLVM,
Arrow and the C libraries are counted too (``tracemalloc`` sees only Python's and numpy's allocators). The sampler
costs a little CPU; the figures are off (``--figures`` draws them, in helper processes this does not follow).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import threading
import time
import traceback
from contextlib import contextmanager
from pathlib import Path

from common import ROOT  # noqa: F401 (puts the repository on sys.path)

PAGE_KB = os.sysconf("SC_PAGE_SIZE") // 1024


def rss_kb() -> int:
    """Resident set size of this process [kB] (Linux ``/proc/self/statm``)."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * PAGE_KB


class Sampler:
    """RSS samples of this process; per stage the largest with the main thread's stack, and the rises."""

    def __init__(self, every_s: float, jump_kb: int):
        self.every_s, self.jump_kb = every_s, jump_kb
        self.main = threading.get_ident()
        self.stages = ["start-up"]
        self.best: dict[str, tuple[int, list[str]]] = {}
        self.jumps: list[tuple[str, int, int, list[str]]] = []
        self._stop = threading.Event()

    def _stack(self, fgnav_only: bool, depth: int) -> list[str]:
        frame = sys._current_frames().get(self.main)
        if frame is None:
            return []
        frames = [f for f in traceback.extract_stack(frame) if not fgnav_only or "fgnav" in f.filename]
        return [f"{Path(f.filename).name}:{f.lineno} {f.name}" for f in frames[-depth:]]

    def run(self) -> None:
        last = rss_kb()
        while not self._stop.is_set():
            now, stage = rss_kb(), self.stages[-1]
            if now > last + self.jump_kb:
                self.jumps.append((stage, last, now, self._stack(False, 3)))
            if now > self.best.get(stage, (0, []))[0]:
                self.best[stage] = (now, self._stack(True, 5))
            last = now
            time.sleep(self.every_s)

    def stop(self) -> None:
        self._stop.set()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", help="config path or dataset name, as for fgnav run")
    ap.add_argument("--backend", default=None)
    ap.add_argument("--every-ms", type=float, default=2.0, help="sampling interval [ms]")
    ap.add_argument("--jump-mb", type=float, default=3.0, help="report rises larger than this between samples [MB]")
    ap.add_argument("--figures", action="store_true", help="draw the figures too")
    args = ap.parse_args()
    os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")   # as the CLI (fgnav.cli.ARROW_MEMORY_POOL)
    from fgnav import pipeline, timing  # noqa: PLC0415 (after the environment is set)

    sampler = Sampler(args.every_ms / 1000.0, int(args.jump_mb * 1024))
    inner = timing.stage

    @contextmanager
    def stage(name):
        sampler.stages.append(name)
        try:
            with inner(name):
                yield
        finally:
            sampler.stages.pop()

    timing.stage = stage
    threading.Thread(target=sampler.run, daemon=True).start()
    out = Path(tempfile.mkdtemp(prefix="fgnav-memprof-")) / "run"
    try:
        cfg = pipeline.get_config(args.config, args.backend)
        pipeline.run(cfg, out_dir=out, progress=False, figures=args.figures)
    finally:
        sampler.stop()
        shutil.rmtree(out.parent, ignore_errors=True)
    print("# largest RSS per stage (and where the main thread was)\n")
    for name, (kb, stack) in sampler.best.items():
        print(f"{name}: {kb / 1024:.0f} MB")
        for line in stack:
            print(f"    {line}")
    print(f"\n# rises of more than {args.jump_mb:g} MB between two samples\n")
    for name, a, b, stack in sampler.jumps:
        print(f"[{name}] {a / 1024:.0f} -> {b / 1024:.0f} MB  {' | '.join(stack)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
