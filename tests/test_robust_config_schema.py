"""Property-based tests: config loading and schema validation never fail with anything but a clear error."""

import tomllib

import numpy as np
import pandas as pd
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fgnav import schema as S
from fgnav.config.base import _bound_of
from fgnav.config import Config, ConfigError, config_from_dict, resolved_toml

SECTIONS = ["backend", "dataset", "imu", "aiding", "alignment", "ekf", "graph", "evaluation"]
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.text(max_size=8), st.lists(st.floats(-10, 10), max_size=4))
keys = st.one_of(st.sampled_from(SECTIONS + ["gnss", "constraints", "n_states", "gyro_arw_deg_rthr", "lag_s",
                                             "lever_arm_b_m", "policy", "sections", "name", "kind"]),
                 st.text(min_size=1, max_size=6))
tables = st.recursive(st.dictionaries(keys, scalars, max_size=4),
                      lambda inner: st.dictionaries(keys, st.one_of(scalars, inner), max_size=4), max_leaves=12)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(tables)
def test_any_table_gives_config_or_config_error(data):
    try:
        cfg = config_from_dict(data)
    except ConfigError as e:
        assert "config" in str(e)
        return
    assert isinstance(cfg, Config)
    assert config_from_dict(tomllib.loads(resolved_toml(cfg))) == cfg


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True))
def test_any_noise_value_is_accepted_only_if_positive_finite_and_within_its_unit_bound(value):
    bound = _bound_of("imu.gyro_arw_deg_rthr")[0]
    try:
        cfg = config_from_dict({"imu": {"gyro_arw_deg_rthr": value}})
    except ConfigError as e:
        assert "imu.gyro_arw_deg_rthr" in str(e)
        assert not (0 < value <= bound)
        return
    assert 0 < cfg.imu.gyro_arw_deg_rthr <= bound


def _imu_frame(n):
    t = 1000.0 + 0.01 * np.arange(1, n + 1)
    d = {S.T: t}
    for c in S.GYRO + S.ACC:
        d[c] = np.zeros(n)
    return pd.DataFrame(d)


corruptions = st.sampled_from(["nan", "inf", "text", "dup", "back", "drop", "none"])


@settings(max_examples=200, deadline=None)
@given(n=st.integers(2, 40), kind=corruptions, col=st.sampled_from(S.IMU_REQUIRED), row=st.integers(0, 39))
def test_corrupted_imu_is_rejected_with_file_column_row(n, kind, col, row):
    df = _imu_frame(n)
    row = min(row, n - 1)
    if kind == "nan":
        df.loc[row, col] = np.nan
    elif kind == "inf":
        df.loc[row, col] = np.inf
    elif kind == "text":
        df = df.astype({col: object})
        df.loc[row, col] = "x1"
    elif kind == "dup" and row > 0:
        df.loc[row, S.T] = df.loc[row - 1, S.T]
    elif kind == "back" and row > 0:
        df.loc[row, S.T] = df.loc[row - 1, S.T] - 5.0
    elif kind == "drop":
        df = df.drop(columns=[col])
    else:
        kind = "none"
    if kind == "none":
        S.validate_imu(df, source="imu.csv", report_gaps=False)
        return
    try:
        S.validate_imu(df, source="imu.csv", report_gaps=False)
    except S.InputError as e:
        msg = str(e)
        assert msg.startswith("file imu.csv, column '")
        if kind != "drop":
            assert "row " in msg
    else:
        # a backwards step to exactly the value two rows before is still 'backwards' or 'duplicate'
        raise AssertionError(f"corruption {kind} at {col}[{row}] was not detected")
