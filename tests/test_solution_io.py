"""Solution CSV write/read, reference files for ``fgnav evaluate``, atomic writing and strict JSON."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.evaluation import evaluate_files
from fgnav.io.solution import read_reference_file, read_solution_csv, solution_from_csv, write_solution_csv
from fgnav.schema import InputError
from fgnav.types import Solution
from fgnav.util import atomic_open, atomic_write_text, dumps_json, json_clean, write_json
from test_evaluation_fixtures import T0_S, circle_truth, offset_positions


def _solution(n=500, seed=5, with_attitude=True):
    rng = np.random.default_rng(seed)
    traj = pd.DataFrame({
        S.T: T0_S + np.arange(n) * 0.005,
        S.LAT: 35.0 + rng.random(n) * 1e-3, S.LON: 137.0 + rng.random(n) * 1e-3, S.H: 50.0 + rng.random(n),
        "vel_north_mps": rng.normal(size=n), "vel_east_mps": rng.normal(size=n), "vel_up_mps": rng.normal(size=n),
    })
    if with_attitude:
        traj["roll_deg"], traj["pitch_deg"] = rng.normal(size=n), rng.normal(size=n)
        traj["heading_deg"] = rng.uniform(0.0, 360.0, n)
    for c in [*S.POS_SIGMA, *S.VEL_SIGMA]:
        traj[c] = rng.uniform(0.1, 2.0, n)
    return Solution("ekf", traj)


def test_round_trip_is_bit_exact_and_keeps_the_column_order(tmp_path):
    sol = _solution()
    path = write_solution_csv(sol, tmp_path / "solution.csv")
    header = path.read_text().splitlines()[0].split(",")
    assert header == S.SOLUTION_COLUMNS
    back = read_solution_csv(path)
    for c in [S.T, S.LAT, S.LON, S.H, "vel_north_mps", "heading_deg", "sigma_up_m"]:
        np.testing.assert_array_equal(back[c].to_numpy(), sol.traj[c].to_numpy())
    assert back["sigma_roll_deg"].isna().all()  # unknown sigmas stay unknown
    assert [p.name for p in tmp_path.iterdir()] == ["solution.csv"]


def test_unknown_attitude_is_written_as_empty_fields(tmp_path):
    sol = _solution(n=3, with_attitude=False)
    path = write_solution_csv(sol, tmp_path / "s.csv")
    row = path.read_text().splitlines()[1].split(",")
    i = S.SOLUTION_COLUMNS.index("roll_deg")
    assert row[i:i + 3] == ["", "", ""]
    assert read_solution_csv(path)["heading_deg"].isna().all()


def test_heading_is_written_in_0_to_360(tmp_path):
    sol = _solution(n=4)
    sol.traj["heading_deg"] = [-90.0, 370.0, 180.0, -0.5]
    back = read_solution_csv(write_solution_csv(sol, tmp_path / "s.csv"))
    np.testing.assert_allclose(back["heading_deg"], [270.0, 10.0, 180.0, 359.5], atol=1e-12)


def _write(tmp_path, text, name="bad.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


@pytest.mark.parametrize("text, match", [
    ("t_s,lat_deg,lon_deg\n1,35,137\n", r"column 'h_m'.*missing"),
    ("t_s,lat_deg,lon_deg,h_m\n1,35,137,10\n2,35,abc,10\n", r"column 'lon_deg', row 1: non-numeric value 'abc'"),
    ("t_s,lat_deg,lon_deg,h_m\n1,35,137,10\n0.5,35,137,10\n", r"column 't_s', row 1: time goes backwards"),
    ("t_s,lat_deg,lon_deg,h_m\n1,35,137,10\n1,35,137,10\n", r"column 't_s', row 1: duplicate time"),
    ("t_s,lat_deg,lon_deg,h_m,sigma_north_m\n1,35,137,10,0.5\n2,35,137,10,-1\n",
     r"column 'sigma_north_m', row 1: standard deviation must be > 0"),
    ("t_s,lat_deg,lon_deg,h_m,sigma_up_m\n1,35,137,10,x\n", r"column 'sigma_up_m', row 0: non-numeric"),
    ("t_s,lat_deg,lon_deg,h_m\n", r"no data rows"),
    ("", r"empty file"),
])
def test_bad_solution_files_raise_input_error_naming_file_column_row(tmp_path, text, match):
    p = _write(tmp_path, text)
    with pytest.raises(InputError, match=match) as exc:
        read_solution_csv(p)
    assert str(p) in str(exc.value)


def test_missing_file_raises_input_error(tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        read_solution_csv(tmp_path / "nope.csv")


def test_reference_file_accepts_truth_and_solution_csvs(tmp_path):
    truth = circle_truth(duration_s=10.0)
    tp = tmp_path / "truth.csv"
    truth.to_csv(tp, index=False)
    ref = read_reference_file(tp)
    assert list(ref.columns) == [S.T, S.LAT, S.LON, S.H, *S.VEL, *S.ATT]
    np.testing.assert_array_equal(ref[S.LAT].to_numpy(), truth[S.LAT].to_numpy())
    # a solution without attitude as reference: attitude columns are dropped, not kept as all-NaN
    sp = write_solution_csv(_solution(n=10, with_attitude=False), tmp_path / "sol.csv")
    assert list(read_reference_file(sp).columns) == [S.T, S.LAT, S.LON, S.H, *S.VEL]
    with pytest.raises(InputError, match="needs all of"):
        read_reference_file(_write(tmp_path, "t_s,lat_deg,lon_deg,h_m,roll_deg\n1,35,137,1,0\n2,35,137,1,0\n"))


def test_evaluate_files_end_to_end(tmp_path):
    truth = circle_truth(duration_s=120.0)
    tp = tmp_path / "truth.csv"
    truth.to_csv(tp, index=False)
    sp = write_solution_csv(Solution("ekf", offset_positions(truth, [0.0, 2.0, 0.0])), tmp_path / "solution.csv")
    m = evaluate_files(sp, tp, out_dir=tmp_path / "eval")
    assert m["errors"]["all"]["east_m"]["mean"] == pytest.approx(2.0, abs=1e-6)
    saved = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert saved["errors"]["all"]["east_m"]["rms"] == pytest.approx(2.0, abs=1e-6)
    assert "East (m)" in (tmp_path / "eval" / "table.md").read_text()
    assert solution_from_csv(sp).backend == "solution"


# --- atomic writing --------------------------------------------------------------------------------------------

class Boom(RuntimeError):
    pass


def test_exception_mid_write_keeps_the_old_file_and_leaves_no_temporary(tmp_path):
    p = tmp_path / "metrics.json"
    p.write_text("old complete content")
    with pytest.raises(Boom):
        with atomic_open(p, "w") as f:
            f.write("half of the new con")
            raise Boom("disk on fire")
    assert p.read_text() == "old complete content"
    assert [q.name for q in tmp_path.iterdir()] == ["metrics.json"]


def test_exception_mid_write_of_a_new_file_leaves_nothing(tmp_path):
    p = tmp_path / "figure.png"
    with pytest.raises(Boom):
        with atomic_open(p, "wb") as f:
            f.write(b"\x89PNG partial")
            raise Boom()
    assert list(tmp_path.iterdir()) == []


def test_solution_writer_failing_mid_frame_leaves_no_half_file(tmp_path, monkeypatch):
    p = write_solution_csv(_solution(n=5), tmp_path / "solution.csv")
    before = p.read_bytes()
    import fgnav.io.solution as solution_io

    def failing(buf, *a, **kw):
        buf.write("t_s,lat_deg\n1.0,")
        raise Boom("killed while writing")

    monkeypatch.setattr(solution_io, "write_text_table", failing)  # the writer of the table's text
    with pytest.raises(Boom):
        write_solution_csv(_solution(n=50, seed=9), p)
    monkeypatch.undo()
    assert p.read_bytes() == before
    assert [q.name for q in tmp_path.iterdir()] == ["solution.csv"]


def test_atomic_write_replaces_content_and_has_normal_permissions(tmp_path):
    import os
    import stat

    p = atomic_write_text(tmp_path / "a.txt", "one")
    atomic_write_text(p, "two")
    assert p.read_text() == "two"
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~umask
    with pytest.raises(ValueError, match="mode"):
        with atomic_open(p, "a"):
            pass


# --- strict JSON -----------------------------------------------------------------------------------------------

def test_json_writer_turns_nan_and_inf_into_null(tmp_path):
    obj = {"a": float("nan"), "b": [1.0, np.float64("inf"), np.int64(3)], "c": np.array([0.5, np.nan]),
           "d": {"e": np.float32(2.5), "f": (1, 2)}, "g": np.bool_(True), 4: None}
    p = write_json(tmp_path / "m.json", obj)
    text = p.read_text()
    assert "NaN" not in text and "Infinity" not in text
    back = json.loads(text)
    assert back == {"a": None, "b": [1.0, None, 3], "c": [0.5, None], "d": {"e": 2.5, "f": [1, 2]}, "g": True,
                    "4": None}
    assert json_clean(-math.inf) is None
    with pytest.raises(TypeError, match="cannot serialise"):
        dumps_json({"x": object()})


def test_atomic_write_creates_missing_parent_folders(tmp_path):
    p = atomic_write_text(tmp_path / "ekf" / "deep" / "metrics.json", "{}")
    assert p.read_text() == "{}"
    assert [q.name for q in p.parent.iterdir()] == ["metrics.json"]
