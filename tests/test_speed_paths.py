"""The fast paths of issue 15 give the same results as the plain ones: stage timers, the text-table writer, the
Parquet solution, chunked error computation, the lazy start-up imports."""

from __future__ import annotations

import io
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav import timing
from fgnav.evaluation import errors as E
from fgnav.io.solution import read_solution_csv, write_solution
from fgnav.io.textout import write_text_table


def test_stages_are_exclusive_and_add_up():
    timing.reset()
    with timing.stage("outer"):
        time.sleep(0.02)
        with timing.stage("inner"):
            time.sleep(0.05)
    st = timing.snapshot()
    assert st["inner"] >= 0.05
    assert 0.02 <= st["outer"] < 0.05  # the inner stage's time is not counted again
    assert set(timing.peak_snapshot()) == {"outer", "inner"}
    timing.reset()
    assert timing.snapshot() == {}


def test_peak_memory_is_the_one_at_a_stages_first_exit(monkeypatch):
    """A stage entered again late in the run (``read`` of a reference after the estimate) keeps the peak of its
    first exit, not the run's final peak."""
    peaks = iter([100.0, 200.0, 350.0])
    monkeypatch.setattr(timing, "peak_rss_mb", lambda: next(peaks))
    timing.reset()
    with timing.stage("read"):
        pass
    with timing.stage("estimate"):
        pass
    with timing.stage("read"):
        pass
    assert timing.peak_snapshot() == {"read": 100.0, "estimate": 200.0}
    timing.reset()
    assert timing.peak_snapshot() == {}


def test_stage_cpu_seconds_are_exclusive():
    # the inner stage burns CPU, the outer one only sleeps: the inner CPU is not counted again in the outer one;
    # a stage timed only by add() has wall seconds and no CPU seconds
    busy_s, sleep_s = 0.05, 0.05
    timing.reset()
    with timing.stage("outer"):
        time.sleep(sleep_s)
        with timing.stage("inner"):
            c0 = time.process_time()
            while time.process_time() - c0 < busy_s:
                pass
    timing.add("elsewhere", 0.01)
    cpu, wall = timing.cpu_snapshot(), timing.snapshot()
    assert set(cpu) == {"outer", "inner"} and wall["elsewhere"] == 0.01
    assert cpu["inner"] >= busy_s
    assert wall["outer"] >= sleep_s and cpu["outer"] < busy_s  # slept: wall time, next to no CPU
    timing.reset()
    assert timing.cpu_snapshot() == {}


def test_text_table_round_trips_every_bit():
    rng = np.random.default_rng(3)
    x = np.r_[rng.normal(size=500) * 1e9, 1e-7, 0.1, 3.0, -0.0, 1.4e9 + 0.123456, 1e300, 5e-324]
    buf = io.StringIO()
    write_text_table(buf, [x, np.where(x > 0, np.nan, x), x > 0], ",", ["a", "b", "v"])
    back = pd.read_csv(io.StringIO(buf.getvalue()))
    assert list(back.columns) == ["a", "b", "v"]
    assert np.array_equal(back["a"].to_numpy(), x)
    assert np.array_equal(back["b"].to_numpy(), np.where(x > 0, np.nan, x), equal_nan=True)
    assert set(back["v"].unique()) <= {0, 1}


def test_text_table_whitespace_keeps_nan_as_a_field():
    buf = io.StringIO()
    write_text_table(buf, [np.array([1.0, np.nan]), np.array([2.0, 3.0])], " ", nan_empty=False)
    rows = [ln.split() for ln in buf.getvalue().splitlines()]
    assert [len(r) for r in rows] == [2, 2] and rows[1][0].lower() == "nan"


def _traj(n: int = 300) -> pd.DataFrame:
    rng = np.random.default_rng(1)
    t = 1.3e9 + np.arange(n) * 0.005
    df = pd.DataFrame({S.T: t, S.LAT: 45 + 1e-6 * np.arange(n), S.LON: -93 + 1e-6 * np.arange(n),
                       S.H: 230 + rng.normal(size=n)})
    for c in [*S.VEL, *S.ATT]:
        df[c] = rng.normal(size=n)
    for c in [*S.POS_SIGMA, *S.VEL_SIGMA, *S.ATT_SIGMA]:
        df[c] = rng.uniform(0.1, 1.0, size=n)
    df[S.VALID] = np.arange(n) % 7 != 0
    return df


def test_parquet_solution_reads_back_as_the_csv(tmp_path):
    traj = _traj()
    p = write_solution(traj, tmp_path, fmt="parquet")
    c = write_solution(traj, tmp_path, fmt="csv")
    assert p.name == "solution.parquet" and c.name == "solution.csv"
    a, b = read_solution_csv(p), read_solution_csv(c)
    pd.testing.assert_frame_equal(a, b)


def test_chunked_errors_equal_the_whole(monkeypatch):
    traj = _traj(1000)
    truth = traj.iloc[::20][[S.T, S.LAT, S.LON, S.H, *S.VEL, *S.ATT]].reset_index(drop=True)
    truth[S.ATT[2]] = np.mod(truth[S.ATT[2]], 360.0)
    kw = {"truth_lever_arm_b_m": [0.3, -0.1, 0.2]}
    whole = E.compute_errors(traj, truth, **kw)
    monkeypatch.setattr(E, "ERROR_CHUNK", 97)
    chunked = E.compute_errors(traj, truth, **kw)
    pd.testing.assert_frame_equal(whole, chunked, check_exact=True)
    assert chunked.attrs == whole.attrs and len(whole) > 900


@pytest.mark.parametrize("module", ["fgnav.cli"])
def test_start_up_imports_no_heavy_library(module):
    code = (f"import sys, {module}; heavy = [m for m in ('numpy', 'pandas', 'scipy', 'numba', 'gtsam', 'dask', "
            f"'matplotlib', 'pyarrow') if m in sys.modules]; print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""


def _imu_rate_run(truth_nan_attitude: bool = False):
    """A 50 Hz solution (jittered epochs, beyond the 10 Hz reference at both ends) on a dataset with outages."""
    from test_evaluation_fixtures import T0_S, circle_truth, make_dataset, make_solution, offset_positions

    rng = np.random.default_rng(5)
    sol = circle_truth(rate_hz=50.0, duration_s=120.0)
    sol[S.T] = sol[S.T] + rng.uniform(-2e-3, 2e-3, len(sol))
    sol = offset_positions(sol, rng.normal(0.0, 0.3, size=(len(sol), 3)))
    for c, s in zip([*S.POS_SIGMA, *S.VEL_SIGMA, *S.ATT_SIGMA], [0.2, 0.2, 0.3, 0.05, 0.05, 0.05, 0.1, 0.1, 0.5]):
        sol[c] = s
    truth = circle_truth(rate_hz=10.0, duration_s=120.0)
    truth = truth[(truth[S.T] > T0_S + 2.05) & (truth[S.T] < T0_S + 117.95)].reset_index(drop=True)
    if truth_nan_attitude:
        truth.loc[300:310, S.ATT] = np.nan
    data = make_dataset(truth, outages=[(T0_S + 30.0, T0_S + 45.5), (T0_S + 80.2, T0_S + 90.0)],
                        truth_lever_arm_b_m=np.array([0.4, -0.2, 0.9]))
    return make_solution(sol, alignment_time_s=T0_S + 5.0), data


@pytest.mark.parametrize("truth_nan_attitude", [False, True])
def test_evaluation_of_only_the_needed_rows_equals_evaluating_all(monkeypatch, truth_nan_attitude):
    # evaluate_with_errors evaluates the resampled epochs and those inside outages only: the metrics and the
    # resampled frame are exactly those of evaluating every epoch (the path taken where evaluation_rows is None)
    from fgnav.config import EvaluationConfig
    from fgnav.evaluation import metrics as M

    solution, data = _imu_rate_run(truth_nan_attitude)
    cfg = EvaluationConfig(rate_hz=2.0)
    evaluated = []
    real = M.solution_errors

    def counting(*args, **kwargs):
        out = real(*args, **kwargs)
        evaluated.append(len(out))
        return out

    monkeypatch.setattr(M, "solution_errors", counting)
    fast, err_fast = M.evaluate_with_errors(solution, data, cfg)
    monkeypatch.setattr(M, "evaluation_rows", lambda *a, **k: None)
    whole, err_whole = M.evaluate_with_errors(solution, data, cfg)
    assert fast == whole and fast["outages"]["n_evaluated"] == 2
    pd.testing.assert_frame_equal(err_fast, err_whole, check_exact=True)
    assert err_fast.attrs == err_whole.attrs
    if truth_nan_attitude:  # attitude gaps: every epoch evaluated on both paths
        assert evaluated[0] == evaluated[1]
    else:  # 2 Hz + the outages' 50 Hz epochs, not all 6000
        assert evaluated[0] < 0.3 * evaluated[1]
