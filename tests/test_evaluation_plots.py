"""Figures: smoke tests with the Agg canvas (files exist, are PNG, are not empty; no temporary files left)."""

from __future__ import annotations

import logging
import os
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends.gnss import run as run_gnss
from fgnav.config import EvaluationConfig, SectionConfig
from fgnav.evaluation import evaluate, make_figures
from test_evaluation_fixtures import T0_S, circle_truth, make_dataset, make_solution, offset_positions

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
MIN_PNG_BYTES = 5000  # a 150 dpi figure with axes and lines is far larger
WAIT_S = 30.0  # generous bound for a helper to start or to end on a loaded machine


@pytest.fixture(scope="module")
def run_data():
    rng = np.random.default_rng(3)
    truth = circle_truth(rate_hz=10.0, duration_s=200.0)
    data = make_dataset(truth, lever_arm_b_m=np.array([0.3, 0.0, -1.0]), outages=[(T0_S + 60.0, T0_S + 90.0)],
                        sections={"loop": (T0_S + 100.0, T0_S + 150.0)})
    traj = offset_positions(truth, rng.normal(0.0, 0.2, size=(len(truth), 3)))
    traj["heading_deg"] = np.mod(truth["heading_deg"] + rng.normal(0.0, 0.5, len(truth)), 360.0)
    for c, s in zip([*S.POS_SIGMA, *S.VEL_SIGMA, *S.ATT_SIGMA], [0.2, 0.2, 0.3, 0.05, 0.05, 0.05, 0.1, 0.1, 0.5]):
        traj[c] = s
    ekf = make_solution(traj, alignment_time_s=T0_S + 5.0)
    return data, ekf, run_gnss(data, None)


def _check_pngs(paths, out_dir):
    assert paths, "no figure written"
    for p in paths:
        assert p.is_file() and p.parent == out_dir
        blob = p.read_bytes()
        assert blob[:8] == PNG_MAGIC
        assert len(blob) > MIN_PNG_BYTES
    assert not [p for p in out_dir.iterdir() if p.name.endswith(".tmp")]


def test_figures_of_two_solutions_are_written(tmp_path, run_data):
    data, ekf, gnss = run_data
    cfg = EvaluationConfig(sections=[SectionConfig("early", 10.0, 40.0)])
    m = evaluate(ekf, data, cfg)
    out = tmp_path / "figures"
    paths = make_figures({"ekf": ekf, "gnss": gnss}, data, [m, evaluate(gnss, data, cfg)], out)
    names = {p.name for p in paths}
    assert names == {"trajectory.png", "position_errors.png", "velocity_errors.png", "attitude_errors.png",
                     "gnss_sigmas.png", "heading.png"}
    _check_pngs(paths, out)


def test_figures_without_reference_and_without_attitude(tmp_path, run_data):
    data, _, gnss = run_data
    bare = make_dataset(data.truth)
    bare.truth = None
    paths = make_figures(gnss, bare, None, tmp_path)
    # no reference: no difference figures; the gnss solution has no heading: no heading figure
    assert {p.name for p in paths} == {"trajectory.png", "gnss_sigmas.png"}
    _check_pngs(paths, tmp_path)


def test_make_figures_leaves_no_open_pyplot_figures(tmp_path, run_data):
    # figures are Figure objects on an Agg canvas: nothing accumulates in pyplot's global figure list
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data, ekf, _ = run_data
    before = list(plt.get_fignums())
    make_figures(ekf, data, None, tmp_path)
    assert plt.get_fignums() == before


def _helpers_expected() -> bool:
    return hasattr(os, "fork") and (os.cpu_count() or 1) >= 2


def test_figure_helpers_draw_the_serial_pngs_byte_for_byte(tmp_path, run_data, monkeypatch):
    # the forked helpers (fgnav.evaluation.drawing) write the same files as drawing every figure in this process;
    # on Linux the figures are shared between MAX_HELPERS processes, none of them this one
    from fgnav.evaluation import drawing, plots

    data, ekf, _ = run_data
    log_path, real_save = tmp_path / "drawn-by.txt", plots.save_figure

    def logging_save(fig, path):
        with open(log_path, "a") as f:
            f.write(f"{os.getpid()} {Path(path).name}\n")
        return real_save(fig, path)

    monkeypatch.setattr(plots, "save_figure", logging_save)
    forked = drawing.start_figures(ekf, data, None, tmp_path / "forked")
    assert len(forked.children) == (1 if _helpers_expected() else 0)
    a = forked.wait()
    drawn_by = dict(reversed(line.split()) for line in log_path.read_text().splitlines())
    monkeypatch.setattr(plots, "save_figure", real_save)
    b = plots.make_figures(ekf, data, None, tmp_path / "serial")
    assert [p.name for p in a] == [p.name for p in b] == sorted(drawn_by, key=drawing.FIGURE_NAMES.index)
    assert all(p.read_bytes() == q.read_bytes() for p, q in zip(a, b))
    if _helpers_expected() and sys.platform.startswith("linux"):
        assert str(os.getpid()) not in drawn_by.values()
        assert len(set(drawn_by.values())) == min(drawing.MAX_HELPERS, os.cpu_count())


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (Linux /proc)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def test_cancelled_figure_helpers_are_reaped_and_the_others_end_with_them(tmp_path, run_data, monkeypatch):
    from fgnav.evaluation import drawing

    data, ekf, _ = run_data
    pid_file, real_tie = tmp_path / "other-helpers.txt", drawing._die_with_parent

    def recording_tie():
        with open(pid_file, "a") as f:
            f.write(f"{os.getpid()}\n")
        return real_tie()

    monkeypatch.setattr(drawing, "_die_with_parent", recording_tie)
    d = drawing.start_figures(ekf, data, None, tmp_path / "figures")
    pids = [pid for pid, _, _ in d.children]
    linux = _helpers_expected() and sys.platform.startswith("linux")
    n_others = min(drawing.MAX_HELPERS, os.cpu_count()) - 1 if linux else 0
    deadline = time.monotonic() + WAIT_S

    def recorded() -> list[int]:
        # the helper opens the file before it writes its pid: wait for whole lines, not for the file
        text = pid_file.read_text() if pid_file.exists() else ""
        return [int(x) for x in text.splitlines() if x.strip()] if text.endswith("\n") else []

    while linux and len(recorded()) < n_others and time.monotonic() < deadline:
        time.sleep(0.01)
    others = recorded() if linux else []
    d.cancel()
    for pid in pids:  # reaped: no such child any more
        with pytest.raises(ChildProcessError):
            os.waitpid(pid, os.WNOHANG)
    assert d.children == []
    assert len(others) == n_others
    while any(_running(p) for p in others) and time.monotonic() < deadline + WAIT_S:
        time.sleep(0.01)
    assert not any(_running(p) for p in others)


def test_make_figures_writes_exactly_the_names_the_helpers_split(tmp_path, run_data):
    # drawing.FIGURE_NAMES (what the helpers split and wait() orders by) is what make_figures draws, in order
    from fgnav.evaluation import drawing, plots

    data, ekf, _ = run_data
    written = plots.make_figures(ekf, data, None, tmp_path / "all")
    assert tuple(p.name for p in written) == drawing.FIGURE_NAMES
    some = drawing.FIGURE_NAMES[1::2]
    assert tuple(p.name for p in plots.make_figures(ekf, data, None, tmp_path / "some", only=some)) == some
    assert sorted(p.name for p in (tmp_path / "some").iterdir()) == sorted(some)


@pytest.mark.parametrize("failing", ["first", "other"])
def test_a_failed_helper_leaves_a_whole_folder(tmp_path, run_data, monkeypatch, caplog, failing):
    # a helper that dies after writing part of its figures: its share is drawn again (by the first helper for
    # another one, by the caller for the first); every figure is then whole (as drawn serially) and no temporary
    # file is left in the folder
    from fgnav.evaluation import drawing, plots

    if not _helpers_expected() or (failing == "other" and not sys.platform.startswith("linux")):
        pytest.skip("no such helper process on this platform")
    data, ekf, _ = run_data
    parent, real_draw = os.getpid(), drawing._draw

    def fails_here() -> bool:
        first = os.getppid() == parent
        return os.getpid() != parent and (first if failing == "first" else not first)

    def dying_draw(args, only):
        if fails_here() and only is not None:
            real_draw(args, only[:1])
            raise RuntimeError("helper failure")
        return real_draw(args, only)

    monkeypatch.setattr(drawing, "_draw", dying_draw)
    d = drawing.start_figures(ekf, data, None, tmp_path / "forked")
    assert len(d.children) == 1
    with caplog.at_level(logging.WARNING, logger="fgnav.evaluation.drawing"):
        got = d.wait()
    warned = [r for r in caplog.records if "helper process failed" in r.message]
    assert len(warned) == (1 if failing == "first" else 0)
    serial = plots.make_figures(ekf, data, None, tmp_path / "serial")
    assert [p.name for p in got] == [p.name for p in serial]
    assert sorted(p.name for p in (tmp_path / "forked").iterdir()) == sorted(p.name for p in serial)
    assert all(p.read_bytes() == q.read_bytes() for p, q in zip(got, serial))


def test_figures_from_the_evaluation_frame_equal_the_recomputed_ones(tmp_path, run_data, monkeypatch):
    # the pipeline hands evaluate_with_errors' frame to the figures: same PNGs as computing it again, and the
    # difference frames are then not computed in make_figures at all
    from fgnav.evaluation import plots
    from fgnav.evaluation.metrics import evaluate_with_errors

    data, ekf, _ = run_data
    metrics, err = evaluate_with_errors(ekf, data, EvaluationConfig())
    computed = plots.make_figures(ekf, data, metrics, tmp_path / "computed")

    def no_recompute(*args, **kwargs):
        raise AssertionError("difference frame computed again")

    monkeypatch.setattr(plots, "solution_errors", no_recompute)
    given = plots.make_figures(ekf, data, metrics, tmp_path / "given", errors=[err])
    assert [p.name for p in given] == [p.name for p in computed]
    assert all(p.read_bytes() == q.read_bytes() for p, q in zip(given, computed))
