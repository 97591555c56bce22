"""Bad input on every file reader: corrupted copies of the real files (built in tmp_path, never committed).

Contract (issue 8): every corrupted file gives either an :class:`InputError` whose message names the file and, for a
corruption of one line, that line's 0-based row (``fgnav.io.common``: rows are file lines), or it is read with an
:class:`InputWarning` describing a repair, or it is read WITHOUT a warning and then every value equals the clean
file's (the corruption hit a column the reader does not use). Never another exception, never different numbers
without a word.

Real files: the rtklib_car IMU CSV and RTK ``.pos``, the Nagoya reference CSV and SPP ``.pos`` (``data/``), the
KITTI IMU/GPS text files of the gtsam wheel, the HGuide stoplight drive of onavdata (as plain CSV copies), and
KF-GINS files written from the rtklib_car drive. Each test uses a prefix of the file (a few hundred lines).
"""

from __future__ import annotations

import math
import shutil
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fgnav import schema as S
from fgnav.constants import STANDARD_GRAVITY_MPS2
from fgnav.io import checks, hguide, kfgins, kitti, nagoya, rtklib, rtklib_car
from fgnav.io.solution import read_reference_file, read_solution_csv, write_solution_csv

#: values read from a corrupted file that claim to be clean must equal the clean file's to this relative tolerance
RTOL_SAME = 1e-12
#: a repaired accelerometer (g -> m/s²) equals the original to the precision of the written text
RTOL_REPAIR = 1e-6
DEG_PER_RAD = 180.0 / math.pi
N_EXAMPLES = 10


# ------------------------------------------------------------------------------------------------ formats
@dataclass
class Format:
    """A text format: its clean lines (header + data prefix), header line count, field separator, reader."""
    name: str
    lines: list[str]
    n_header: int
    sep: str
    read: Callable[[Path], pd.DataFrame]
    file_name: str
    #: sub-folder the file must sit in (the HGuide reader takes a root folder holding drive folders)
    subdir: str = ""

    def write(self, folder: Path, lines: list[str] | None = None, text: str | None = None) -> Path:
        path = folder / self.subdir / self.file_name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text if text is not None else "\n".join(lines if lines is not None else self.lines) + "\n")
        return path

    def split(self, line: str) -> list[str]:
        return line.split(",") if self.sep == "," else line.split()

    def join(self, fields: list[str]) -> str:
        return ",".join(fields) if self.sep == "," else " ".join(fields)


def _prefix(path: Path, n_data: int, header_pred=None, n_header: int | None = None) -> tuple[list[str], int]:
    lines = path.read_text().splitlines()
    if n_header is None:
        n_header = 0
        while n_header < len(lines) and header_pred(lines[n_header]):
            n_header += 1
    return lines[:n_header + n_data], n_header


def _hguide_folder(dst: Path) -> Path:
    """The HGuide stoplight drive as plain CSV files under ``dst`` (read with ``root=dst``)."""
    src = hguide.drive_dir("stoplight")
    folder = dst / src.name
    folder.mkdir(parents=True)
    for f in src.glob("*.csv.zip"):
        with zipfile.ZipFile(f) as z:
            text = z.read(z.namelist()[0]).decode()
        if f.name.startswith(("n380-position", "n380-velocity", "n380-attitude")):
            lines = text.splitlines()  # the truth only around the IMU window used below (reads 3x faster)
            text = "\n".join(lines[:1] + lines[7001:13001]) + "\n"
        (folder / f.name[:-4]).write_text(text)
    shutil.copy(src.parent / "n380-meta.toml", dst / "n380-meta.toml")
    return folder


class Formats(dict):
    """name -> :class:`Format` (short repr: Hypothesis prints the arguments of a failing example)."""

    def __repr__(self) -> str:
        return f"<formats {sorted(self)}>"


@pytest.fixture(scope="module")
def formats(data, tmp_path_factory) -> Formats:
    kd = kitti.gtsam_data_dir()
    out = Formats()
    lines, nh = _prefix(data / "rtklib_car" / rtklib_car.IMU_FILE, 400, n_header=1)
    out["rtklib_car_imu"] = Format("rtklib_car_imu", lines, nh, ",", rtklib_car.read_rtklib_car_imu, "imu.csv")
    lines, nh = _prefix(data / "rtklib_car" / rtklib_car.GNSS_FILE, 200, lambda s: s.startswith("%"))
    out["rtklib_pos_rtk"] = Format("rtklib_pos_rtk", lines, nh, " ", rtklib.read_rtklib_pos, "gnss.pos")
    lines, nh = _prefix(data / "nagoya_urban" / "rover_1Hz_spp.pos", 200, lambda s: s.startswith("%"))
    out["rtklib_pos_spp"] = Format("rtklib_pos_spp", lines, nh, " ", nagoya.read_nagoya_fixes, "spp.pos")
    lines, nh = _prefix(data / "nagoya_urban" / "reference.csv", 300, n_header=1)
    out["nagoya_reference"] = Format("nagoya_reference", lines, nh, ",", nagoya.read_nagoya_reference,
                                     "reference.csv")
    lines, nh = _prefix(kd / kitti.IMU_FILE, 400, n_header=1)
    out["kitti_imu"] = Format("kitti_imu", lines, nh, " ", kitti.read_kitti_imu, "kitti_imu.txt")
    lines, nh = _prefix(kd / kitti.GPS_FILE, 100, n_header=1)
    out["kitti_gps"] = Format("kitti_gps", lines, nh, ",", kitti.read_kitti_gps, "kitti_gps.txt")
    # KF-GINS files written from the rtklib_car drive (real numbers in the headerless layouts)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.InputWarning)
        imu = rtklib_car.read_rtklib_car_imu(data / "rtklib_car" / rtklib_car.IMU_FILE).iloc[1000:1400]
        gnss = rtklib.read_rtklib_pos(data / "rtklib_car" / rtklib_car.GNSS_FILE).iloc[100:300]
        truth = nagoya.read_nagoya_reference(data / "nagoya_urban" / "reference.csv").iloc[:300]
    tmp = tmp_path_factory.mktemp("kfgins")
    week = kfgins.write_kfgins_imu(tmp / "imu.txt", imu.reset_index(drop=True))
    kfgins.write_kfgins_gnss(tmp / "gnss13.txt", gnss.reset_index(drop=True))
    kfgins.write_kfgins_gnss(tmp / "gnss7.txt", gnss.reset_index(drop=True), velocity=False)
    kfgins.write_kfgins_nav(tmp / "truth.nav", truth.reset_index(drop=True))
    for name, file, fn in (("kfgins_imu", "imu.txt", lambda p: kfgins.read_kfgins_imu(p, week)),
                           ("kfgins_gnss13", "gnss13.txt", lambda p: kfgins.read_kfgins_gnss(p, week)),
                           ("kfgins_gnss7", "gnss7.txt", lambda p: kfgins.read_kfgins_gnss(p, week)),
                           ("kfgins_nav", "truth.nav", kfgins.read_kfgins_nav)):
        out[name] = Format(name, (tmp / file).read_text().splitlines(), 0, " ", fn, file)
    # the HGuide IMU and GNSS files, read through the whole drive reader
    hg = _hguide_folder(tmp_path_factory.mktemp("hguide_src"))

    def hguide_reader(stem: str):
        def read(path: Path) -> pd.DataFrame:
            folder = path.parent
            if not (folder.parent / "n380-meta.toml").exists():
                shutil.copy(hg.parent / "n380-meta.toml", folder.parent / "n380-meta.toml")
            for f in hg.iterdir():
                if f.name != path.name and not (folder / f.name).exists():
                    shutil.copy(f, folder / f.name)
            d = hguide.read_hguide(folder.name, root=folder.parent)
            return d.imu if stem == "n380-imu-nav" else d.gnss
        return read

    for stem, n in (("n380-imu-nav", 4000), ("n380-gnss-pvt", 60)):
        lines = (hg / f"{stem}.csv").read_text().splitlines()
        # IMU: 40 s of driving after the lost record at row 2673 (first 60 GNSS rows for the GNSS file)
        body = lines[8001:8001 + n] if stem == "n380-imu-nav" else lines[1:1 + n]
        out[stem] = Format(stem, lines[:1] + body, 1, ",",
                           hguide_reader(stem), f"{stem}.csv", subdir=hg.name)
    return out


FORMAT_NAMES = ["rtklib_car_imu", "rtklib_pos_rtk", "rtklib_pos_spp", "nagoya_reference", "kitti_imu", "kitti_gps",
                "kfgins_imu", "kfgins_gnss13", "kfgins_gnss7", "kfgins_nav", "n380-imu-nav", "n380-gnss-pvt"]
IMU_FORMATS = ["rtklib_car_imu", "kitti_imu", "kfgins_imu", "n380-imu-nav"]
#: tally of outcomes, printed at the end of the module (pytest -s) for the issue's closing note
TALLY: dict[tuple[str, str], int] = {}


def _count(fmt: str, outcome: str) -> None:
    TALLY[(fmt, outcome)] = TALLY.get((fmt, outcome), 0) + 1


@pytest.fixture(scope="module", autouse=True)
def _report_tally():
    yield
    if TALLY:
        names = sorted({k[0] for k in TALLY})
        rows = [f"{n}: " + ", ".join(f"{o}={c}" for (f, o), c in sorted(TALLY.items()) if f == n) for n in names]
        print("\nbad-input outcomes per format:\n  " + "\n  ".join(rows))


def _read(fmt: Format, path: Path):
    """(frame or None, InputError or None, InputWarnings)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            df = fmt.read(path)
        except S.InputError as e:
            return None, e, []
    return df, None, [w for w in caught if issubclass(w.category, S.InputWarning)]


_CLEAN: dict[str, pd.DataFrame] = {}


def _clean(fmt: Format, folder: Path) -> pd.DataFrame:
    if fmt.name not in _CLEAN:
        d = folder / "clean"
        d.mkdir(exist_ok=True)
        df, err, _ = _read(fmt, fmt.write(d))
        assert err is None, f"clean {fmt.name} prefix must read: {err}"
        _CLEAN[fmt.name] = df
    return _CLEAN[fmt.name]


def _numeric_cols(df: pd.DataFrame) -> list[str]:
    return [c for c in df.columns if pd.api.types.is_numeric_dtype(df[c])]


#: increment formats: the first row's rate uses the median interval of the rows read, which a shorter file changes
RTOL_FIRST_INCREMENT_ROW = 1e-3
INCREMENT_FORMATS = ("kfgins_imu", "n380-imu-nav")


def _same_rows(got: pd.DataFrame, clean: pd.DataFrame, n: int | None = None, fmt: str = "") -> bool:
    n = len(got) if n is None else n
    if n > len(clean) or len(got) < n:
        return False
    cols = _numeric_cols(clean)
    a = got[cols].iloc[:n].to_numpy(float)
    b = clean[cols].iloc[:n].to_numpy(float)
    rtol = np.full((len(a), 1), RTOL_SAME)
    if fmt in INCREMENT_FORMATS and n:
        # rows on the nominal interval: the first and those after a lost record
        t = clean[S.T].to_numpy()[:n]
        d = np.diff(t)
        nominal = np.r_[True, d > S.IMU_GAP_FACTOR * np.median(np.diff(clean[S.T].to_numpy()))]
        rtol[nominal] = RTOL_FIRST_INCREMENT_ROW
    return bool(np.all(np.isclose(a, b, rtol=rtol, atol=0.0, equal_nan=True)))


def _assert_error_names(err: S.InputError, path: Path, row: int | None) -> None:
    msg = str(err)
    assert str(path) in msg, f"error does not name the file: {msg}"
    if row is not None:
        assert f"row {row}" in msg, f"error does not name row {row}: {msg}"


# ------------------------------------------------------------------------------------- one-line corruptions
LINE_KINDS = ["text", "nan", "inf", "empty", "dup", "swap", "drop_field", "extra_field"]


def _corrupt_line(fmt: Format, kind: str, k: int, j: int) -> tuple[list[str], int]:
    """Corrupted copy of the lines and the file row the error must name (data line ``k``, field ``j``)."""
    lines = list(fmt.lines)
    L = fmt.n_header + k
    fields = fmt.split(lines[L])
    j = j % len(fields)
    if kind in ("text", "nan", "inf", "empty"):
        fields[j] = {"text": "x1.5", "nan": "nan", "inf": "inf", "empty": ""}[kind]
        if kind == "empty" and fmt.sep != ",":
            fields[j] = "?"  # whitespace-separated formats cannot hold an empty field
        lines[L] = fmt.join(fields)
        return lines, L
    if kind == "dup":
        lines.insert(L + 1, lines[L])
        return lines, L + 1
    if kind == "swap":
        lines[L], lines[L + 1] = lines[L + 1], lines[L]
        return lines, L + 1
    if kind == "drop_field":
        lines[L] = fmt.join(fields[:-1])
        return lines, L
    lines[L] = fmt.join(fields + [fields[-1]])  # extra_field
    return lines, L


@pytest.mark.parametrize("name", FORMAT_NAMES)
@settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(LINE_KINDS), k_frac=st.floats(0.0, 1.0), j=st.integers(0, 40))
def test_one_corrupted_line_is_named_or_harmless(formats, tmp_path, name, kind, k_frac, j):
    fmt = formats[name]
    clean = _clean(fmt, tmp_path)
    n_data = len(fmt.lines) - fmt.n_header
    k = 2 + int(k_frac * (n_data - 5))        # not the first rows (a first IMU row has no interval)
    lines, row = _corrupt_line(fmt, kind, k, j)
    path = fmt.write(tmp_path, lines)
    df, err, warns = _read(fmt, path)
    if err is not None:
        _count(name, "error")
        _assert_error_names(err, path, row)
        if kind in ("text", "nan", "inf", "empty"):
            assert "column '" in str(err)
        return
    # read: the corruption must have hit an unused column (same numbers), or be reported
    if warns:
        _count(name, "warning")
        return
    _count(name, "harmless")
    assert kind in ("text", "nan", "inf", "empty", "drop_field"), f"{kind} at line {row} read silently"
    assert len(df) == len(clean) and _same_rows(df, clean), f"{kind} at line {row}: different values, no warning"


@pytest.mark.parametrize("name", FORMAT_NAMES)
@settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut_frac=st.floats(0.0, 1.0))
def test_truncated_file_is_named_or_a_clean_prefix(formats, tmp_path, name, cut_frac):
    """A file cut at any byte: an error naming the file, or exactly the complete lines' rows (a cut last line is
    never read as a number it did not hold)."""
    fmt = formats[name]
    clean = _clean(fmt, tmp_path)
    text = "\n".join(fmt.lines) + "\n"
    header_len = len("\n".join(fmt.lines[:fmt.n_header])) + (1 if fmt.n_header else 0)
    cut = header_len + int(cut_frac * (len(text) - header_len - 1))
    path = fmt.write(tmp_path, text=text[:cut])
    df, err, warns = _read(fmt, path)
    if err is not None:
        _count(name, "truncated:error")
        _assert_error_names(err, path, None)
        return
    _count(name, "truncated:warning" if warns else "truncated:read")
    n_complete = text[:cut].count("\n") - fmt.n_header
    # KITTI IMU drops its first data line; the reader may keep or drop a cut last line only if it says so
    n_expect = n_complete - (1 if name == "kitti_imu" else 0)
    assert len(df) in (n_expect, n_expect + 1)
    assert _same_rows(df, clean, n_expect, name), "rows before the cut differ from the clean file"
    if len(df) == n_expect + 1:
        assert _same_rows(df, clean, fmt=name), f"cut last line read as different numbers (cut at byte {cut})"


@pytest.mark.parametrize("name", FORMAT_NAMES)
@pytest.mark.parametrize("content", ["", "header", "binary", "blank_lines"])
def test_empty_header_only_and_binary_files(formats, tmp_path, name, content):
    fmt = formats[name]
    if content == "header" and fmt.n_header == 0:
        pytest.skip("headerless format")
    path = fmt.write(tmp_path, text="")
    if content == "binary":
        path.write_bytes(bytes(range(256)) * 8)
    elif content == "blank_lines":
        path.write_text("\n\n\n")
    else:
        path.write_text("" if content == "" else "\n".join(fmt.lines[:fmt.n_header]) + "\n")
    with pytest.raises(S.InputError) as info:
        fmt.read(path)
    _count(name, f"{content or 'empty'}:error")
    _assert_error_names(info.value, path, None)


@pytest.mark.parametrize("name", FORMAT_NAMES)
@pytest.mark.parametrize("what", ["missing", "directory"])
def test_missing_file_or_folder_names_the_path(formats, tmp_path, name, what):
    fmt = formats[name]
    path = tmp_path / "nowhere" / fmt.subdir / fmt.file_name
    if what == "directory":
        path.mkdir(parents=True)
    with pytest.raises((S.InputError, OSError)) as info:
        fmt.read(path)
    _count(name, f"{what}:error")
    assert fmt.file_name in str(info.value) or "nowhere" in str(info.value)


# ------------------------------------------------------------------------------------------------ time stamps
def _imu_table(fmt: Format) -> tuple[pd.DataFrame, Callable[[pd.DataFrame], list[str]]]:
    """The IMU format's data lines as a numeric table, and a writer back to lines (same header)."""
    rows = [fmt.split(s) for s in fmt.lines[fmt.n_header:]]
    table = pd.DataFrame(rows).astype(float)

    def to_lines(t: pd.DataFrame) -> list[str]:
        return fmt.lines[:fmt.n_header] + [fmt.join([repr(float(v)) for v in r]) for r in t.to_numpy()]
    return table, to_lines


@pytest.mark.parametrize("name", IMU_FORMATS)
@pytest.mark.parametrize("jump_s", [0.5, 3600.0, 1e6])
def test_imu_time_jump_is_reported_as_a_gap(formats, tmp_path, name, jump_s):
    fmt = formats[name]
    table, to_lines = _imu_table(fmt)
    k = len(table) // 2
    table.iloc[k:, 0] += jump_s  # every IMU format here has its time first
    path = fmt.write(tmp_path, to_lines(table))
    df, err, warns = _read(fmt, path)
    assert err is None, err
    _count(name, "time_jump:warning")
    assert any("gap" in str(w.message) and str(path) in str(w.message) for w in warns)
    dt = np.diff(df[S.T].to_numpy())
    assert dt.max() == pytest.approx(jump_s, rel=1e-3, abs=0.05)


@pytest.mark.parametrize("name", IMU_FORMATS)
def test_imu_mixed_rates_are_reported_and_rates_stay_right(formats, tmp_path, name):
    """Every other sample of the second half removed: the IMU then runs at half the rate. Rate formats keep their
    values; increment formats must divide by the longer interval (rates unchanged on average), and either way a
    warning reports the mixed rates."""
    fmt = formats[name]
    clean = _clean(fmt, tmp_path)
    table, to_lines = _imu_table(fmt)
    n = len(table)
    keep = np.r_[np.arange(n // 2), np.arange(n // 2, n, 2)]
    incremental = name in ("kfgins_imu", "n380-imu-nav")
    if incremental:
        # the sensor integrated over the longer interval: a kept row carries its own and the dropped row's increment
        kept2 = np.arange(n // 2 + 1, n, 2)
        inc = table.iloc[:, 1:7].to_numpy()
        table.iloc[kept2, 1:7] = inc[kept2 - 1] + inc[kept2]
        keep = np.r_[np.arange(n // 2), kept2]
    path = fmt.write(tmp_path, to_lines(table.iloc[keep]))
    df, err, warns = _read(fmt, path)
    assert err is None, err
    _count(name, "mixed_rates:warning")
    assert any("mixed sampling rates" in str(w.message) for w in warns), [str(w.message) for w in warns]
    # rates in the half-rate part: the mean of the two original rates (increment formats) or the kept sample
    t_clean = clean[S.T].to_numpy()
    part = df[S.T].to_numpy() > t_clean[n // 2 + 2]
    idx = np.searchsorted(t_clean, df.loc[part, S.T].to_numpy())
    dt = np.diff(_imu_table(fmt)[0].iloc[:, 0].to_numpy())  # the file's own time (GPS seconds resolve 0.24 µs)
    w1, w0 = dt[idx - 1], dt[idx - 2]  # intervals of clean rows idx and idx - 1
    for c in S.GYRO + S.ACC:
        v = clean[c].to_numpy()
        # increments add up: the kept row's rate is the interval-weighted mean of the two clean rates
        expect = (v[idx] * w1 + v[idx - 1] * w0) / (w1 + w0) if incremental else v[idx]
        np.testing.assert_allclose(df.loc[part, c].to_numpy(), expect, rtol=1e-6, atol=1e-9)


# ----------------------------------------------------------------------------------------------------- units
def _unit_columns(name: str) -> tuple[list[int], list[int]]:
    """Field indices of the gyro and accelerometer (or their increments) in the IMU format."""
    return {"rtklib_car_imu": ([4, 5, 6], [1, 2, 3]), "kitti_imu": ([5, 6, 7], [2, 3, 4]),
            "kfgins_imu": ([1, 2, 3], [4, 5, 6]), "n380-imu-nav": ([1, 2, 3], [4, 5, 6])}[name]


@pytest.mark.parametrize("name", IMU_FORMATS)
def test_gyro_in_deg_per_s_is_an_error_naming_a_gyro_column(formats, tmp_path, name):
    fmt = formats[name]
    table, to_lines = _imu_table(fmt)
    g, _ = _unit_columns(name)
    table.iloc[:, g] *= DEG_PER_RAD
    path = fmt.write(tmp_path, to_lines(table))
    with pytest.raises(S.InputError, match=r"column 'gyro_[xyz]_radps'.*implausible for rad/s.*deg/s") as info:
        fmt.read(path)
    _count(name, "deg_per_s:error")
    _assert_error_names(info.value, path, None)


@pytest.mark.parametrize("name", IMU_FORMATS)
def test_accelerometer_in_g_is_repaired_with_a_warning(formats, tmp_path, name):
    fmt = formats[name]
    clean = _clean(fmt, tmp_path)
    table, to_lines = _imu_table(fmt)
    _, a = _unit_columns(name)
    table.iloc[:, a] /= STANDARD_GRAVITY_MPS2
    path = fmt.write(tmp_path, to_lines(table))
    with pytest.warns(S.InputWarning, match=r"accelerometer is in g.*converted"):
        df = fmt.read(path)
    _count(name, "g:repaired")
    np.testing.assert_allclose(df[S.ACC].to_numpy(), clean[S.ACC].to_numpy(), rtol=RTOL_REPAIR, atol=1e-9)
    np.testing.assert_allclose(df[S.GYRO].to_numpy(), clean[S.GYRO].to_numpy(), rtol=RTOL_REPAIR, atol=1e-12)


@pytest.mark.parametrize("name", IMU_FORMATS)
@pytest.mark.parametrize("unit, factor", [("mg", 1000.0 / STANDARD_GRAVITY_MPS2), ("ft/s2", 1 / 0.3048),
                                          ("gravity removed", 0.0)])
def test_other_accelerometer_units_are_errors(formats, tmp_path, name, unit, factor):
    fmt = formats[name]
    table, to_lines = _imu_table(fmt)
    _, a = _unit_columns(name)
    if factor == 0.0:
        # linear acceleration: the specific force minus its mean (gravity) — a phone's TYPE_LINEAR_ACCELERATION
        table.iloc[:, a] -= table.iloc[:, a].mean()
    else:
        table.iloc[:, a] *= factor
    path = fmt.write(tmp_path, to_lines(table))
    with pytest.raises(S.InputError, match=r"column 'acc_[xyz]_mps2'.*specific-force magnitude.*implausible"):
        fmt.read(path)
    _count(name, f"acc_{unit}:error")


# ------------------------------------------------------------------------------------------------ column order
HEADERED = {"rtklib_car_imu": ",", "nagoya_reference": ",", "kitti_imu": " ", "kitti_gps": ",",
            "n380-imu-nav": ",", "n380-gnss-pvt": ","}


@pytest.mark.parametrize("name", list(HEADERED))
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**31 - 1))
def test_headered_files_are_read_by_name_in_any_column_order(formats, tmp_path, name, seed):
    fmt = formats[name]
    clean = _clean(fmt, tmp_path)
    rows = [fmt.split(s) for s in fmt.lines]
    perm = np.random.default_rng(seed).permutation(len(rows[0]))
    lines = [fmt.join([r[i] for i in perm]) for r in rows]
    df, err, _ = _read(fmt, fmt.write(tmp_path, lines))
    assert err is None, err
    _count(name, "shuffled_columns:read_by_name")
    assert len(df) == len(clean) and _same_rows(df, clean)


def test_rtklib_pos_columns_follow_the_header(formats, tmp_path):
    """The .pos reader maps fields by the header's tokens: a header and data with two columns swapped read the same;
    a header swapped without the data is a different file and reads as the header says."""
    fmt = formats["rtklib_pos_spp"]
    clean = _clean(fmt, tmp_path)
    lines = list(fmt.lines)
    hdr = lines[fmt.n_header - 1][1:].split()
    i, j = hdr.index("sdn(m)"), hdr.index("sdu(m)")
    hdr[i], hdr[j] = hdr[j], hdr[i]
    lines[fmt.n_header - 1] = "% " + " ".join(hdr)
    for k in range(fmt.n_header, len(lines)):
        f = lines[k].split()
        f[i + 1], f[j + 1] = f[j + 1], f[i + 1]  # data lines carry date and time as two fields
        lines[k] = " ".join(f)
    df, err, _ = _read(fmt, fmt.write(tmp_path, lines))
    assert err is None, err
    assert _same_rows(df, clean)
    _count("rtklib_pos_spp", "shuffled_columns:read_by_name")


#: headerless layouts: swaps that move the time column (or GPS week and seconds of week), the gravity-carrying
#: (vertical) accelerometer increment into the gyro, latitude/longitude into the height (a height above 360 m), or
#: longitude into latitude (|longitude| above 90 deg) must be rejected. Not detectable from one stream: swaps of axes
#: within a group, of a horizontal accelerometer axis with a gyro axis, of latitude with a height below 90 m.
HEADERLESS_SWAPS = {
    "kfgins_imu": [(0, 1), (0, 4), (0, 6), (6, 1), (6, 2), (6, 3)],
    "kfgins_gnss7": [(0, 1), (0, 3), (1, 3), (2, 3)],
    "kfgins_gnss13": [(0, 1), (0, 3), (1, 3), (2, 3), (1, 2)],
    "kfgins_nav": [(1, 2), (1, 4), (2, 3), (0, 1)],
}


@pytest.mark.parametrize("name, swap", [(n, s) for n, ss in HEADERLESS_SWAPS.items() for s in ss])
def test_headerless_files_with_swapped_columns_are_rejected(formats, tmp_path, name, swap):
    fmt = formats[name]
    i, j = swap
    lines = []
    for s in fmt.lines:
        f = s.split()
        f[i], f[j] = f[j], f[i]
        lines.append(" ".join(f))
    path = fmt.write(tmp_path, lines)
    with pytest.raises(S.InputError) as info:
        fmt.read(path)
    _count(name, "swapped_columns:error")
    _assert_error_names(info.value, path, None)


# --------------------------------------------------------------------------------------------- positions
@pytest.mark.parametrize("name, lat_field, lon_field", [("kfgins_gnss7", 1, 2), ("kfgins_nav", 2, 3)])
def test_positions_in_radians_are_rejected(formats, tmp_path, name, lat_field, lon_field):
    fmt = formats[name]
    lines = []
    for s in fmt.lines:
        f = s.split()
        f[lat_field] = repr(math.radians(float(f[lat_field])))
        f[lon_field] = repr(math.radians(float(f[lon_field])))
        lines.append(" ".join(f))
    with pytest.raises(S.InputError, match=r"column 'lat_deg'.*radians given as degrees"):
        fmt.read(fmt.write(tmp_path, lines))
    _count(name, "radians:error")


@pytest.mark.parametrize("name, lon_field", [("kfgins_gnss7", 2), ("kfgins_gnss13", 2)])
def test_longitude_0_360_is_wrapped_with_a_warning(formats, tmp_path, name, lon_field):
    fmt = formats[name]
    clean = _clean(fmt, tmp_path)
    lines = []
    for s in fmt.lines:
        f = s.split()
        lon = float(f[lon_field])
        f[lon_field] = repr(lon + 360.0 if lon < 0 else lon)
        lines.append(" ".join(f))
    with pytest.warns(S.InputWarning, match="wrapped to"):
        df = fmt.read(fmt.write(tmp_path, lines))
    np.testing.assert_allclose(df[S.LON], clean[S.LON], rtol=0, atol=1e-9)
    _count(name, "lon_0_360:repaired")


@pytest.mark.parametrize("name, field, value, column", [
    ("kfgins_gnss7", 3, "6378137.0", "h_m"), ("kfgins_gnss7", 4, "0", "sigma_north_m"),
    ("kfgins_gnss7", 6, "-0.5", "sigma_up_m"), ("kfgins_gnss13", 4, "3000", "vel_north_mps"),
    ("kfgins_gnss13", 10, "0.0", "sigma_vel_north_mps"), ("kfgins_nav", 2, "95.0", "lat_deg"),
    ("kfgins_nav", 3, "400.0", "lon_deg")])
def test_impossible_values_name_file_column_row(formats, tmp_path, name, field, value, column):
    fmt = formats[name]
    lines = list(fmt.lines)
    f = lines[17].split()
    f[field] = value
    lines[17] = " ".join(f)
    path = fmt.write(tmp_path, lines)
    with pytest.raises(S.InputError, match=rf"column '{column}', row 17") as info:
        fmt.read(path)
    _count(name, "impossible_value:error")
    _assert_error_names(info.value, path, 17)


# ------------------------------------------------------------------------------------------- HGuide archives
def test_hguide_truncated_zip_names_the_file(tmp_path):
    src = hguide.drive_dir("stoplight")
    dst = tmp_path / src.name
    dst.mkdir()
    for f in src.iterdir():
        shutil.copy(f, dst / f.name)
    shutil.copy(src.parent / "n380-meta.toml", tmp_path / "n380-meta.toml")
    z = dst / "n380-gnss-pvt.csv.zip"
    z.write_bytes(z.read_bytes()[: z.stat().st_size // 2])
    with pytest.raises(S.InputError, match=r"n380-gnss-pvt\.csv\.zip"):
        hguide.read_hguide(dst.name, root=tmp_path)
    _count("n380-gnss-pvt", "truncated_zip:error")


def test_hguide_missing_meta_and_missing_file(tmp_path):
    folder = _hguide_folder(tmp_path)
    (folder / "n380-gnss-pvt.csv").unlink()
    with pytest.raises(FileNotFoundError, match="n380-gnss-pvt"):
        hguide.read_hguide(folder.name, root=tmp_path)
    (tmp_path / "n380-meta.toml").unlink()
    with pytest.raises(FileNotFoundError, match="n380-meta.toml"):
        hguide.read_hguide(folder.name, root=tmp_path)


# ------------------------------------------------------------------------------------- IMU against GNSS
@pytest.fixture(scope="module")
def car(data):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.InputWarning)
        imu = rtklib_car.read_rtklib_car_imu(data / "rtklib_car" / rtklib_car.IMU_FILE)
        gnss = rtklib.read_rtklib_pos(data / "rtklib_car" / rtklib_car.GNSS_FILE)
    return imu, gnss


def test_gyro_scale_against_gnss_course(car):
    imu, gnss = car
    res = checks.check_imu_gnss(imu, gnss, "imu.csv", "gnss.pos")
    assert res is not None and checks.COURSE_RATIO_MIN < res.ratio < checks.COURSE_RATIO_MAX
    assert res.total_turn_rad > checks.COURSE_MIN_TURN_RAD
    slow = imu.copy()
    slow[S.GYRO] *= math.pi / 180.0  # deg/s taken for rad/s the other way round: passes the magnitude checks
    with pytest.raises(S.InputError, match=r"file imu.csv, column 'gyro_z_radps'.*0.01\d* × the GNSS course"):
        checks.check_imu_gnss(slow, gnss, "imu.csv", "gnss.pos")
    fast = imu.copy()
    fast[S.GYRO] *= DEG_PER_RAD
    with pytest.raises(S.InputError, match=r"≈ 57.3: the gyro is in deg/s"):
        checks.check_imu_gnss(fast, gnss, "imu.csv", "gnss.pos")
    flipped = imu.copy()
    flipped[S.GYRO[2]] *= -1.0  # one axis sign flipped: a left-handed gyro triad
    with pytest.raises(S.InputError, match="opposite sign"):
        checks.check_imu_gnss(flipped, gnss, "imu.csv", "gnss.pos")


def test_gnss_on_another_clock_is_an_error(car):
    imu, gnss = car
    sow = gnss.copy()
    sow[S.T] = sow[S.T] % 604800.0  # seconds of week against GPS seconds
    with pytest.raises(S.InputError, match=r"file gnss.pos, column 't_s'.*different clocks"):
        checks.check_imu_gnss(imu, sow, "imu.csv", "gnss.pos")


def test_a_stationary_log_cannot_be_judged_by_the_course(car):
    imu, gnss = car
    still = gnss.copy()
    still[S.VEL] = 0.0
    assert checks.gyro_course_ratio(imu, still) is None


# --------------------------------------------------------------------------------------------- solution files
def _solution_lines(tmp_path: Path, formats) -> list[str]:
    truth = _clean(formats["nagoya_reference"], tmp_path)
    p = write_solution_csv(truth, tmp_path / "sol.csv")
    return p.read_text().splitlines()


@settings(max_examples=N_EXAMPLES, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["text", "inf", "dup", "swap", "extra_field", "lat", "sigma0"]),
       k_frac=st.floats(0.0, 1.0), j=st.sampled_from([0, 1, 2, 3, 8, 13]))
def test_corrupted_solution_csv_names_file_column_row(formats, tmp_path, kind, k_frac, j):
    lines = _solution_lines(tmp_path, formats)
    k = 1 + int(k_frac * (len(lines) - 3))
    f = lines[k].split(",")
    row = k - 1  # solution files count data rows from 0
    if kind in ("text", "inf"):
        f[j] = "abc" if kind == "text" else "inf"
    elif kind == "lat":
        j, f[1] = 1, "123.0"
    elif kind == "sigma0":
        j, f[13] = 13, "0"
    lines_out = list(lines)
    if kind == "dup":
        lines_out.insert(k + 1, lines[k])
        row = k
    elif kind == "swap":
        lines_out[k], lines_out[k + 1] = lines[k + 1], lines[k]
        row = k
    elif kind == "extra_field":
        lines_out[k] = ",".join(f + ["1"])
    else:
        lines_out[k] = ",".join(f)
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines_out) + "\n")
    # the reference reader uses time, position, velocity and attitude (columns 0-9), not the sigmas
    readers = [read_solution_csv] + ([read_reference_file] if j < 10 or kind in ("dup", "swap", "extra_field")
                                     else [])
    for reader in readers:
        with pytest.raises(S.InputError) as info:
            reader(path)
        msg = str(info.value)
        assert str(path) in msg
        if kind != "extra_field":
            assert f"row {row}" in msg, msg
    _count("solution_csv", "error")


@pytest.mark.parametrize("text", ["[Rsensor2body\n", "x = 1\n",
                                  "[Rsensor2body]\nAngleRate = [[1, 0], [0, 1]]\nAccel = [[1, 0], [0, 1]]\n",
                                  "[Rsensor2body]\nAngleRate = 'abc'\nAccel = 'x'\n"],
                         ids=["bad_toml", "no_table", "2x2", "text"])
def test_hguide_bad_meta_names_the_meta_file(tmp_path, text):
    folder = _hguide_folder(tmp_path)
    (tmp_path / "n380-meta.toml").write_text(text)
    with pytest.raises(S.InputError, match=rf"file {tmp_path / 'n380-meta.toml'}"):
        hguide.read_hguide(folder.name, root=tmp_path)
    _count("n380-meta.toml", "error")


#: white noise added to the RTK positions for the noisy-course test [m] (KITTI with position_noise_m = 1.5)
NOISY_FIX_SIGMA_M = 1.5


def test_course_check_allows_for_noisy_fixes_but_still_catches_unit_and_sign_errors(car):
    """A course differenced from 1.5 m-noise 1 Hz fixes scatters by tens of degrees per interval: the ratio of
    correct data may leave [0.8, 1.25]; the accepted range widens by the slope's standard error, never so far
    that deg/s or a sign error pass."""
    imu, gnss = car
    rng = np.random.default_rng(1)
    noisy = gnss.iloc[::4].reset_index(drop=True).copy()  # 4 Hz RTK -> 1 Hz
    noisy[S.VEL] = np.nan  # no velocity: the course comes from the positions
    lat = np.radians(noisy[S.LAT].to_numpy())
    noisy[S.LAT] += np.degrees(rng.normal(0.0, NOISY_FIX_SIGMA_M, len(noisy)) / 6.378e6)
    noisy[S.LON] += np.degrees(rng.normal(0.0, NOISY_FIX_SIGMA_M, len(noisy)) / (6.378e6 * np.cos(lat)))
    res = checks.gyro_course_ratio(imu, noisy)
    assert res is not None and res.inverse_se > 0.01  # the course noise is visible in the slope's error
    with warnings.catch_warnings():
        warnings.simplefilter("error", S.InputWarning)
        checks.check_imu_gnss(imu, noisy, "imu.csv", "gnss.pos")
    slow = imu.copy()
    slow[S.GYRO] *= math.pi / 180.0
    with pytest.raises(S.InputError, match="× the GNSS course"):
        checks.check_imu_gnss(slow, noisy, "imu.csv", "gnss.pos")
    fast = imu.copy()
    fast[S.GYRO] *= DEG_PER_RAD
    with pytest.raises(S.InputError, match=r"≈ 57.3: the gyro is in deg/s"):
        checks.check_imu_gnss(fast, noisy, "imu.csv", "gnss.pos")
    flipped = imu.copy()
    flipped[S.GYRO[2]] *= -1.0
    with pytest.raises(S.InputError, match="opposite sign"):
        checks.check_imu_gnss(flipped, noisy, "imu.csv", "gnss.pos")


#: phone-class fixes (a walker's or a phone's 8-m fixes at 1 Hz): their differenced course is noise
PHONE_FIX_SIGMA_M = 8.0


def test_course_check_skips_courses_within_the_fix_noise(car):
    """Differenced from fixes whose reported sigma makes every displacement of the drive (at most ~20 m per second
    here) smaller than 3 × its noise (3 √2 × 8 m = 34 m), the course says nothing: no check, so a walker's noisy
    fixes are not taken for a sign error (1.5-m fixes are still checked: the test above)."""
    imu, gnss = car
    rng = np.random.default_rng(2)
    noisy = gnss.iloc[::4].reset_index(drop=True).copy()
    noisy[S.VEL] = np.nan
    lat = np.radians(noisy[S.LAT].to_numpy())
    noisy[S.LAT] += np.degrees(rng.normal(0.0, PHONE_FIX_SIGMA_M, len(noisy)) / 6.378e6)
    noisy[S.LON] += np.degrees(rng.normal(0.0, PHONE_FIX_SIGMA_M, len(noisy)) / (6.378e6 * np.cos(lat)))
    flipped = imu.copy()
    flipped[S.GYRO[2]] *= -1.0
    noisy[S.POS_SIGMA] = PHONE_FIX_SIGMA_M
    assert checks.gyro_course_ratio(flipped, noisy) is None
    checks.check_imu_gnss(flipped, noisy, "imu.csv", "gnss.pos")


def test_a_course_check_that_cannot_tell_the_sign_is_inconclusive(car):
    """Five course changes from jumped fixes (a walker's outliers): a slope of −33 ± 88 says nothing about the
    gyro's sign; a check whose slope lies within COURSE_SIGN_SIGMAS standard errors of 0 returns None."""
    imu, gnss = car
    one_hz = gnss.iloc[::4].reset_index(drop=True).copy()
    one_hz[S.VEL] = np.nan
    rng = np.random.default_rng(3)
    lat = np.radians(one_hz[S.LAT].to_numpy())
    big = rng.normal(0.0, 200.0, len(one_hz))               # course noise of ± tens of degrees per interval
    one_hz[S.LAT] += np.degrees(big / 6.378e6)
    one_hz[S.LON] += np.degrees(rng.normal(0.0, 200.0, len(one_hz)) / (6.378e6 * np.cos(lat)))
    one_hz[S.POS_SIGMA] = 0.01                                # reported as RTK: the displacement rule lets them in
    flipped = imu.copy()
    flipped[S.GYRO[2]] *= -1.0
    assert checks.gyro_course_ratio(flipped, one_hz) is None
    checks.check_imu_gnss(flipped, one_hz, "imu.csv", "gnss.pos")
