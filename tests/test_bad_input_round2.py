"""Issue 17, round two of bad input: each case reproduced on KF-GINS files written from the simulated drive, then
``fgnav run`` / ``fgnav evaluate`` as a user calls them (in-process :func:`fgnav.cli.main`)."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.cli import EXIT_BAD_INPUT, main
from fgnav.config import ConfigError, DatasetConfig
from fgnav.datasets import load_dataset
from fgnav.io import kfgins
from fgnav.io.solution import write_solution_csv

#: numpy's "Mean of empty slice" / "overflow encountered" must not leak from any case here
pytestmark = pytest.mark.filterwarnings("error::RuntimeWarning")

DURATION_S = 200.0   # the simulated drive stands still for 120 s (alignment), then drives


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("kfgins")
    d = load_dataset(DatasetConfig(name="sim", kind="sim", options={
        "seed": 1, "duration_s": DURATION_S, "imu_grade": "perfect", "gnss_model": "perfect"}))
    week = kfgins.write_kfgins_imu(folder / "imu.txt", d.imu)
    kfgins.write_kfgins_gnss(folder / "gnss.txt", d.gnss, velocity=False)
    kfgins.write_kfgins_gnss(folder / "gnss13.txt", d.gnss, velocity=True)
    kfgins.write_kfgins_nav(folder / "truth.nav", d.truth)
    write_solution_csv(d.truth, folder / "ref.csv")
    return {"folder": folder, "week": week, "data": d, "lever": [float(v) for v in d.lever_arm_b_m]}


def config(tmp_path: Path, files: dict, backend: str = "gnss", imu: Path | None = None, gnss: Path | None = None,
           week: int | None = None, dataset_extra: str = "", options: str = "") -> Path:
    f = files["folder"]
    p = tmp_path / "run.toml"
    p.write_text(f'backend = "{backend}"\n[dataset]\nname = "k"\nkind = "kfgins"\n{dataset_extra}'
                 f'options = {{ imu = "{imu or f / "imu.txt"}", gnss = "{gnss or f / "gnss.txt"}", '
                 f'truth = "{f / "truth.nav"}", week = {week or files["week"]}, '
                 f'lever_arm_b_m = {files["lever"]}{options} }}\n[evaluation]\nfigures = false\n')
    return p


def one_error(capsys, argv) -> str:
    if argv[0] == "run" and "--out" not in argv:
        argv = [*argv, "--out", str(Path(argv[1]).parent / "out")]
    rc = main(argv)
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("fgnav: error:")]
    assert rc == EXIT_BAD_INPUT and len(lines) == 1, err
    assert "Traceback" not in err and "np.float64" not in err
    return lines[0]


def edited(src: Path, dst: Path, row: int, field: int, value: str) -> Path:
    lines = src.read_text().splitlines()
    f = lines[row].split()
    f[field] = value
    lines[row] = " ".join(f)
    dst.write_text("\n".join(lines) + "\n")
    return dst


def test_a_fix_with_sigma_1e30_is_dropped_with_a_warning_naming_the_row(files, tmp_path):
    """It used to abort the EKF with "2-th leading minor ... not positive definite" (isam2: "Singular matrix")."""
    bad = edited(files["folder"] / "gnss.txt", tmp_path / "gnss.txt", 150, 4, "1e30")
    with pytest.warns(S.InputWarning, match=r"1 fix\(es\) with a standard deviation beyond use \('sigma_north_m' > 10000\) dropped: rows 150$"):
        g = kfgins.read_kfgins_gnss(bad, files["week"])
    assert len(g) == len(files["data"].gnss) - 1


def test_ekf_runs_through_a_fix_with_sigma_1e30(files, tmp_path, capsys):
    bad = edited(files["folder"] / "gnss.txt", tmp_path / "gnss.txt", 150, 4, "1e30")
    with pytest.warns(S.InputWarning, match="beyond use"):
        rc = main(["run", str(config(tmp_path, files, "ekf", gnss=bad)), "--out", str(tmp_path / "o"), "--quiet"])
    assert rc == 0, capsys.readouterr().err


def test_every_fix_unusable_is_an_error(files, tmp_path, capsys):
    lines = (files["folder"] / "gnss.txt").read_text().splitlines()
    bad = tmp_path / "gnss.txt"
    bad.write_text("\n".join(" ".join(ln.split()[:4] + ["1e30"] * 3) for ln in lines) + "\n")
    line = one_error(capsys, ["run", str(config(tmp_path, files, gnss=bad)), "--quiet"])
    assert "every fix" in line and str(bad) in line and "row 0" in line


@pytest.mark.parametrize("extra, match", [
    ("t_start_s = 500.0\n", r"config key 'dataset.t_start_s': the window \[500 .. \] s holds 0 IMU row\(s\); the IMU "
                            r"data span 0.000 .. 205.460 s"),
    ("t_end_s = -5.0\n", r"config key 'dataset.t_end_s': the window \[ .. -5\] s holds 0 IMU row"),
    ("t_start_s = 50.0\nt_end_s = 10.0\n", r"config key 'dataset.t_end_s': must be > dataset.t_start_s \(50 s\)"),
])
def test_window_outside_or_inverted_names_the_key_and_the_span(files, tmp_path, capsys, extra, match):
    import re  # noqa: PLC0415
    line = one_error(capsys, ["run", str(config(tmp_path, files, dataset_extra=extra)), "--quiet"])
    assert re.search(match, line), line


def test_one_row_imu_file(files, tmp_path, capsys):
    """With a nominal rate one row is readable; it used to end in "the files use different clocks"."""
    one = tmp_path / "imu.txt"
    one.write_text((files["folder"] / "imu.txt").read_text().splitlines()[0] + "\n")
    line = one_error(capsys, ["run", str(config(tmp_path, files, imu=one, options=", rate_hz = 200.0")), "--quiet"])
    assert "too few IMU rows (1)" in line and str(one) in line


def test_gps_week_disagreeing_with_the_truth_is_an_error_like_evaluate(files, tmp_path, capsys):
    line = one_error(capsys, ["run", str(config(tmp_path, files, week=files["week"] + 1)), "--quiet",
                              "--out", str(tmp_path / "o")])
    assert "no truth epoch" in line and "GPS week" in line and str(files["folder"] / "truth.nav") not in line
    assert not (tmp_path / "o").exists()


def test_empty_config_is_refused(tmp_path, capsys):
    p = tmp_path / "empty.toml"
    p.write_text("")
    assert "the config is empty" in one_error(capsys, ["run", str(p), "--quiet"])


def test_imu_file_cut_in_the_middle_is_reported_with_the_times(files, tmp_path, capsys):
    lines = (files["folder"] / "imu.txt").read_text().splitlines()
    cut = tmp_path / "imu.txt"
    cut.write_text("\n".join(lines[: len(lines) // 2]) + "\n")
    with pytest.warns(S.InputWarning, match=r"the GNSS data continue to t = 204\.995 s, past the IMU's last row at "
                                            r"t = 102\.725 s"):
        assert main(["run", str(config(tmp_path, files, imu=cut)), "--quiet", "--out", str(tmp_path / "o")]) == 0


@pytest.mark.parametrize("gyro, acc, column", [(1, 4, "gyro_x_radps"), (2, 5, "gyro_y_radps")])
def test_a_gyro_column_swapped_with_an_accelerometer_column_is_caught(files, tmp_path, capsys, gyro, acc, column):
    """Level mounting: both swapped columns are near zero at rest, |f| is still g, the z gyro still turns with the
    course — only the per-axis physics in motion shows the swap (it used to run to 84 m / 84° RMS)."""
    rows = [ln.split() for ln in (files["folder"] / "imu.txt").read_text().splitlines()]
    for r in rows:
        r[gyro], r[acc] = r[acc], r[gyro]
    swapped = tmp_path / "imu.txt"
    swapped.write_text("\n".join(" ".join(r) for r in rows) + "\n")
    gnss = files["folder"] / "gnss13.txt"
    line = one_error(capsys, ["run", str(config(tmp_path, files, imu=swapped, gnss=gnss)), "--quiet"])
    assert f"column '{column}'" in line and "accelerometer column in the gyro's place" in line
    # the intact file passes
    assert main(["run", str(config(tmp_path, files, gnss=gnss)), "--quiet", "--out", str(tmp_path / "o")]) == 0


def test_numbers_in_messages_are_plain(files, tmp_path, capsys):
    bad = edited(files["folder"] / "gnss.txt", tmp_path / "gnss.txt", 10, 1, "95.5")
    line = one_error(capsys, ["run", str(config(tmp_path, files, gnss=bad)), "--quiet"])
    assert "95.5" in line and "row 10" in line


def test_a_numerical_backend_failure_is_one_error_line(files, tmp_path, capsys, monkeypatch):
    def broken(*a, **k):
        raise np.linalg.LinAlgError("2-th leading minor of the array is not positive definite")

    monkeypatch.setattr("fgnav.pipeline.get_backend", lambda name: broken)
    line = one_error(capsys, ["run", str(config(tmp_path, files)), "--quiet"])
    assert "not positive definite" in line


# ------------------------------------------------------------------------------------------------ fgnav evaluate
def _solution(files, tmp_path: Path, **change) -> Path:
    sol = files["data"].truth.copy()
    for col, f in change.items():
        sol[col] = f(sol[col].to_numpy(float))
    p = tmp_path / "sol.csv"
    write_solution_csv(sol, p)
    return p


def test_evaluate_warns_on_a_partial_overlap_naming_it(files, tmp_path):
    sol = _solution(files, tmp_path, t_s=lambda t: t + 120.0)
    with pytest.warns(S.InputWarning, match=r"only 42 % of the solution .* scored over"):
        main(["evaluate", str(sol), str(files["folder"] / "ref.csv")])


def test_evaluate_refuses_a_heading_in_radians(files, tmp_path, capsys):
    sol = _solution(files, tmp_path, heading_deg=np.radians)
    line = one_error(capsys, ["evaluate", str(sol), str(files["folder"] / "ref.csv")])
    assert "radians" in line and str(sol) in line and "heading_deg" in line


def test_evaluate_refuses_reference_heights_in_feet(files, tmp_path, capsys):
    ref = files["data"].truth.copy()
    ref[S.H] = ref[S.H] / 0.3048
    rp = tmp_path / "ref_ft.csv"
    write_solution_csv(ref, rp)
    line = one_error(capsys, ["evaluate", str(files["folder"] / "ref.csv"), str(rp)])
    assert "feet" in line and str(rp) in line and "3.28" in line


def test_evaluate_of_a_matching_pair_is_quiet(files):
    with warnings.catch_warnings():
        warnings.simplefilter("error", S.InputWarning)
        assert main(["evaluate", str(files["folder"] / "ref.csv"), str(files["folder"] / "ref.csv")]) == 0
