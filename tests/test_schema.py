"""Schema validation: errors name the file, the column and the row; gaps are reported."""

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S


def _imu(n=10, dt=0.01):
    t = 100.0 + dt * np.arange(1, n + 1)
    d = {S.T: t}
    for c in S.GYRO:
        d[c] = np.zeros(n)
    for c in S.ACC:
        d[c] = np.zeros(n)
    d[S.ACC[2]] = -9.8
    return pd.DataFrame(d)


def _gnss(n=5):
    return pd.DataFrame({S.T: np.arange(n, dtype=float), S.LAT: 45.0, S.LON: 7.0, S.H: 100.0,
                         S.POS_SIGMA[0]: 1.0, S.POS_SIGMA[1]: 1.0, S.POS_SIGMA[2]: 2.0})


def test_valid_imu_passes():
    out = S.validate_imu(_imu(), source="imu.csv")
    assert list(out.columns)[:7] == S.IMU_REQUIRED


def test_missing_column():
    df = _imu().drop(columns=[S.GYRO[1]])
    with pytest.raises(S.InputError, match=r"file imu.csv, column 'gyro_y_radps': missing column"):
        S.validate_imu(df, source="imu.csv")


def test_non_numeric_value_names_row():
    df = _imu().astype({S.ACC[0]: object})
    df.loc[4, S.ACC[0]] = "abc"
    with pytest.raises(S.InputError, match=r"imu.csv, column 'acc_x_mps2', row 5: non-numeric value 'abc'"):
        S.validate_imu(df, source="imu.csv", row_offset=1)


@pytest.mark.parametrize("value, word", [(np.nan, "NaN"), (np.inf, "infinite")])
def test_nan_and_inf(value, word):
    df = _imu()
    df.loc[3, S.GYRO[2]] = value
    with pytest.raises(S.InputError, match=rf"column 'gyro_z_radps', row 3: {word}"):
        S.validate_imu(df, source="x")


def test_duplicate_and_backwards_time():
    df = _imu()
    df.loc[6, S.T] = df.loc[5, S.T]
    with pytest.raises(S.InputError, match=r"column 't_s', row 6: duplicate time stamp"):
        S.validate_imu(df, source="x")
    df = _imu()
    df.loc[6, S.T] = df.loc[4, S.T] - 1.0
    with pytest.raises(S.InputError, match=r"column 't_s', row 6: time goes backwards"):
        S.validate_imu(df, source="x")


def test_empty_stream():
    with pytest.raises(S.InputError, match="no data rows"):
        S.validate_imu(_imu().iloc[:0], source="x")


def test_gap_is_reported():
    df = _imu(50)
    df.loc[30:, S.T] += 0.5
    with pytest.warns(S.InputWarning, match=r"1 gap\(s\).*longest 0.510 s.*row 30"):
        S.validate_imu(df, source="x")
    gaps = S.imu_gaps(df)
    assert len(gaps) == 1 and gaps[0].row == 30 and gaps[0].length_s == pytest.approx(0.51)


@pytest.mark.parametrize("value", [0.0, -1.0])
def test_gnss_sigma_must_be_positive(value):
    df = _gnss()
    df.loc[2, S.POS_SIGMA[2]] = value
    with pytest.raises(S.InputError, match=r"column 'sigma_up_m', row 2: standard deviation must be > 0"):
        S.validate_gnss(df, source="fix.pos")


def test_gnss_latitude_in_radians_detected():
    df = _gnss()
    df[S.LAT] = 45.0
    df.loc[1, S.LAT] = 120.0
    with pytest.raises(S.InputError, match="outside"):
        S.validate_gnss(df, source="fix.pos")


def test_gnss_optional_nan_allowed_but_not_inf():
    df = _gnss()
    for c in S.VEL:
        df[c] = 0.0
    df.loc[1, S.VEL[0]] = np.nan
    S.validate_gnss(df.copy(), source="f")
    df.loc[1, S.VEL[0]] = np.inf
    with pytest.raises(S.InputError, match="vel_north_mps', row 1: infinite"):
        S.validate_gnss(df, source="f")


def _noisy_imu(n: int = 1000, rate_hz: float = 100.0, seed: int = 2) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    t = 100.0 + np.arange(n) / rate_hz + rng.uniform(-2e-3, 2e-3, n)      # jittered stamps
    cols = {S.T: t}
    for c in S.GYRO:
        cols[c] = 0.1 * np.sin(0.3 * t) + rng.normal(0.0, 1e-3, n)
    for c in S.ACC:
        cols[c] = 9.8 * (c == S.ACC[2]) + rng.normal(0.0, 1e-2, n)
    return pd.DataFrame(cols)


def _fill(df: pd.DataFrame, a: int, b: int) -> pd.DataFrame:
    """Rows a+1 .. b-1 on the straight line between rows a and b (a logger's fill)."""
    out = df.copy()
    t = out[S.T].to_numpy()
    w = (t[a + 1:b] - t[a]) / (t[b] - t[a])
    for c in S.GYRO + S.ACC:
        x = out[c].to_numpy().copy()
        x[a + 1:b] = x[a] + w * (x[b] - x[a])
        out[c] = x
    return out


def test_interpolated_stretches_are_found_and_bridged_as_gaps():
    df = _fill(_fill(_noisy_imu(), 200, 260), 500, 505)      # 0.6 s and 0.05 s fills
    st = S.interpolated_stretches(df)
    t = df[S.T].to_numpy()
    assert len(st) == 1                                       # the 0.05-s one is within IMU_BRIDGE_MAX_S
    assert st[0].row == 260 and st[0].t_start_s == t[200] and st[0].t_end_s == t[260]
    b = S.bridge_lengths_s(df)
    assert b[260] == pytest.approx(t[260] - t[200]) and np.count_nonzero(b) == 1
    assert not S.interpolated_stretches(_noisy_imu())         # a noisy stream has none
    with pytest.warns(S.InputWarning, match="1 stretch.*linearly interpolated"):
        S.check_imu_for_run(df)


def test_a_noise_free_stream_is_not_taken_for_interpolation():
    """An error-free simulation can be linear for seconds (constant rates): no stretch, no bridge."""
    df = _noisy_imu()
    for c in S.GYRO + S.ACC:
        df[c] = 0.05 if c != S.ACC[2] else 9.8
    assert not S.interpolated_stretches(df) and not np.count_nonzero(S.bridge_lengths_s(df))
