"""KF-GINS / awesome-gins text formats: layouts on hand-written lines, write -> read round trips to 1e-9."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.io import kfgins
from fgnav.io.common import gps_seconds

ATOL_ROUND_TRIP = 1e-9
WEEK = 2323


def _imu_frame(rng, n=2000, t0=gps_seconds(WEEK, 604795.0), rate_hz=200.0):
    """10 s of IMU rates crossing a week boundary (5 s after the start), with one lost sample."""
    t = t0 + np.arange(n) / rate_hz
    t = np.delete(t, 777)
    df = pd.DataFrame({S.T: t})
    for c, scale in zip(S.GYRO + S.ACC, [0.1, 0.1, 0.5, 1.0, 1.0, 10.0]):
        df[c] = scale * rng.standard_normal(t.size)
    return df


def test_imu_layout_on_hand_written_lines(tmp_path):
    p = tmp_path / "imu.txt"
    # sow, dθ xyz [rad], dv xyz [m/s]; 100 Hz; the first row uses the nominal interval
    p.write_text("1000.00 1e-4 2e-4 -3e-4 0.01 0.02 -0.0981 5.0\n"   # an 8th (odometer) column is ignored
                 "1000.01 2e-4 0 0 0.02 0 -0.0981 5.0\n"
                 "1000.02 2e-4 0 0 0.02 0 -0.0981 5.0\n"
                 "1000.03 2e-4 0 0 0.02 0 -0.0981 5.0\n"
                 "1000.05 1e-4 0 0 0.01 0 -0.0981 5.0\n")
    with pytest.warns(S.InputWarning, match="1 gap"):
        imu = kfgins.read_kfgins_imu(p, week=WEEK, rate_hz=100.0)
    np.testing.assert_allclose(imu[S.T], gps_seconds(WEEK, [1000.0, 1000.01, 1000.02, 1000.03, 1000.05]),
                               atol=1e-6)
    np.testing.assert_allclose(imu.loc[0, S.GYRO].to_numpy(float), [0.01, 0.02, -0.03], atol=1e-12)
    np.testing.assert_allclose(imu.loc[0, S.ACC].to_numpy(float), [1.0, 2.0, -9.81], atol=1e-12)
    np.testing.assert_allclose(imu.loc[1, "gyro_x_radps"], 0.02, atol=1e-9)
    np.testing.assert_allclose(imu.loc[1:3, "acc_x_mps2"], 2.0, atol=1e-9)
    # the last row follows a 0.02 s gap (> 1.5 × the median Δt): its increment spans its own 0.02 s (KF-GINS)
    np.testing.assert_allclose(imu.loc[4, "acc_x_mps2"], 0.5, atol=1e-9)


def test_imu_increment_uses_its_own_interval(tmp_path):
    """A 9 ms record among 6 ms ones holds 9 ms of rotation: read with the nominal 6 ms it would be 1.5× too big."""
    sow = 2000.0 + np.cumsum(np.r_[0.0, [0.006] * 9, 0.009, [0.006] * 9])
    rate = np.array([0.1, -0.2, 0.3, 0.5, -0.4, -9.8])           # rad/s, m/s² held constant
    dt = np.r_[0.006, np.diff(sow)]
    p = tmp_path / "imu.txt"
    np.savetxt(p, np.column_stack([sow, rate * dt[:, None]]), fmt="%.17g")
    imu = kfgins.read_kfgins_imu(p, week=WEEK, rate_hz=1 / 0.006)
    np.testing.assert_allclose(imu[S.GYRO + S.ACC].to_numpy(), np.tile(rate, (sow.size, 1)), rtol=1e-9)


def test_imu_round_trip(tmp_path):
    rng = np.random.default_rng(20240720)
    imu = _imu_frame(rng)
    p = tmp_path / "imu.txt"
    with pytest.warns(S.InputWarning, match="gap"):
        week = kfgins.write_kfgins_imu(p, imu)
        back = kfgins.read_kfgins_imu(p, week=week)
    assert week == WEEK
    np.testing.assert_allclose(back[S.T], imu[S.T], rtol=0, atol=ATOL_ROUND_TRIP)
    np.testing.assert_allclose(back[S.GYRO + S.ACC].to_numpy(), imu[S.GYRO + S.ACC].to_numpy(), rtol=0,
                               atol=ATOL_ROUND_TRIP)
    # seconds of week continue past 604800 instead of wrapping (KF-GINS time stays monotonic)
    sow = np.loadtxt(p, usecols=0)
    assert sow[-1] > 604800.0 and np.all(np.diff(sow) > 0)


def _gnss_frame(rng, n=50, velocity=True):
    t = gps_seconds(WEEK, 553950.0 + np.arange(n))
    df = pd.DataFrame({S.T: t, S.LAT: 35.0 + 1e-5 * rng.standard_normal(n), S.LON: 136.9 + 1e-5 * rng.random(n),
                       S.H: 40.0 + rng.standard_normal(n)})
    for c in S.POS_SIGMA:
        df[c] = 0.5 + rng.random(n)
    if velocity:
        for c in S.VEL:
            df[c] = rng.standard_normal(n)
        for c in S.VEL_SIGMA:
            df[c] = 0.05 + rng.random(n)
    return df


@pytest.mark.parametrize("velocity", [False, True])
def test_gnss_round_trip_7_and_13_columns(tmp_path, velocity):
    rng = np.random.default_rng(7 if not velocity else 13)
    g = _gnss_frame(rng, velocity=velocity)
    p = tmp_path / "gnss.txt"
    week = kfgins.write_kfgins_gnss(p, g)
    assert np.loadtxt(p).shape[1] == (13 if velocity else 7)
    back = kfgins.read_kfgins_gnss(p, week)
    cols = [S.T, S.LAT, S.LON, S.H, *S.POS_SIGMA] + (S.VEL + S.VEL_SIGMA if velocity else [])
    np.testing.assert_allclose(back[cols].to_numpy(), g[cols].to_numpy(), rtol=0, atol=ATOL_ROUND_TRIP)


def test_gnss_13_column_layout(tmp_path):
    p = tmp_path / "gnss13.txt"
    # sow lat lon h vN vE vD σN σE σD σvN σvE σvD
    p.write_text("100 30.5 114.3 20.0 1.0 2.0 3.0 0.1 0.2 0.3 0.01 0.02 0.03\n")
    g = kfgins.read_kfgins_gnss(p, WEEK)
    np.testing.assert_allclose(g.loc[0, S.VEL].to_numpy(float), [1.0, 2.0, -3.0])
    np.testing.assert_allclose(g.loc[0, S.POS_SIGMA].to_numpy(float), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(g.loc[0, S.VEL_SIGMA].to_numpy(float), [0.01, 0.02, 0.03])


def test_nav_round_trip_and_layout(tmp_path):
    rng = np.random.default_rng(11)
    n = 100
    t = gps_seconds(WEEK, 604790.0 + 0.2 * np.arange(n))       # crosses a week boundary
    truth = pd.DataFrame({S.T: t, S.LAT: 30.5 + 1e-4 * rng.random(n), S.LON: 114.3 + 1e-4 * rng.random(n),
                          S.H: 20.0 + rng.random(n)})
    for c in S.VEL:
        truth[c] = rng.standard_normal(n)
    truth["roll_deg"] = rng.uniform(-5, 5, n)
    truth["pitch_deg"] = rng.uniform(-5, 5, n)
    truth["heading_deg"] = rng.uniform(0.0, 360.0, n)
    p = tmp_path / "truth.nav"
    kfgins.write_kfgins_nav(p, truth)
    raw = np.loadtxt(p)
    assert raw.shape == (n, 11)
    assert set(raw[:, 0]) == {WEEK, WEEK + 1}
    np.testing.assert_allclose(raw[:, 7], -truth["vel_up_mps"], atol=1e-12)      # column 8 is vD
    assert np.all(raw[:, 10] <= 180.0) and np.all(raw[:, 10] > -180.0)
    back = kfgins.read_kfgins_nav(p)
    np.testing.assert_allclose(back[truth.columns].to_numpy(), truth.to_numpy(), rtol=0, atol=ATOL_ROUND_TRIP)


def test_bad_inputs_name_file_column_row(tmp_path):
    p = tmp_path / "imu6.txt"
    p.write_text("1 0 0 0 0 0\n2 0 0 0 0 0\n")
    with pytest.raises(S.InputError, match=r"imu6\.txt.*at least 7 columns"):
        kfgins.read_kfgins_imu(p, WEEK)
    q = tmp_path / "imu_bad.txt"
    q.write_text("1 0 0 0 0 0 -0.1\n2 0 0 x 0 0 -0.1\n3 0 0 0 0 0 -0.1\n")
    with pytest.raises(S.InputError, match=r"imu_bad\.txt, column 'col3', row 1: non-numeric"):
        kfgins.read_kfgins_imu(q, WEEK)
    r = tmp_path / "gnss_ragged.txt"
    r.write_text("1 30 114 20 1 1 2\n2 30 114 20 1 1 2 9\n")
    with pytest.raises(S.InputError, match=r"gnss_ragged\.txt.*row 1"):
        kfgins.read_kfgins_gnss(r, WEEK)
    s = tmp_path / "back.nav"
    s.write_text("2323 10 30 114 20 0 0 0 0 0 0\n2323 9 30 114 20 0 0 0 0 0 0\n")
    with pytest.raises(S.InputError, match=r"back\.nav, column 't_s', row 1: time goes backwards"):
        kfgins.read_kfgins_nav(s)
    z = tmp_path / "zero_sigma.txt"
    z.write_text("1 30 114 20 1 0 2\n")
    with pytest.raises(S.InputError, match=r"zero_sigma\.txt, column 'sigma_east_m', row 0"):
        kfgins.read_kfgins_gnss(z, WEEK)


def test_nav_fixed_decimals_on_hand_checked_values(tmp_path):
    """The .nav writer's fixed decimals (NAV_DECIMALS) on values whose text is known: a carry into the integer
    part, negatives, a value rounding to zero (no -0), the seconds of week to 1 ns."""
    t = gps_seconds(WEEK, np.array([0.0, 345724.0050001144]))
    truth = pd.DataFrame({S.T: t, S.LAT: [-0.9999999999995, 30.5], S.LON: [114.3, -0.0000000000004],
                          S.H: [0.9999999995001, -12.5], "vel_north_mps": [-1e-10, 1.0], "vel_east_mps": [2.0, 0.0],
                          "vel_up_mps": [0.25, -0.0], "roll_deg": [0.0, -180.0], "pitch_deg": [89.9999999996, 0.0],
                          "heading_deg": [359.9999999999, 180.0]})
    p = tmp_path / "hand.nav"
    kfgins.write_kfgins_nav(p, truth)
    rows = [ln.split() for ln in p.read_text().splitlines()]
    assert rows[0] == [str(WEEK), "0", "-1", "114.3", "1", "0", "2", "-0.25", "0", "90", "0"]
    assert rows[1] == [str(WEEK), "345724.005000114", "30.5", "0", "-12.5", "1", "0", "0", "-180", "0", "180"]
