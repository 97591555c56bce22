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


def _written(columns, **kw) -> list[str]:
    buf = io.StringIO()
    write_text_table(buf, columns, ",", **kw)
    return buf.getvalue().splitlines()


def test_text_table_is_the_shortest_round_trip_form_and_exact_at_the_edges():
    """The kernel's digits: every value reads back to the same bits (the sign of -0.0 too), in as few significant
    digits as Python's repr; values past the kernel's powers of ten (tiny, huge, infinite) are written too."""
    rng = np.random.default_rng(7)
    n = 20000
    x = np.concatenate([
        rng.normal(size=n) * 10.0 ** rng.integers(-6, 16, n),                 # every decade the kernel writes
        1.4e9 + np.arange(n) * 0.005, rng.uniform(-180.0, 180.0, n), np.round(rng.normal(size=n), 4),
        2.0 ** rng.integers(-19, 53, n) * rng.choice([-1.0, 1.0], n),          # powers of two: the narrow side
        (rng.integers(0, 2**52, n, dtype=np.int64) | np.int64(0x3FF0000000000000)).view(float),
        [0.1, 0.3, -0.0, 0.0, 1e-6, 9.999999999999999e-7, 1e16, 9999999999999998.0, 99999999999999984.0,
         1e17, 1e-7, -5e-324, 1e300, -1.7976931348623157e308, np.inf, -np.inf, 0.9999999999999999, 123456.0]])
    lines = _written([x], nan_empty=False)
    back = np.array([float(s) for s in lines])
    assert np.array_equal(back.view(np.int64), x.view(np.int64))
    ordinary = (np.abs(x) >= 1e-4) & (np.abs(x) < 1e16)

    def digits(s):
        return len(s.lower().split("e")[0].lstrip("-").replace(".", "").lstrip("0").rstrip("0")) or 1

    ours = np.array([digits(s) for s in lines])
    python = np.array([digits(repr(float(v))) for v in x])
    assert np.array_equal(ours[ordinary], python[ordinary])
    assert lines[-18:-14] == ["0.1", "0.3", "-0", "0"] and lines[-1] == "123456"


def test_text_table_writes_tiny_values_among_ordinary_ones_in_every_chunk(monkeypatch):
    """A chunk holding tiny values (0 < |x| < 1e-6, written with an exponent) keeps its order, NaN as empty
    fields, integers and bools as integers; with chunks smaller than the table, the same text."""
    rng = np.random.default_rng(8)
    n = 1000
    a = rng.normal(size=n)
    a[::7] *= 1e-9
    b = np.where(rng.random(n) < 0.1, np.nan, rng.normal(size=n) * 1e5)
    from fgnav.io import textout

    cols = [a, b, np.arange(n) - 500, a > 0]
    whole = _written(cols)
    monkeypatch.setattr(textout, "CHUNK_ROWS", 64)
    assert _written(cols) == whole
    back = pd.read_csv(io.StringIO("\n".join(["a,b,i,v", *whole])))
    assert np.array_equal(back["a"].to_numpy(), a)
    assert np.array_equal(back["b"].to_numpy(), b, equal_nan=True)
    assert back["i"].tolist() == list(range(-500, 500)) and back["v"].tolist() == [int(v) for v in a > 0]


def _printf(v: float, decimals: int) -> str:
    """'%.{d}f' with the trailing zeros and a bare point dropped, '-0' as '0', NaN as 'nan'."""
    if v != v:
        return "nan"
    s = f"{v:.{decimals}f}"
    s = (s.rstrip("0").rstrip(".") if "." in s else s)
    return "0" if s in ("-0", "") else s


@pytest.mark.parametrize("decimals", [0, 3, 6, 9, 12])
def test_fixed_table_is_printf_rounded_with_the_trailing_zeros_dropped(decimals):
    """write_fixed_table as '%.{d}f' (rounded on the exact fraction; the carry as 0.99999999951 -> 1, the sign of a
    value rounding to zero dropped), the trailing zeros and a bare point left out."""
    from fgnav.io.textout import write_fixed_table

    rng = np.random.default_rng(decimals)
    n = 20000
    x = np.concatenate([rng.normal(size=n) * 10.0 ** rng.integers(-3, 6, n), 1.4e9 + rng.random(n) * 1e4,
                        -rng.random(n), [0.99999999951, -0.99999999951, 0.99999999949, -1e-13, -0.0, 5e-324]])
    buf = io.StringIO()
    write_fixed_table(buf, [x], [decimals])
    lines = buf.getvalue().splitlines()

    scaled = np.abs(x) * 10.0 ** decimals
    tie = np.abs(scaled - np.floor(scaled) - 0.5) < 1e-6 * np.maximum(1.0, scaled * 1e-10)   # printf's own tie rule
    expected = [_printf(v, decimals) for v in x]
    assert [s for s, t in zip(lines, tie) if not t] == [s for s, t in zip(expected, tie) if not t]
    back = np.array([float(s) for s in lines])
    assert np.all(np.abs(back - x) <= 0.5 * 10.0 ** -decimals + 4 * np.spacing(np.abs(x)))


def test_fixed_table_of_several_columns_with_nan_is_printf_text_in_every_chunk(monkeypatch):
    """Several columns (NaN among them) are printf's text except at a last-decimal tie (the test above), and
    chunks smaller than the table give the same text."""
    from fgnav.io import textout

    rng = np.random.default_rng(11)
    n = 3000
    cols = [1.4e9 + rng.random(n) * 1e4, rng.normal(size=n) * 50.0, -rng.random(n), np.where(rng.random(n) < 0.1,
            np.nan, rng.normal(size=n))]
    dec = [9, 12, 6, 3]
    written = io.StringIO()
    textout.write_fixed_table(written, cols, dec)
    a = written.getvalue().splitlines()
    b = [" ".join(_printf(v, d) for v, d in zip(row, dec)) for row in zip(*cols)]
    assert len(a) == len(b) == n
    scaled = [np.abs(c) * 10.0**d for c, d in zip(cols, dec)]
    tie = np.any([np.abs(s - np.floor(s) - 0.5) < 1e-6 * np.maximum(1.0, s * 1e-10) for s in scaled], axis=0)
    assert [x for x, t in zip(a, tie) if not t] == [y for y, t in zip(b, tie) if not t]
    monkeypatch.setattr(textout, "CHUNK_ROWS", 100)
    chunked = io.StringIO()
    textout.write_fixed_table(chunked, cols, dec)
    assert chunked.getvalue() == written.getvalue()


def test_writing_text_tables_loads_no_numba():
    """The writers need no compiled kernels (nothing compiles on a first run for them)."""
    code = ("import io, sys, numpy as np\nfrom fgnav.io.textout import write_fixed_table, write_text_table\n"
            "x = np.arange(100000) * 0.1\nwrite_text_table(io.StringIO(), [x, x > 1])\n"
            "write_fixed_table(io.StringIO(), [x], [9])\nassert 'numba' not in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_fixed_table_special_and_huge_values():
    from fgnav.io.textout import write_fixed_table

    buf = io.StringIO()
    x = np.array([np.nan, np.inf, -np.inf, 1e20, -1.5e300, 2.0**53, 0.99999999951, -12.25])
    write_fixed_table(buf, [x, np.arange(8)], [9, 0])
    rows = [ln.split() for ln in buf.getvalue().splitlines()]
    assert [r[1] for r in rows] == [str(k) for k in range(8)]
    assert [r[0] for r in rows][:3] == ["nan", "inf", "-inf"] and rows[6][0] == "1" and rows[7][0] == "-12.25"
    back = np.array([float(r[0]) for r in rows[3:6]])
    np.testing.assert_allclose(back, x[3:6], rtol=1e-15)
    with pytest.raises(ValueError, match="decimals"):
        write_fixed_table(buf, [x], [18])
