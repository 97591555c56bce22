"""Bad input on the Android GnssLogger reader (``fgnav.io.android``, engineer F), on corrupted copies of the
hand-written sample log ``tests/data/android/gnss_log_small.txt``.

Same contract as tests/test_bad_input_readers.py: an :class:`InputError` naming the file (and, for a corrupted
field, the line: this reader numbers lines from 1), or a warning, or — read silently — the same numbers as the
clean log.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fgnav import schema as S
from fgnav.constants import STANDARD_GRAVITY_MPS2
from fgnav.io import android as A

LOG = Path(__file__).parent / "data" / "android" / "gnss_log_small.txt"
LINES = LOG.read_text().splitlines()
#: data lines of the records the reader uses (0-based indices into LINES)
USED = [i for i, s in enumerate(LINES) if s and not s.startswith("#") and s.split(",")[0] in A._READ]
RTOL_SAME = 1e-12


def _read(path: Path):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            log = A.read_gnsslogger(path)
        except S.InputError as e:
            return None, e, []
    return log, None, [w for w in caught if issubclass(w.category, (S.InputWarning, UserWarning))]


CLEAN = A.read_gnsslogger(LOG)


def _same(log) -> bool:
    a = log.imu[S.GYRO + S.ACC].to_numpy(float)
    b = CLEAN.imu[S.GYRO + S.ACC].to_numpy(float)
    if a.shape != b.shape or not np.allclose(a, b, rtol=RTOL_SAME, atol=0.0):
        return False
    if (log.gnss is None) != (CLEAN.gnss is None):
        return False
    if log.gnss is not None:
        cols = [S.T, S.LAT, S.LON, S.H]
        return log.gnss.shape == CLEAN.gnss.shape and np.allclose(log.gnss[cols].to_numpy(float),
                                                                  CLEAN.gnss[cols].to_numpy(float), rtol=RTOL_SAME)
    return True


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(kind=st.sampled_from(["text", "nan", "inf", "empty", "drop_field", "dup", "swap"]),
       which=st.integers(0, len(USED) - 2), j=st.integers(1, 12))
def test_one_corrupted_line(tmp_path, kind, which, j):
    lines = list(LINES)
    i = USED[which]
    f = lines[i].split(",")
    j = 1 + (j - 1) % (len(f) - 1)
    if f[0] == "Fix" and j == 1:
        j = 2  # the provider is a text field: another provider is another (filtered) record, not a corruption
    if kind in ("text", "nan", "inf", "empty"):
        f[j] = {"text": "x1.5", "nan": "nan", "inf": "inf", "empty": ""}[kind]
        lines[i] = ",".join(f)
    elif kind == "drop_field":
        lines[i] = ",".join(f[:3])
    elif kind == "dup":
        lines.insert(i + 1, lines[i])
    else:
        k = USED[which + 1]
        lines[i], lines[k] = lines[k], lines[i]
    p = tmp_path / "log.txt"
    p.write_text("\n".join(lines) + "\n")
    log, err, warns = _read(p)
    if err is not None:
        assert str(p) in str(err)
        if kind in ("text", "drop_field"):
            assert f"row {i + 1}" in str(err) or f"line {i + 1}" in str(err), str(err)
        return
    if warns:
        return
    assert _same(log), f"{kind} at line {i + 1} field {j}: read silently with different numbers"


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cut_frac=st.floats(0.0, 1.0))
def test_truncated_log(tmp_path, cut_frac):
    text = LOG.read_text()
    first_data = text.index("\n" + LINES[USED[0]]) + 1
    cut = first_data + int(cut_frac * (len(text) - first_data - 1))
    p = tmp_path / "log.txt"
    p.write_text(text[:cut])
    log, err, warns = _read(p)
    if err is not None:
        assert str(p) in str(err)
        return
    # whatever was read must be the clean log's first rows (a cut last line never becomes a different number)
    n = len(log.imu)
    assert n <= len(CLEAN.imu)
    a = log.imu[S.GYRO + S.ACC].to_numpy(float)
    b = CLEAN.imu[S.GYRO + S.ACC].to_numpy(float)[:n]
    assert warns or np.allclose(a, b, rtol=1e-9, atol=0.0), f"cut at byte {cut}: IMU rows differ"


@pytest.mark.parametrize("content", ["", "# only a comment\n", "binary", "Fix,GPS,1,2\n"])
def test_empty_comment_only_binary_and_fix_only_logs(tmp_path, content):
    p = tmp_path / "log.txt"
    if content == "binary":
        p.write_bytes(bytes(range(256)) * 8)
    else:
        p.write_text(content)
    with pytest.raises(S.InputError) as info:
        A.read_gnsslogger(p)
    assert str(p) in str(info.value)


def test_missing_log_names_the_path(tmp_path):
    with pytest.raises((S.InputError, OSError), match="none.txt"):
        A.read_gnsslogger(tmp_path / "none.txt")


# --- IMU units (the reader validates with check_units=True) ----------------------------------------------------

#: synthesized sensor rows: enough for the unit statistics of fgnav.io.checks (MIN_ROWS_STATS = 100)
N_SENSOR_ROWS = 150
SENSOR_DT_NS = 10_000_000                               # 100 Hz
ATOL_ACC_MPS2 = 1e-6
SENSOR_KINDS = ("UncalAccel", "UncalGyro", "UncalMag", "Accel", "Gyro", "Mag")


def _log_with_imu(tmp_path, acc_scale: float = 1.0, gyro_scale: float = 1.0, seed: int = 5) -> tuple[Path, np.ndarray]:
    """The sample log with its sensor lines replaced by ``N_SENSOR_ROWS`` UncalGyro/UncalAccel pairs of a phone
    lying flat (gravity on +z, 0.1 rad/s yaw rate, small noise); accelerometer values × ``acc_scale`` and gyro
    values × ``gyro_scale`` (a wrong unit). Returns the path and the written specific force in m/s² (n, 3)."""
    rng = np.random.default_rng(seed)
    first = next(s.split(",") for s in LINES if s.startswith("UncalGyro,"))
    utc0_ms, e0_ns = int(first[1]), int(first[2])
    kept = [s for s in LINES if s.split(",")[0] not in SENSOR_KINDS]
    acc = np.array([0.05, -0.02, 9.81]) + 0.01 * rng.standard_normal((N_SENSOR_ROWS, 3))
    gyro = np.array([0.0, 0.0, 0.1]) + 0.002 * rng.standard_normal((N_SENSOR_ROWS, 3))
    rows = []
    for k in range(N_SENSOR_ROWS):
        e_ns = e0_ns + k * SENSOR_DT_NS
        g, a = gyro[k] * gyro_scale, acc[k] * acc_scale
        rows.append(f"UncalGyro,{utc0_ms + k * 10},{e_ns},{g[0]:.6f},{g[1]:.6f},{g[2]:.6f},0.0,0.0,0.0")
        rows.append(f"UncalAccel,{utc0_ms + k * 10 + 5},{e_ns + 5_000_000},{a[0]:.6f},{a[1]:.6f},{a[2]:.6f},"
                    f"0.0,0.0,0.0")
    p = tmp_path / "log.txt"
    p.write_text("\n".join(kept[:1] + rows + kept[1:]) + "\n")
    return p, acc


def test_imu_in_si_units_reads_without_a_unit_warning(tmp_path):
    p, acc = _log_with_imu(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error", S.InputWarning)
        log = A.read_gnsslogger(p)
    f = np.linalg.norm(log.imu[S.ACC].to_numpy(float), axis=1)
    # a rotation of the axes keeps the magnitude; interval means of two rows stay within the noise
    np.testing.assert_allclose(np.median(f), np.median(np.linalg.norm(acc, axis=1)), atol=0.01)


def test_accelerometer_in_g_is_converted_with_a_warning(tmp_path):
    p, acc = _log_with_imu(tmp_path, acc_scale=1.0 / STANDARD_GRAVITY_MPS2)
    with pytest.warns(S.InputWarning, match="accelerometer is in g"):
        log = A.read_gnsslogger(p)
    f = np.linalg.norm(log.imu[S.ACC].to_numpy(float), axis=1)
    np.testing.assert_allclose(np.median(f), np.median(np.linalg.norm(acc, axis=1)), atol=0.01)


def test_gyro_in_deg_per_s_is_an_error_naming_the_file_and_a_gyro_column(tmp_path):
    p, _ = _log_with_imu(tmp_path, gyro_scale=180.0 / np.pi)
    with pytest.raises(S.InputError, match="deg/s given as rad/s") as info:
        A.read_gnsslogger(p)
    assert str(p) in str(info.value)
    assert any(c in str(info.value) for c in S.GYRO)
