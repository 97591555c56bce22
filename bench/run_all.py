"""Every benchmark in one command: runs each ``bench/bench_*.py`` and writes one Markdown summary.

    python bench/run_all.py [--quick] [--only NAME ...] [--timeout S] [--out bench/results/summary.md]

Each script runs as a subprocess (from the repository root, with a timeout); its printed figures (stdout) go into
``bench/results/summary.md`` (git-ignored) under the script's name with the command, exit status and wall time;
a script that fails or times out is reported with the end of its stderr and the others go on. The summary is also
printed. Scripts run one after another (the machine's cores are shared; timings must not compete).

Arguments per script
    A script may declare, at module level, ``RUN_ALL_ARGS = {"full": [...], "quick": [...]}`` (read with
    :func:`ast.literal_eval`, the script is not imported). Otherwise the table :data:`DEFAULT_ARGS` below applies;
    a script in neither runs without arguments (``--quick`` is passed when its source mentions ``--quick``).
"""

from __future__ import annotations

import argparse
import ast
import datetime as _dt
import os
import platform
import signal
import subprocess
import sys
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
RESULTS = BENCH / "results"

#: how to run the benchmark scripts that do not declare RUN_ALL_ARGS (full run, --quick run)
DEFAULT_ARGS: dict[str, dict[str, list[str]]] = {
    "bench_ekf.py": {"full": ["all"], "quick": ["exact"]},
    "bench_faults.py": {"full": [], "quick": ["--blocks", "3", "--backends", "ekf,isam2"]},
    "bench_graph.py": {"full": ["all"], "quick": ["speed", "--hours", "0.1"]},
    "bench_phone.py": {"full": [], "quick": ["hguide-motox", "--backends", "ekf"]},
    "bench_preprocess.py": {"full": [], "quick": []},
    "bench_throughput.py": {"full": [], "quick": ["--quick"]},
}
#: per-script timeout [s] (full run, --quick run)
TIMEOUT_S = {"full": 3600.0, "quick": 600.0}
#: lines of stderr kept for a failed script
STDERR_TAIL = 15


def discover(only: list[str] | None = None) -> list[Path]:
    """The benchmark scripts ``bench/bench_*.py`` (optionally only the named ones), sorted by name."""
    scripts = sorted(BENCH.glob("bench_*.py"))
    if only:
        want = {n if n.endswith(".py") else f"{n}.py" for n in only}
        want |= {f"bench_{n}" for n in list(want) if not n.startswith("bench_")}
        scripts = [p for p in scripts if p.name in want]
    return scripts


def script_args(path: Path, quick: bool) -> list[str]:
    """Arguments for ``path`` (its RUN_ALL_ARGS, else :data:`DEFAULT_ARGS`, else none / ``--quick``)."""
    mode = "quick" if quick else "full"
    src = path.read_text(encoding="utf-8")
    try:
        tree = ast.parse(src)
    except SyntaxError:
        tree = None
    for node in tree.body if tree is not None else []:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "RUN_ALL_ARGS"
                                                for t in node.targets):
            try:
                spec = ast.literal_eval(node.value)
                return [str(a) for a in spec.get(mode, spec.get("full", []))]
            except (ValueError, AttributeError):
                break
    if path.name in DEFAULT_ARGS:
        return list(DEFAULT_ARGS[path.name][mode])
    return ["--quick"] if quick and "--quick" in src else []


def run_script(path: Path, args: list[str], timeout_s: float) -> dict:
    """Run one script; returns its command, status, wall time, stdout and the end of its stderr."""
    cmd = [sys.executable, str(path.relative_to(ROOT)), *args]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env.setdefault("MPLBACKEND", "Agg")
    t0 = time.perf_counter()
    # own process group: a timeout stops the script and the worker processes it started
    p = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                         start_new_session=True)
    try:
        out, err = p.communicate(timeout=timeout_s)
        status = "ok" if p.returncode == 0 else f"failed (exit {p.returncode})"
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        out, err = p.communicate()
        status = f"timeout after {timeout_s:.0f} s"
    return {"script": path.name, "command": " ".join(["python", *cmd[1:]]), "status": status,
            "wall_s": time.perf_counter() - t0, "stdout": out, "stderr_tail": err.strip().splitlines()[-STDERR_TAIL:]}


def _git_commit() -> str:
    try:
        p = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                           timeout=10)
        return p.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def summary_markdown(results: list[dict], quick: bool) -> str:
    """The Markdown summary of all benchmark runs."""
    now = _dt.datetime.now().strftime("%Y-%m-%d %H:%M")
    parts = [f"# fgnav benchmark summary{' (quick)' if quick else ''}",
             f"{now}, commit {_git_commit()}, {platform.machine()} with {os.cpu_count()} cores, Python "
             f"{platform.python_version()}. Command: `python bench/run_all.py{' --quick' if quick else ''}`.",
             "\n".join(["| script | command | status | wall time [s] |", "|---|---|---|---|"]
                       + [f"| {r['script']} | `{r['command']}` | {r['status']} | {r['wall_s']:.0f} |"
                          for r in results])]
    for r in results:
        parts.append(f"## {r['script']}\n\n`{r['command']}` — {r['status']}, {r['wall_s']:.0f} s")
        text = r["stdout"].strip()
        if text:
            # the scripts print Markdown (tables, headings): keep it, one heading level below the summary's
            parts.append("\n".join(("#" + line) if line.startswith("#") else line for line in text.splitlines()))
        else:
            parts.append("(no figures printed)")
        if r["status"] != "ok" and r["stderr_tail"]:
            parts.append("stderr (end):\n\n```\n" + "\n".join(r["stderr_tail"]) + "\n```")
    return "\n\n".join(parts) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short variants of every benchmark")
    ap.add_argument("--only", nargs="*", default=None, help="run only these scripts (e.g. throughput ekf)")
    ap.add_argument("--timeout", type=float, default=None, help="per-script timeout [s]")
    ap.add_argument("--out", default=str(RESULTS / "summary.md"))
    a = ap.parse_args(argv)
    mode = "quick" if a.quick else "full"
    timeout = a.timeout if a.timeout is not None else TIMEOUT_S[mode]
    scripts = discover(a.only)
    if not scripts:
        print("run_all: no benchmark scripts found", file=sys.stderr)
        return 1
    results = []
    for path in scripts:
        args = script_args(path, a.quick)
        print(f"run_all: {path.name} {' '.join(args)} ...", file=sys.stderr, flush=True)
        r = run_script(path, args, timeout)
        print(f"run_all: {path.name}: {r['status']} in {r['wall_s']:.0f} s", file=sys.stderr, flush=True)
        results.append(r)
    text = summary_markdown(results, a.quick)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(out.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    tmp.replace(out)
    print(text)
    print(f"run_all: summary written to {out}", file=sys.stderr)
    return 0 if all(r["status"] == "ok" for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
