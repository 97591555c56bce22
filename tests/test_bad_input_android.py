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
