"""fgnav.io.checks on synthetic streams: each plausibility rule fires at its stated threshold, names the column and
(for one bad row) the row, and leaves plausible data alone."""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.constants import STANDARD_GRAVITY_MPS2
from fgnav.io import checks

N = 500
G = STANDARD_GRAVITY_MPS2


def _imu(seed=0, n=N, gyro_scale=0.05, acc=(0.3, -0.2, -G)):
    """A car-like IMU at 100 Hz: small rates, specific force about [0.3, -0.2, -g] with 0.3 m/s² vibration."""
    rng = np.random.default_rng(seed)
    d = {S.T: 1000.0 + 0.01 * np.arange(1, n + 1)}
    for c in S.GYRO:
        d[c] = gyro_scale * rng.standard_normal(n)
    for c, m in zip(S.ACC, acc):
        d[c] = m + 0.3 * rng.standard_normal(n)
    return pd.DataFrame(d)


def _gnss(n=20, lat=51.08, lon=-114.13, h=1110.0):
    return pd.DataFrame({S.T: 1000.0 + np.arange(n, dtype=float), S.LAT: lat + 1e-5 * np.arange(n), S.LON: lon,
                         S.H: h, S.POS_SIGMA[0]: 1.0, S.POS_SIGMA[1]: 1.0, S.POS_SIGMA[2]: 2.0})


def test_plausible_imu_passes_unchanged():
    df = _imu()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = checks.check_imu_units(df, "imu.csv")
    pd.testing.assert_frame_equal(out, df)


def test_schema_imu_checks_are_opt_in():
    df = _imu(gyro_scale=0.1)
    df[S.GYRO] *= 180.0 / np.pi  # deg/s: p99 |ω| ≈ 19 "rad/s"
    S.validate_imu(df.copy(), "imu.csv")  # the default keeps the old behaviour
    with pytest.raises(S.InputError, match=r"file imu.csv, column 'gyro_[xyz]_radps'.*implausible for rad/s"):
        S.validate_imu(df, "imu.csv", check_units=True)


@pytest.mark.parametrize("median_g", [checks.ACC_MEDIAN_G_MIN + 0.01, 1.0, checks.ACC_MEDIAN_G_MAX - 0.01])
def test_accelerometer_in_g_is_converted(median_g):
    df = _imu(acc=(0.0, 0.0, -median_g * G))
    df[S.ACC] = df[S.ACC] * 0.01  # small vibration in g
    df[S.ACC[2]] = -median_g
    with pytest.warns(S.InputWarning, match=r"file imu.csv: columns .*accelerometer is in g"):
        out = checks.check_imu_units(df, "imu.csv")
    np.testing.assert_allclose(out[S.ACC].to_numpy(), df[S.ACC].to_numpy() * G, rtol=1e-15)


@pytest.mark.parametrize("f_z", [0.0, 3.0, 13.0, 980.665, 32.174])
def test_implausible_specific_force_is_an_error(f_z):
    df = _imu(acc=(0.0, 0.0, -f_z))
    with pytest.raises(S.InputError, match=r"column 'acc_[xyz]_mps2': median specific-force magnitude"):
        checks.check_imu_units(df, "imu.csv")


def test_gyro_median_and_percentile_limits():
    df = _imu(gyro_scale=0.5 * checks.GYRO_MEDIAN_MAX_RADPS)
    checks.check_imu_units(df, "imu.csv")  # median |ω| ≈ 0.8 rad/s, p99 ≈ 1.7: still plausible
    df = _imu(gyro_scale=2.0 * checks.GYRO_MEDIAN_MAX_RADPS)
    with pytest.raises(S.InputError, match=r"median \|ω\| 3"):
        checks.check_imu_units(df, "imu.csv")
    df = _imu()
    k = np.arange(0, N, 50)  # 2 % of rows spin fast: the 99th percentile, not the median, catches it
    df.loc[k, S.GYRO[2]] = 2.0 * checks.GYRO_P99_MAX_RADPS
    with pytest.raises(S.InputError, match=r"99th percentile 1[0-9]"):
        checks.check_imu_units(df, "imu.csv")


def test_full_scale_violations_name_the_row():
    df = _imu()
    df.loc[123, S.GYRO[1]] = 1.01 * checks.GYRO_FULL_SCALE_MAX_RADPS
    with pytest.raises(S.InputError, match=r"column 'gyro_y_radps', row 124: angular rate"):
        checks.check_imu_units(df, "imu.csv", row_offset=1)
    df = _imu()
    df.loc[7, S.ACC[0]] = 1.01 * checks.ACC_FULL_SCALE_MAX_MPS2
    with pytest.raises(S.InputError, match=r"column 'acc_x_mps2', row 7: specific force"):
        checks.check_imu_units(df, "imu.csv")


def test_short_streams_get_only_the_row_checks():
    df = _imu(n=checks.MIN_ROWS_STATS - 1, acc=(0.0, 0.0, 0.0))
    checks.check_imu_units(df, "imu.csv")  # too few rows for statistics
    df.loc[3, S.GYRO[0]] = 1e3
    with pytest.raises(S.InputError, match="row 3"):
        checks.check_imu_units(df, "imu.csv")


def test_mixed_rates_warn_but_regular_gaps_do_not():
    df = _imu()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        checks.check_imu_rates(df, "imu.csv")
    t = df[S.T].to_numpy().copy()
    t[N // 2:] = t[N // 2] + 0.02 * np.arange(N - N // 2)  # second half at 50 Hz
    df[S.T] = t
    with pytest.warns(S.InputWarning, match="mixed sampling rates"):
        checks.check_imu_rates(df, "imu.csv")


@pytest.mark.parametrize("column, value, pattern", [
    (S.H, 6.4e6, r"column 'h_m', row 4: height"), (S.H, -2000.0, r"column 'h_m', row 4: height"),
    (S.LON, 400.0, r"column 'lon_deg', row 4: longitude"), (S.T, 3.4e11, r"column 't_s', row 4: time stamp"),
])
def test_position_and_time_rules_name_the_row(column, value, pattern):
    df = _gnss()
    df.loc[4, column] = value
    if column == S.T:
        df.loc[5:, S.T] = value + np.arange(1, len(df) - 4)  # keep time increasing
    with pytest.raises(S.InputError, match=pattern):
        S.validate_gnss(df, "fix.pos")


def test_speed_limit_names_the_row():
    df = _gnss()
    for c in S.VEL:
        df[c] = 0.0
    df.loc[9, S.VEL[1]] = 1.01 * checks.SPEED_MAX_MPS
    with pytest.raises(S.InputError, match=r"column 'vel_east_mps', row 9: speed"):
        S.validate_gnss(df, "fix.pos")


def test_radians_rejected_and_0_360_longitudes_wrapped_for_gnss_and_truth():
    df = _gnss(lat=np.radians(51.08), lon=np.radians(-114.13))
    with pytest.raises(S.InputError, match=r"column 'lat_deg'.*radians given as degrees"):
        S.validate_gnss(df, "fix.pos")
    with pytest.raises(S.InputError, match=r"radians given as degrees"):
        S.validate_truth(df[[S.T, S.LAT, S.LON, S.H]], "truth.csv")
    df = _gnss(lon=-114.13 + 360.0)
    with pytest.warns(S.InputWarning, match=r"longitude\(s\) in \(180, 360\]"):
        out = S.validate_truth(df[[S.T, S.LAT, S.LON, S.H]], "truth.csv")
    np.testing.assert_allclose(out[S.LON], -114.13, atol=1e-12)
    # a track just outside the ±π box is not taken for radians
    S.validate_gnss(_gnss(lat=1.0, lon=3.2), "fix.pos")


def test_dataset_loading_rejects_a_gyro_in_deg_per_s(monkeypatch):
    """load_dataset cross-checks the gyro against the GNSS course: deg/s data (ratio ≈ 57) is an InputError."""
    import numpy as np

    from fgnav import datasets
    from fgnav.config import DatasetConfig
    from fgnav.schema import GYRO, InputError

    real = datasets.load_dataset(DatasetConfig(name="rtklib-car", kind="rtklib-car"))
    assert 0.9 < real.meta["gyro_course_ratio"] < 1.1

    import fgnav.datasets.real as real_mod
    original = real_mod.load_rtklib_car

    def in_deg_per_s(cfg):
        d = original(cfg)
        d.imu[GYRO] = np.degrees(d.imu[GYRO].to_numpy())
        return d

    monkeypatch.setattr(real_mod, "load_rtklib_car", in_deg_per_s)
    with pytest.raises(InputError, match="deg/s"):
        datasets.load_dataset(DatasetConfig(name="rtklib-car", kind="rtklib-car"))


def test_a_few_fast_intervals_of_jumped_walker_fixes_are_no_sign_error():
    """A walker (1 m/s) whose only intervals above the course check's speed floor are a multi-epoch jump of its
    fixes (fresh campaign seed 5015: 4 intervals, 495° of course change) is inconclusive, not an InputError; a
    car's sign error (the real rtklib-car drive, gyros negated) is still caught."""
    from fgnav.sim.scenarios import scenario

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data, spec = scenario(5015)
    assert spec.platform == "pedestrian"
    assert checks.gyro_course_ratio(data.imu, data.gnss) is None
    checks.check_imu_gnss(data.imu, data.gnss, "imu", "gnss")          # no InputError
    from fgnav import datasets
    from fgnav.config import DatasetConfig

    car = datasets.load_dataset(DatasetConfig(name="rtklib-car", kind="rtklib-car"))
    flipped = car.imu.copy()
    flipped[S.GYRO] = -flipped[S.GYRO].to_numpy()
    with pytest.raises(S.InputError, match="opposite sign"):
        checks.check_imu_gnss(flipped, car.gnss, "imu", "gnss")
