"""RTKLIB .pos reader on the two real files of data/ (rtklib_car RTK at 4 Hz, Nagoya SPP at 1 Hz)."""

from __future__ import annotations

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.frames import lla_to_ned
from fgnav.io.common import gps_seconds
from fgnav.io.rtklib import covariance_neu, read_rtklib_pos

ATOL_TIME_S = 1e-6                 # 1 µs: calendar -> GPS seconds


@pytest.fixture(scope="module")
def car(data):
    return read_rtklib_pos(data / "rtklib_car" / "gnss_1934_sf.pos")


@pytest.fixture(scope="module")
def spp(data):
    return read_rtklib_pos(data / "nagoya_urban" / "rover_1Hz_spp.pos")


def test_rtklib_car_counts_quality_and_time(car):
    # README: 2197 epochs, Q=1 fix 2189, Q=2 float 8; 4 Hz; starts 2025/07/08 19:34:18.499 GPST
    assert len(car) == 2197
    assert (car[S.QUALITY] == 1).sum() == 2189 and (car[S.QUALITY] == 2).sum() == 8
    assert np.median(np.diff(car[S.T])) == pytest.approx(0.25, abs=1e-6)
    # 2025-07-08 is a Tuesday of GPS week 2374: TOW = 2*86400 + 19*3600 + 34*60 + 18.499
    t_expected = gps_seconds(2374, 2 * 86400 + 19 * 3600 + 34 * 60 + 18.499)
    assert car[S.T].iloc[0] == pytest.approx(t_expected, abs=ATOL_TIME_S)
    assert car[S.NSAT].iloc[0] == 21


def test_rtklib_car_position_and_velocity_consistent(car):
    """RTK velocity (vn, ve, vu) matches the derivative of the RTK positions (north/east/up)."""
    lat = np.radians(car[S.LAT].to_numpy())
    ned = lla_to_ned(lat, np.radians(car[S.LON].to_numpy()), car[S.H].to_numpy(),
                     (lat[0], np.radians(car[S.LON].iloc[0]), car[S.H].iloc[0]))
    v_fd = np.gradient(ned, car[S.T].to_numpy(), axis=0) * np.array([1.0, 1.0, -1.0])
    v = car[S.VEL].to_numpy()
    assert np.abs(v[:, :2]).max() > 5.0              # the car drives
    assert np.sqrt(np.mean((v_fd - v) ** 2)) < 0.1   # m/s


def test_nagoya_spp_header_and_sigmas(spp):
    # README: 1107 epochs, Q=5 everywhere; header: obs start week 2323 553950.0 s
    assert len(spp) == 1107
    assert (spp[S.QUALITY] == 5).all()
    assert spp[S.T].iloc[0] == pytest.approx(gps_seconds(2323, 553950.0), abs=ATOL_TIME_S)
    row0 = spp.iloc[0]
    assert (row0["sigma_north_m"], row0["sigma_east_m"], row0["sigma_up_m"]) == (2.4722, 2.0416, 5.7511)
    assert (row0["sdne_m"], row0["sdeu_m"], row0["sdun_m"]) == (1.1704, -1.5828, -1.9013)


def test_covariance_from_signed_roots(spp):
    P = covariance_neu(spp)
    assert P[0, 0, 1] == pytest.approx(1.1704 * 1.1704)
    assert P[0, 1, 2] == pytest.approx(-1.5828 * 1.5828)
    assert P[0, 0, 2] == pytest.approx(-1.9013 * 1.9013)
    # a covariance matrix: symmetric positive definite on every epoch
    np.testing.assert_allclose(P, np.swapaxes(P, 1, 2))
    assert np.linalg.eigvalsh(P).min() > 0
    Pv = covariance_neu(spp, velocity=True)
    assert np.linalg.eigvalsh(Pv).min() > 0


def _copy_lines(src, dst, edit):
    lines = src.read_text().splitlines()
    lines = edit(lines)
    dst.write_text("\n".join(lines) + "\n")
    return lines


def test_corrupted_value_names_file_column_row(data, tmp_path):
    src = data / "nagoya_urban" / "rover_1Hz_spp.pos"
    n_header = sum(1 for ln in src.read_text().splitlines() if ln.startswith("%"))
    bad = tmp_path / "bad.pos"

    def edit(lines):
        f = lines[n_header + 10].split()
        f[4] = "4O.2"          # letter O instead of zero in the height
        lines[n_header + 10] = " ".join(f)
        return lines

    _copy_lines(src, bad, edit)
    with pytest.raises(S.InputError, match=rf"bad\.pos, column 'h_m', row {n_header + 10}: non-numeric"):
        read_rtklib_pos(bad)


def test_truncated_file_names_last_row(data, tmp_path):
    src = data / "rtklib_car" / "gnss_1934_sf.pos"
    bad = tmp_path / "cut.pos"
    lines = _copy_lines(src, bad, lambda ls: ls[:-1] + [ls[-1][:60]])
    with pytest.raises(S.InputError, match=rf"cut\.pos.*row {len(lines) - 1}"):
        read_rtklib_pos(bad)


def test_bad_date_and_time_going_backwards(data, tmp_path):
    src = data / "rtklib_car" / "gnss_1934_sf.pos"
    bad = tmp_path / "date.pos"

    def edit_date(ls):
        ls[5] = ls[5].replace("19:34:19", "19:3x:19", 1)
        return ls

    _copy_lines(src, bad, edit_date)
    with pytest.raises(S.InputError, match=r"date\.pos, column 'time', row 5: cannot parse"):
        read_rtklib_pos(bad)

    back = tmp_path / "back.pos"

    def swap(ls):
        ls[7], ls[8] = ls[8], ls[7]
        return ls

    _copy_lines(src, back, swap)
    with pytest.raises(S.InputError, match=r"back\.pos, column 't_s', row 8: time goes backwards"):
        read_rtklib_pos(back)


def test_week_tow_time_format(tmp_path):
    """RTKLIB's 'GPST' week/TOW output variant."""
    p = tmp_path / "wt.pos"
    p.write_text("% program : test\n"
                 "%  GPST          latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  "
                 "sdne(m)  sdeu(m)  sdun(m) age(s)  ratio\n"
                 "2323 553950.000   35.165318215  136.881460576    40.2116   5  30   2.4722   2.0416   5.7511"
                 "   1.1704  -1.5828  -1.9013   0.00    0.0\n"
                 "2323 553951.000   35.165318721  136.881460600    40.0539   5  30   2.4720   2.0415   5.7511"
                 "   1.1703  -1.5824  -1.9008   0.00    0.0\n")
    df = read_rtklib_pos(p)
    np.testing.assert_allclose(df[S.T], gps_seconds(2323, [553950.0, 553951.0]), atol=ATOL_TIME_S)
    assert "vel_north_mps" not in df


def test_xyz_solution_is_rejected(tmp_path):
    p = tmp_path / "xyz.pos"
    p.write_text("%  GPST                      x-ecef(m)      y-ecef(m)      z-ecef(m)   Q  ns\n"
                 "2024/07/20 09:52:30.000  -3810234.4  3567867.7  3652897.9   5  30\n")
    with pytest.raises(S.InputError, match="latitude/longitude/height in degrees"):
        read_rtklib_pos(p)
