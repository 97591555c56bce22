"""``fgnav run <bad config>`` and ``fgnav evaluate <bad csv> <ref>``: exit status 2 and ONE line
``fgnav: error: ...`` naming the file, key, column or row — never a traceback.

Three cases run ``python -m fgnav`` as a real process (exit status, stderr, no traceback); the rest call
:func:`fgnav.cli.main` in this process (same code path, no interpreter start-up per case). The data are KF-GINS
files written from the rtklib_car drive (data/) and then corrupted, in tmp_path.
"""

from __future__ import annotations

import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.cli import EXIT_BAD_INPUT, main
from fgnav.io import kfgins, rtklib, rtklib_car
from fgnav.io.solution import write_solution_csv

REPO = Path(__file__).resolve().parents[1]
DEG_PER_RAD = 180.0 / np.pi


@pytest.fixture(scope="module")
def drive(data, tmp_path_factory):
    """KF-GINS IMU/GNSS files of 20 s of the rtklib_car drive, a config using them, and a solution/reference pair."""
    folder = tmp_path_factory.mktemp("cli")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.InputWarning)
        imu = rtklib_car.read_rtklib_car_imu(data / "rtklib_car" / rtklib_car.IMU_FILE)
        gnss = rtklib.read_rtklib_pos(data / "rtklib_car" / rtklib_car.GNSS_FILE)
    t0 = float(gnss[S.T].iloc[40])
    imu = imu.loc[(imu[S.T] > t0) & (imu[S.T] < t0 + 20)].reset_index(drop=True)
    gnss = gnss.loc[(gnss[S.T] > t0) & (gnss[S.T] < t0 + 20)].reset_index(drop=True)
    week = kfgins.write_kfgins_imu(folder / "imu.txt", imu)
    kfgins.write_kfgins_gnss(folder / "gnss.txt", gnss)
    write_solution_csv(gnss, folder / "ref.csv")
    return {"folder": folder, "week": week, "imu_lines": (folder / "imu.txt").read_text().splitlines()}


def _config(tmp_path: Path, drive: dict, imu: str | None = None, extra: str = "", options: str = "") -> Path:
    imu = imu or str(drive["folder"] / "imu.txt")
    p = tmp_path / "run.toml"
    p.write_text(f'backend = "gnss"\n{extra}\n[dataset]\nname = "bad"\nkind = "kfgins"\n'
                 f'options = {{ imu = "{imu}", gnss = "{drive["folder"] / "gnss.txt"}", week = {drive["week"]}'
                 f'{options} }}\n[evaluation]\nfigures = false\n')
    return p


def _bad_imu(tmp_path: Path, drive: dict, row: int, field: int, value: str) -> Path:
    lines = list(drive["imu_lines"])
    f = lines[row].split()
    f[field] = value
    lines[row] = " ".join(f)
    p = tmp_path / "bad_imu.txt"
    p.write_text("\n".join(lines) + "\n")
    return p


def _one_error_line(stderr: str) -> str:
    lines = [ln for ln in stderr.strip().splitlines() if not ln.startswith(("fgnav: warning:", "INFO", "WARNING"))]
    assert "Traceback" not in stderr
    assert len(lines) == 1, f"expected one error line, got: {stderr!r}"
    assert lines[0].startswith("fgnav: error: ")
    return lines[0]


def _subprocess(*args: str) -> tuple[int, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    proc = subprocess.run([sys.executable, "-m", "fgnav", *args], capture_output=True, text=True, env=env,
                          timeout=120)
    return proc.returncode, proc.stderr


# -------------------------------------------------------------------------------------------- real processes
def test_process_unknown_config_key(tmp_path, drive):
    cfg = _config(tmp_path, drive, extra="[imu]\ngyro_arw_deg_rth = 0.1")
    rc, err = _subprocess("run", str(cfg), "--out", str(tmp_path / "out"), "--quiet")
    assert rc == EXIT_BAD_INPUT
    line = _one_error_line(err)
    assert str(cfg) in line and "unknown config key 'imu.gyro_arw_deg_rth'" in line
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_process_text_in_the_imu_file(tmp_path, drive):
    bad = _bad_imu(tmp_path, drive, 123, 4, "12x.5")
    rc, err = _subprocess("run", str(_config(tmp_path, drive, imu=str(bad))), "--out", str(tmp_path / "o"),
                          "--quiet")
    assert rc == EXIT_BAD_INPUT
    assert _one_error_line(err) == f"fgnav: error: file {bad}, column 'col4', row 123: non-numeric value '12x.5'"


def test_process_evaluate_bad_solution(tmp_path, drive):
    lines = (drive["folder"] / "ref.csv").read_text().splitlines()
    f = lines[8].split(",")
    f[2] = "east"
    lines[8] = ",".join(f)
    bad = tmp_path / "sol.csv"
    bad.write_text("\n".join(lines) + "\n")
    rc, err = _subprocess("evaluate", str(bad), str(drive["folder"] / "ref.csv"))
    assert rc == EXIT_BAD_INPUT
    assert _one_error_line(err) == f"fgnav: error: file {bad}, column 'lon_deg', row 7: non-numeric value 'east'"


# ------------------------------------------------------------------------------------------------- in process
def _main(capsys, *args: str) -> str:
    rc = main(list(args))
    err = capsys.readouterr().err
    assert rc == EXIT_BAD_INPUT, err
    return _one_error_line(err)


def _run(capsys, cfg: Path, out: Path) -> str:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.InputWarning)
        return _main(capsys, "run", str(cfg), "--out", str(out), "--quiet")


@pytest.mark.parametrize("text, expected", [
    ('backend = "ekf"\n[imu\n', "not valid TOML"),
    ("[alignment]\nsigma_pos_m = -1.0\n", "config key 'alignment.sigma_pos_m': must be > 0"),
    ("[aiding.constraints]\nzupt_sigma_mps = 0.0\n", "config key 'aiding.constraints.zupt_sigma_mps': must be > 0"),
    ('backend = "kalman"\n', "config key 'backend': must be one of"),
    ("[imu]\nbias_tau_s = \"long\"\n", "config key 'imu.bias_tau_s': must be a number"),
    ('[dataset]\nkind = "kfgins"\noptions = { imu = "a.txt", gnss = "b.txt", week = "x" }\n',
     "config key 'dataset.options.week': must be an integer"),
])
def test_bad_config_text(capsys, tmp_path, text, expected):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    line = _run(capsys, cfg, tmp_path / "out")
    assert expected in line
    if "dataset.options" not in expected:
        assert str(cfg) in line


def test_missing_config_and_folder_as_config(capsys, tmp_path):
    assert _run(capsys, tmp_path / "none.toml", tmp_path / "o") == \
        f"fgnav: error: config file {tmp_path / 'none.toml'} does not exist"
    assert "does not exist" in _run(capsys, tmp_path, tmp_path / "o")


@pytest.mark.parametrize("case", ["missing", "directory", "binary", "empty", "deg_per_s", "nan_row", "backwards"])
def test_bad_data_files(capsys, tmp_path, drive, case):
    p = tmp_path / "imu_bad.txt"
    lines = list(drive["imu_lines"])
    if case == "directory":
        p.mkdir()
    elif case == "binary":
        p.write_bytes(bytes(range(256)) * 4)
    elif case == "empty":
        p.write_text("")
    elif case == "deg_per_s":
        rows = [ln.split() for ln in lines]
        p.write_text("\n".join(" ".join([r[0]] + [repr(float(v) * DEG_PER_RAD) for v in r[1:4]] + r[4:])
                               for r in rows) + "\n")
    elif case == "nan_row":
        p = _bad_imu(tmp_path, drive, 77, 6, "nan")
    elif case == "backwards":
        lines[50], lines[51] = lines[51], lines[50]
        p.write_text("\n".join(lines) + "\n")
    line = _run(capsys, _config(tmp_path, drive, imu=str(p)), tmp_path / "out")
    assert str(p) in line
    expected = {"missing": "No such file", "directory": "Is a directory", "binary": "file", "empty": "empty file",
                "deg_per_s": "implausible for rad/s", "nan_row": "column 'col6', row 77: NaN",
                "backwards": "column 't_s', row 51: time goes backwards"}[case]
    assert expected in line
    assert not (tmp_path / "out" / "metrics.json").exists()


@pytest.mark.parametrize("case", ["missing_solution", "missing_reference", "reference_lat", "empty_solution",
                                  "no_overlap"])
def test_evaluate_bad_files(capsys, tmp_path, drive, case):
    ref = drive["folder"] / "ref.csv"
    sol = ref
    if case == "missing_solution":
        sol = tmp_path / "none.csv"
    elif case == "missing_reference":
        ref = tmp_path / "none.csv"
    elif case == "reference_lat":
        lines = ref.read_text().splitlines()
        f = lines[3].split(",")
        f[1] = "91.5"
        lines[3] = ",".join(f)
        ref = tmp_path / "ref_bad.csv"
        ref.write_text("\n".join(lines) + "\n")
    elif case == "empty_solution":
        sol = tmp_path / "sol.csv"
        sol.write_text(ref.read_text().splitlines()[0] + "\n")
    elif case == "no_overlap":
        lines = ref.read_text().splitlines()
        shifted = [lines[0]] + [",".join([repr(float(ln.split(",")[0]) + 1e5)] + ln.split(",")[1:])
                                for ln in lines[1:]]
        sol = tmp_path / "sol_later.csv"
        sol.write_text("\n".join(shifted) + "\n")
    line = _main(capsys, "evaluate", str(sol), str(ref))
    bad = {"missing_solution": sol, "missing_reference": ref, "reference_lat": ref, "empty_solution": sol,
           "no_overlap": sol}[case]
    if case != "no_overlap":
        assert str(bad) in line
    if case == "reference_lat":
        assert "column 'lat_deg', row 2" in line
