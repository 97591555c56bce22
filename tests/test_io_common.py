"""Shared reader helpers: GPS-time conversions against Python's calendar, increments -> rates, row mapping."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.io import common

GPS_EPOCH = dt.datetime(1980, 1, 6, tzinfo=dt.timezone.utc)
ATOL_TIME_S = 1e-6


def _gps_s(*args):
    return (dt.datetime(*args, tzinfo=dt.timezone.utc) - GPS_EPOCH).total_seconds()


def test_week_and_sow_against_calendar():
    # 2024-07-20 09:52:30 GPST is week 2323, TOW 553950 (Nagoya RTKLIB header)
    assert common.gps_seconds(2323, 553950.0) == pytest.approx(_gps_s(2024, 7, 20, 9, 52, 30), abs=ATOL_TIME_S)
    week, sow = common.gps_week_sow(np.array([_gps_s(2024, 7, 20, 9, 52, 30), 604800.0 * 2000 - 1e-3]))
    np.testing.assert_array_equal(week, [2323, 1999])
    np.testing.assert_allclose(sow, [553950.0, 604800.0 - 1e-3], atol=ATOL_TIME_S)


def test_calendar_strings_and_unix_style_gpst():
    t = common.gpst_strings_to_gps_seconds(pd.Series(["2025/07/08", "1980/01/06"]),
                                           pd.Series(["19:34:18.499", "00:00:00.000"]))
    np.testing.assert_allclose(t, [_gps_s(2025, 7, 8, 19, 34, 18, 499000), 0.0], atol=ATOL_TIME_S)
    unix_of_gps_epoch = GPS_EPOCH.timestamp()
    assert common.gpst_unix_to_gps_seconds(unix_of_gps_epoch) == pytest.approx(0.0, abs=ATOL_TIME_S)
    with pytest.raises(S.InputError, match=r"file f\.pos, column 'time', row 13: cannot parse"):
        common.gpst_strings_to_gps_seconds(pd.Series(["2025/07/08", "2025/13/08"]),
                                           pd.Series(["19:34:18.499", "19:34:18.749"]), "f.pos", 12)


def test_rates_from_increments_first_row_and_lost_record():
    t = np.array([0.0, 0.01, 0.02, 0.03, 0.05, 0.06])
    inc = np.full((6, 1), 0.001)
    rates, dt_s = common.rates_from_increments(t, inc)
    np.testing.assert_allclose(dt_s, 0.01, atol=1e-12)
    np.testing.assert_allclose(rates, 0.1, atol=1e-9)
    rates, dt_s = common.rates_from_increments(t, inc, dt_nominal_s=0.005)
    assert dt_s[0] == 0.005 and dt_s[4] == 0.005 and dt_s[1] == pytest.approx(0.01)


def test_validate_mapped_reports_the_file_row():
    df = pd.DataFrame({S.T: [1.0, 2.0, 2.0], S.LAT: 0.0, S.LON: 0.0, S.H: 0.0,
                       "sigma_north_m": 1.0, "sigma_east_m": 1.0, "sigma_up_m": 1.0})
    with pytest.raises(S.InputError, match=r"^file x\.csv, column 't_s', row 41: duplicate time stamp"):
        common.validate_mapped(S.validate_gnss, df, "x.csv", np.array([7, 30, 41]))


def test_numeric_names_missing_column_and_empty_value():
    df = pd.DataFrame({"a": ["1", "", "3"]})
    with pytest.raises(S.InputError, match=r"column 'a', row 2: NaN / empty value"):
        common.numeric(df, ["a"], "f.csv", row_offset=1)
    with pytest.raises(S.InputError, match=r"column 'b'.*missing column"):
        common.numeric(df, ["b"], "f.csv")
