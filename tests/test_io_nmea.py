"""NMEA reader (GGA/RMC/GST/VTG via pynmea2) on a realistic log: the Boulder car RTK track (data/rtklib_car) written
as the NMEA a u-blox receiver sends (UTC times, latitude in ddmm.mmmmmmm, altitude above a geoid + separation), then
read back against the track; and a ``kind = "files"`` config (NMEA + the IMU CSV) run end to end."""

from __future__ import annotations

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.config import load_config
from fgnav.examples import write_nmea
from fgnav.io.nmea import read_nmea
from fgnav.io.rtklib import read_rtklib_pos
from fgnav.pipeline import run

#: 7 decimals of arc minutes: 1e-7 / 60 deg [deg]
ATOL_LATLON_DEG = 2e-9
#: NMEA altitude has 3 decimals here [m]
ATOL_H_M = 1e-3
#: horizontal RMS of a 3-minute EKF run on the NMEA fixes against the RTK track [m]
MAX_HORIZONTAL_RMS_M = 0.5


@pytest.fixture(scope="module")
def track(data):
    return read_rtklib_pos(data / "rtklib_car" / "gnss_1934_sf.pos")


def test_fixes_equal_the_track(track, tmp_path):
    p = write_nmea(track.iloc[:400], tmp_path / "log.nmea")
    fixes = S.validate_gnss(read_nmea(p), str(p))
    ref = track.iloc[:400]
    np.testing.assert_allclose(fixes[S.T], ref[S.T], atol=1e-6)
    np.testing.assert_allclose(fixes[S.LAT], ref[S.LAT], rtol=0, atol=ATOL_LATLON_DEG)
    np.testing.assert_allclose(fixes[S.LON], ref[S.LON], rtol=0, atol=ATOL_LATLON_DEG)
    np.testing.assert_allclose(fixes[S.H], ref[S.H], atol=ATOL_H_M)
    np.testing.assert_allclose(fixes[S.POS_SIGMA].to_numpy(), ref[S.POS_SIGMA].to_numpy(), atol=1e-3)
    # RMC speed over ground against the track's horizontal speed
    np.testing.assert_allclose(fixes[S.SPEED], np.hypot(ref[S.VEL[0]], ref[S.VEL[1]]), atol=1e-3)


def test_without_rmc_the_date_must_be_stated(track, tmp_path):
    p = write_nmea(track.iloc[:20], tmp_path / "nodate.nmea", with_rmc=False)
    with pytest.raises(S.InputError, match="state the UTC date"):
        read_nmea(p)
    fixes = read_nmea(p, date="2025-07-08")
    np.testing.assert_allclose(fixes[S.T], track[S.T].iloc[:20], atol=1e-6)


def test_a_bad_checksum_names_file_and_line(track, tmp_path):
    p = write_nmea(track.iloc[:5], tmp_path / "bad.nmea")
    lines = p.read_text().splitlines()
    lines[4] = lines[4][:-2] + ("00" if not lines[4].endswith("00") else "11")
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(S.InputError, match=r"bad\.nmea.*row 4"):
        read_nmea(p)


@pytest.mark.slow
def test_nmea_and_csv_imu_config_runs_end_to_end(track, tmp_path, data):
    """No GST in the log: the stated sigmas are used; the run follows the RTK track within 0.5 m."""
    write_nmea(track, tmp_path / "drive.nmea", with_gst=False)
    cfg_text = (data.parent / "configs" / "rtklib-car-files.toml").read_text()
    cfg_text = cfg_text.replace('path = "../data/rtklib_car/imu_1934_gpst.csv"',
                                f'path = "{(data / "rtklib_car" / "imu_1934_gpst.csv").as_posix()}"')
    cfg_text = cfg_text.replace('''[dataset.gnss]
path = "../data/rtklib_car/gnss_1934_sf.pos"
format = "rtklib-pos"''', '''[dataset.gnss]
path = "drive.nmea"
format = "nmea"
sigma_h_m = 0.02
sigma_v_m = 0.04''')
    cfg_text = cfg_text.replace('path = "../data/rtklib_car/gnss_1934_sf.pos"',
                                f'path = "{(data / "rtklib_car" / "gnss_1934_sf.pos").as_posix()}"')
    cfg_text = cfg_text.replace('\nkind = "files"\n', '\nkind = "files"\nt_end_s = 180.0\n')
    (tmp_path / "nmea.toml").write_text(cfg_text)
    cfg = load_config(tmp_path / "nmea.toml")
    assert cfg.dataset.gnss["format"] == "nmea"
    res = run(cfg, out_dir=None, progress=False, figures=False)
    assert res.solution.info["reinitialisations"] == 0
    assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] < MAX_HORIZONTAL_RMS_M
