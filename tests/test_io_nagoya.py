"""Nagoya POS LV reference reader and the SPP fixes against it (data/nagoya_urban, MIT)."""

from __future__ import annotations

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.frames import lla_to_ecef, lla_to_ned
from fgnav.io.common import gps_seconds
from fgnav.io.nagoya import read_base_position, read_nagoya_fixes, read_nagoya_reference

# README figures (fix minus reference, interpolated at fix times): horizontal RMS 9.8 m, median 1.9 m,
# 95th percentile 13.9 m, vertical RMS 17.7 m; reproduced to the README's last digit
ATOL_README_M = 0.05
ATOL_ECEF_M = 0.01           # the file's lat/lon (8 decimals) and ECEF columns agree to ~1 mm


@pytest.fixture(scope="module")
def nagoya(data):
    d = data / "nagoya_urban"
    return read_nagoya_reference(d / "reference.csv"), read_nagoya_fixes(d / "rover_1Hz_spp.pos"), d


def test_reference_rows_time_and_columns(nagoya):
    ref, _, _ = nagoya
    assert len(ref) == 5701
    assert ref[S.T].iloc[0] == pytest.approx(gps_seconds(2323, 553950.0))
    assert ref[S.T].iloc[-1] == pytest.approx(gps_seconds(2323, 555090.0))
    assert np.median(np.diff(ref[S.T])) == pytest.approx(0.2, abs=1e-6)
    assert set(S.TRUTH_REQUIRED + S.VEL + S.ATT) <= set(ref.columns)
    assert ref["heading_deg"].between(0.0, 360.0, inclusive="left").all()


def test_reference_lla_matches_its_ecef(nagoya):
    ref, _, _ = nagoya
    ecef = lla_to_ecef(np.radians(ref[S.LAT]), np.radians(ref[S.LON]), ref[S.H].to_numpy())
    np.testing.assert_allclose(ecef, ref[["x_ecef_m", "y_ecef_m", "z_ecef_m"]].to_numpy(), atol=ATOL_ECEF_M)


def _ned(df, origin):
    return lla_to_ned(np.radians(df[S.LAT]), np.radians(df[S.LON]), df[S.H].to_numpy(), origin)


def test_reference_velocity_and_heading_consistent(nagoya):
    """ENU velocity mapped to our NEU columns = d(position)/dt; heading ≈ course when driving."""
    ref, _, _ = nagoya
    origin = (np.radians(ref[S.LAT].iloc[0]), np.radians(ref[S.LON].iloc[0]), ref[S.H].iloc[0])
    ned = _ned(ref, origin)
    v_fd = np.gradient(ned, ref[S.T].to_numpy(), axis=0) * np.array([1.0, 1.0, -1.0])
    assert np.sqrt(np.mean((v_fd - ref[S.VEL].to_numpy()) ** 2)) < 0.1
    vn, ve = ref["vel_north_mps"].to_numpy(), ref["vel_east_mps"].to_numpy()
    moving = np.hypot(vn, ve) > 3.0
    course = np.degrees(np.arctan2(ve, vn))
    d = (course - ref["heading_deg"].to_numpy() + 180.0) % 360.0 - 180.0
    assert abs(np.median(d[moving])) < 2.0


def test_spp_fixes_against_reference_reproduce_readme(nagoya):
    ref, fix, _ = nagoya
    tt = ref[S.T].to_numpy()
    fix = fix.loc[(fix[S.T] >= tt[0]) & (fix[S.T] <= tt[-1])]
    origin = (np.radians(ref[S.LAT].iloc[0]), np.radians(ref[S.LON].iloc[0]), ref[S.H].iloc[0])
    ned_r = _ned(ref, origin)
    ned_ri = np.column_stack([np.interp(fix[S.T], tt, ned_r[:, k]) for k in range(3)])
    d = _ned(fix, origin) - ned_ri
    horiz = np.hypot(d[:, 0], d[:, 1])
    assert np.sqrt(np.mean(horiz**2)) == pytest.approx(9.8, abs=ATOL_README_M)
    assert np.median(horiz) == pytest.approx(1.9, abs=ATOL_README_M)
    assert np.percentile(horiz, 95) == pytest.approx(13.9, abs=ATOL_README_M)
    assert np.sqrt(np.mean(d[:, 2] ** 2)) == pytest.approx(17.7, abs=ATOL_README_M)
    gaps = np.diff(fix[S.T].to_numpy())
    assert np.count_nonzero(gaps > 1.5) == 6 and gaps.max() == pytest.approx(17.0)


def test_base_position(nagoya):
    _, _, d = nagoya
    base = read_base_position(d / "base_position.txt")
    ecef = lla_to_ecef(np.radians(base["lat_deg"]), np.radians(base["lon_deg"]), base["h_m"])
    np.testing.assert_allclose(ecef, base["ecef_m"], atol=0.01)


def test_corrupted_reference_names_file_column_row(nagoya, tmp_path):
    _, _, d = nagoya
    lines = (d / "reference.csv").read_text().splitlines()
    f = lines[100].split(",")
    f[10] = " nan"
    lines[100] = ",".join(f)
    bad = tmp_path / "reference.csv"
    bad.write_text("\n".join(lines) + "\n")
    with pytest.raises(S.InputError, match=r"reference\.csv, column 'Heading \(deg\)', row 100: NaN"):
        read_nagoya_reference(bad)
    dup = tmp_path / "dup.csv"
    lines = (d / "reference.csv").read_text().splitlines()
    lines[51] = lines[50]
    dup.write_text("\n".join(lines) + "\n")
    with pytest.raises(S.InputError, match=r"dup\.csv, column 't_s', row 51: duplicate time"):
        read_nagoya_reference(dup)
