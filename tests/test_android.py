"""Android reader: the hand-written GnssLogger log (tests/data/android/gnss_log_small.txt) and a CSV bundle.

The log follows the published GnssLogger format (header ``# Record,field,...`` lines, then data lines).
Its values were written by hand so that every parsed figure can be checked on paper:

- Fix (GPS provider) at 1 Hz, UnixTimeMillis 1663164600000 + 1000 k, elapsedRealtimeNanos 65970 s + k s,
  latitude 35 + 0.00009 k deg, longitude 139 deg, altitude 50 m, speed 9.98 m/s, accuracy 3.5 m, bearing 0.5 deg;
  one FLP fix (dropped by default); a Raw record without ChipsetElapsedRealtimeNanos (so the clock comes from
  the fixes): GPS = UTC + 18 s in 2022, offset = 1347199818 s - 65970 s = 1347133848 s.
- UncalGyro at 10 Hz from 65971.0 s: (0.01, 0.02, 0.1) rad/s; Gyro (calibrated) lines carry (0, 0, 0.09) and must
  be ignored. UncalAccel 5 ms after each gyro sample: x = 0.5 + (elapsed - 65971 s) m/s², y = 0.2, z = 9.81.
  UncalMag at 5 Hz: (20, -5, -40) µT.
"""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.io import android as A

LOG = Path(__file__).parent / "data" / "android" / "gnss_log_small.txt"
OFFSET_S = 1347133848.0
ATOL_T_S = 1e-6  # 1 µs: float64 GPS seconds near 1.35e9 s resolve ~0.2 µs
ATOL_VAL = 1e-9


def test_gps_time_conversion():
    # 2022-09-14: 18 leap seconds; 2016-06-01: 17
    assert A.unix_ms_to_gps_s(1663164600000) == pytest.approx(1663164600 - 315964800 + 18)
    assert A.gps_minus_utc_s(1464739200.0) == 17
    assert A.gps_minus_utc_s(315964800.0) == 0


def test_reads_hand_written_log():
    log = A.read_gnsslogger(LOG)
    assert log.sensors_used == {"gyro": "UncalGyro", "accel": "UncalAccel", "mag": "UncalMag"}
    assert log.clock.source == "fix"
    assert log.clock.offset_s == pytest.approx(OFFSET_S, abs=ATOL_T_S)
    fx = log.fixes
    assert len(fx) == 5 and set(fx["provider"]) == {"GPS"}
    np.testing.assert_allclose(fx[S.T], 1663164600 - 315964800 + 18 + np.arange(5), atol=ATOL_T_S)
    np.testing.assert_allclose(fx[S.LAT], 35.0 + 0.00009 * np.arange(5), atol=1e-12)
    np.testing.assert_allclose(fx[S.LON], 139.0)
    np.testing.assert_allclose(fx[S.H], 50.0)
    np.testing.assert_allclose(fx[[S.SPEED, S.HACC, S.COURSE]].to_numpy(), [[9.98, 3.5, 0.5]] * 5)
    np.testing.assert_allclose(fx["sigma_speed_mps"], 0.3)
    np.testing.assert_allclose(fx["vert_acc_m"], 5.0)

    imu = log.imu
    # gyro samples at 65971.0 .. 65972.1 s; the first lies before the first accel sample (65971.005 s) and is
    # dropped, the next one is used up by the interval mean: rows at k = 2..11
    k = np.arange(2, 12)
    np.testing.assert_allclose(imu[S.T], OFFSET_S + 65971.0 + 0.1 * k, atol=ATOL_T_S)
    # phone (x right, y top, z out of screen) -> FRD = (y, x, -z)
    np.testing.assert_allclose(imu[S.GYRO].to_numpy(), [[0.02, 0.01, -0.1]] * k.size, atol=ATOL_VAL)
    # accel x_phone at gyro stamp k is 0.5 + 0.1 k (linear interpolation); interval mean 0.45 + 0.1 k -> body y
    np.testing.assert_allclose(imu["acc_y_mps2"], 0.45 + 0.1 * k, atol=1e-9)
    np.testing.assert_allclose(imu["acc_x_mps2"], 0.2, atol=ATOL_VAL)
    np.testing.assert_allclose(imu["acc_z_mps2"], -9.81, atol=ATOL_VAL)
    np.testing.assert_allclose(imu[S.MAG].to_numpy(), [[-5.0, 20.0, 40.0]] * k.size, atol=ATOL_VAL)
    S.validate_imu(imu)
    # the GNSS stream in schema form: heading north at the reported bearing
    g = log.gnss
    assert g is not None and len(g) == 5
    np.testing.assert_allclose(g[S.VEL[0]], 9.98 * np.cos(np.deg2rad(0.5)), atol=1e-9)
    np.testing.assert_allclose(g[S.POS_SIGMA[2]], 5.0)  # reported vertical accuracy wins over 2 × hacc


def test_calibrated_records_and_mounting_override():
    R = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])  # phone x forward, face down
    log = A.read_gnsslogger(LOG, prefer_uncal=False, R_b_phone=R)
    assert log.sensors_used["gyro"] == "Gyro" and log.sensors_used["accel"] == "Accel"
    np.testing.assert_allclose(log.imu[S.GYRO].to_numpy(), [[0.0, 0.0, -0.09]] * len(log.imu), atol=ATOL_VAL)
    with pytest.raises(ValueError, match="proper rotation"):
        A.read_gnsslogger(LOG, R_b_phone=np.diag([1.0, 1.0, -1.0]))


def _corrupt(tmp_path, old, new):
    text = LOG.read_text()
    assert old in text
    p = tmp_path / "corrupt.txt"
    p.write_text(text.replace(old, new, 1))
    line = text[: text.index(old)].count("\n") + 1
    return p, line


def test_corrupted_value_raises_input_error(tmp_path):
    p, line = _corrupt(tmp_path, "UncalAccel,1663164601305,65971305000000,0.805,",
                       "UncalAccel,1663164601305,65971305000000,0.8o5,")
    with pytest.raises(S.InputError, match=rf"corrupt\.txt.*UncalAccelXMps2.*row {line}"):
        A.read_gnsslogger(p)


def test_truncated_line_raises_input_error(tmp_path):
    p, line = _corrupt(tmp_path, "UncalGyro,1663164601500,65971500000000,0.01,0.02,0.1,0.0,0.0,0.0",
                       "UncalGyro,1663164601500,65971500000000,0.01")
    with pytest.raises(S.InputError, match=rf"UncalGyroYRadPerSec.*row {line}.*fields"):
        A.read_gnsslogger(p)


def test_bad_fix_raises_input_error(tmp_path):
    p, line = _corrupt(tmp_path, "Fix,GPS,35.0001800000,", "Fix,GPS,95.0001800000,")
    with pytest.raises(S.InputError, match=rf"LatitudeDegrees.*row {line}"):
        A.read_gnsslogger(p)


def test_csv_bundle(tmp_path):
    n = 50
    e = 1_000_000_000 + np.arange(n) * 40_000_000  # 25 Hz
    for name, vals in (("gyro", (0.01, 0.02, 0.1)), ("accel", (0.0, 0.0, 9.81)), ("mag", (20.0, -5.0, -40.0))):
        pd.DataFrame({"elapsed_ns": e, "x": vals[0], "y": vals[1], "z": vals[2]}).to_csv(tmp_path / f"{name}.csv",
                                                                                        index=False)
    tg = 1347199818.0 + np.arange(3)
    pd.DataFrame({S.T: tg, "elapsed_ns": 1_000_000_000 + np.arange(3) * 1_000_000_000,
                  S.LAT: 35.0 + 0.00009 * np.arange(3), S.LON: 139.0, S.H: 50.0, S.HACC: 3.5,
                  S.SPEED: 9.98}).to_csv(tmp_path / "gnss.csv", index=False)
    log = A.read_phone_csv_bundle(tmp_path)
    assert log.clock.offset_s == pytest.approx(1347199818.0 - 1.0, abs=ATOL_T_S)
    np.testing.assert_allclose(log.imu[S.T], 1347199818.0 + 0.04 * np.arange(1, n), atol=ATOL_T_S)
    np.testing.assert_allclose(log.imu[S.ACC].to_numpy(), [[0.0, 0.0, -9.81]] * (n - 1), atol=ATOL_VAL)
    assert log.gnss is not None and len(log.gnss) == 3
    (tmp_path / "gyro.csv").write_text("elapsed_ns,x,y,z\n1000000000,0.1,abc,0.2\n")
    with pytest.raises(S.InputError, match=r"gyro\.csv.*column 'y'.*row 0"):
        A.read_phone_csv_bundle(tmp_path)


def test_raw_records_give_the_clock_when_linked(tmp_path):
    # GPS time of a Raw record = TimeNanos - (FullBiasNanos + BiasNanos) = 65969 s + 1347133848 s - 0.25 ns;
    # a ChipsetElapsedRealtimeNanos 2 ms earlier than TimeNanos makes the offset 1347133848.002 s
    p, _ = _corrupt(tmp_path, ",C,\n", ",C,65968998000000\n")
    log = A.read_gnsslogger(p)
    assert log.clock.source == "raw"
    assert log.clock.offset_s == pytest.approx(OFFSET_S + 0.002, abs=ATOL_T_S)
