"""Nothing lost: a run stopped by SIGTERM/SIGINT leaves valid files marked partial, never a temporary file, and a
re-run never silently overwrites earlier results.

The runs are real ``fgnav run`` processes on the HGuide stoplight drive (onavdata). Backends that poll
:func:`fgnav.runctl.stop_requested` are needed to stop midway; the test registers a slow test-only backend in the
child process (the catalogue's ``ekf`` entry, :func:`fgnav.backends.backend_entry`, pointed at it) that emits the
GNSS fixes one by one and polls the flag, so the mechanism itself (signal -> flag -> partial solution -> pipeline -> files) is what is tested.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from fgnav.cli import main
from fgnav.io.solution import read_solution_csv

pytest.importorskip("onavdata")

#: the HGuide stoplight drive has 131 GNSS rows; the test backend emits one per step
STEP_S = 0.02
#: the child writes the marker after this many emitted rows; the signal follows
ROWS_BEFORE_SIGNAL = 5
#: generous bound on one child run on 2 shared cores [s]
TIMEOUT_S = 60.0

BACKEND = '''
import dataclasses, os, sys, time
import numpy as np
import pandas as pd
import fgnav.backends as B
from fgnav import schema as S
from fgnav.runctl import stop_requested
from fgnav.types import Solution


def run(data, cfg, progress=True):
    """Emit the GNSS fixes one per step; stop at the next step once a stop is requested (unless
    FGNAV_TEST_POLL=0: a backend that never polls)."""
    g = data.gnss_available()
    poll = os.environ.get("FGNAV_TEST_POLL", "1") == "1"
    n = 0
    for k in range(len(g)):
        if poll and stop_requested():
            break
        n = k + 1
        if n == {rows}:
            open(os.environ["FGNAV_TEST_MARKER"], "w").close()
        time.sleep({step})
    sub = g.iloc[:n]
    traj = pd.DataFrame({{S.T: sub[S.T].to_numpy(float), S.LAT: sub[S.LAT].to_numpy(float),
                         S.LON: sub[S.LON].to_numpy(float), S.H: sub[S.H].to_numpy(float)}})
    t0 = float(traj[S.T].iloc[0]) if n else float("nan")
    return Solution("ekf", traj, alignment_time_s=t0, info={{"partial": n < len(g), "n_fixes_total": len(g)}})


B._BY_NAME["ekf"] = dataclasses.replace(B.backend_entry("ekf"), target="__main__:run")
from fgnav.cli import main
sys.exit(main(sys.argv[1:]))
'''.format(rows=ROWS_BEFORE_SIGNAL, step=STEP_S)

CONFIG = '''
backend = "{backend}"
[dataset]
name = "stoplight"
kind = "hguide"
options = {{ drive = "stoplight" }}
[evaluation]
figures = false
'''


@pytest.fixture()
def setup(tmp_path):
    script = tmp_path / "fgnav_slow.py"
    script.write_text(BACKEND)
    for backend in ("ekf", "gnss"):
        (tmp_path / f"{backend}.toml").write_text(CONFIG.format(backend=backend))
    return tmp_path


def _env(marker: Path, poll: bool) -> dict:
    env = dict(os.environ)
    env["FGNAV_TEST_MARKER"] = str(marker)
    env["FGNAV_TEST_POLL"] = "1" if poll else "0"
    env["PYTHONPATH"] = str(Path(__file__).resolve().parents[1]) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _start(folder: Path, backend: str, out: Path, *extra: str, poll: bool = True) -> tuple[subprocess.Popen, Path]:
    marker = folder / f"marker-{out.name}"
    marker.unlink(missing_ok=True)
    cmd = [sys.executable, str(folder / "fgnav_slow.py"), "run", str(folder / f"{backend}.toml"), "--out", str(out),
           "--quiet", *extra]
    proc = subprocess.Popen(cmd, env=_env(marker, poll), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return proc, marker


def _wait_for(marker: Path, proc: subprocess.Popen) -> None:
    t_end = time.monotonic() + TIMEOUT_S
    while not marker.exists():
        assert proc.poll() is None, f"child ended before the backend ran: {proc.communicate()}"
        assert time.monotonic() < t_end, "the backend never started"
        time.sleep(0.01)


def _finish(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=TIMEOUT_S)
    return proc.returncode, out, err


def _no_temporary_files(out: Path) -> None:
    left = [p for p in out.rglob("*") if p.name.startswith(".") or p.suffix == ".tmp"]
    assert not left, f"temporary files left behind: {left}"


def _check_finished_files(out: Path) -> dict:
    """The files of a finished (complete or partial) run are valid; returns metrics.json."""
    metrics = json.loads((out / "metrics.json").read_text())
    tomllib.loads((out / "config.toml").read_text())
    sol = read_solution_csv(out / "solution.csv")
    assert metrics["n_solution_epochs"] == len(sol)
    assert (out / "table.md").read_text().strip()
    _no_temporary_files(out)
    return metrics


def test_sigterm_midway_leaves_valid_partial_results(setup, capsys):
    out = setup / "run"
    proc, marker = _start(setup, "ekf", out)
    _wait_for(marker, proc)
    proc.send_signal(signal.SIGTERM)
    rc, stdout, stderr = _finish(proc)
    assert rc == 130, stderr
    assert "Traceback" not in stderr
    assert "fgnav: interrupted: partial results" in stderr
    metrics = _check_finished_files(out)
    assert metrics["partial"] is True
    n = metrics["n_solution_epochs"]
    assert ROWS_BEFORE_SIGNAL <= n < 131  # stopped after the signal, before the end of the drive
    assert (out / "table.md").read_text().startswith("**Partial results**")
    # a re-run (here in-process: the refusal comes before any work) does not overwrite the partial results either
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["run", str(setup / "gnss.toml"), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("fgnav: error: ") and err.strip().endswith("choose another --out or pass --overwrite")
    assert len(err.strip().splitlines()) == 1
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def _abort_with_two_signals(proc: subprocess.Popen, marker: Path, sig: int) -> tuple[int, str]:
    """Two signals to a backend that does not poll: the first only sets the flag, the second aborts."""
    _wait_for(marker, proc)
    proc.send_signal(sig)
    time.sleep(0.3)  # signals do not queue: let the first one be handled
    proc.send_signal(sig)
    rc, _, stderr = _finish(proc)
    return rc, stderr


def test_overwrite_removes_the_old_marker_first_and_a_second_signal_aborts(setup):
    out = setup / "run"
    proc, _ = _start(setup, "gnss", out)
    rc, _, stderr = _finish(proc)
    assert rc == 0, stderr
    assert _check_finished_files(out)["partial"] is False
    # --overwrite, then the run is aborted (SIGINT twice into a backend that never polls): the old metrics.json
    # must not vouch for whatever the new run left
    proc, marker = _start(setup, "ekf", out, "--overwrite", poll=False)
    rc, stderr = _abort_with_two_signals(proc, marker, signal.SIGINT)
    assert rc == 130 and "Traceback" not in stderr
    assert stderr.strip().splitlines()[-1] == "fgnav: interrupted"
    assert not (out / "metrics.json").exists()
    _no_temporary_files(out)


@pytest.mark.parametrize("delay_s", [0.3, 2.0])
def test_sigterm_at_any_moment_of_a_gnss_run(setup, delay_s):
    """Whenever the signal lands (start-up, loading, the non-polling gnss backend, evaluation, writing): either a
    complete run, or no results at all, and never a temporary or half file."""
    out = setup / "run"
    proc, _ = _start(setup, "gnss", out)
    time.sleep(delay_s)
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    rc, _, stderr = _finish(proc)
    assert "Traceback" not in stderr
    assert rc in (0, 130, -signal.SIGTERM), stderr
    if rc == 0:
        assert _check_finished_files(out)["partial"] is False
    else:
        assert not (out / "metrics.json").exists()
    if out.exists():
        _no_temporary_files(out)
