"""The IMU stillness detector (fgnav.models.stillness) evaluates its windows block by block: the flags are bit for
bit those of the whole-record formula (one cumulative sum over the record), whatever the block size."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.config.sensors import ConstraintConfig
from fgnav.frames import normal_gravity
from fgnav.models import stillness

#: IMU rate of the synthetic record [Hz] and its length [rows]
RATE_HZ, ROWS = 100.0, 20_011
#: standstill / driving period of the synthetic record [rows]
PERIOD_ROWS = 1_500


def _whole_record(imu: pd.DataFrame, cons: ConstraintConfig, g: float) -> np.ndarray:
    """The detector's rule over whole-record arrays (module docstring of fgnav.models.stillness)."""
    t = imu[S.T].to_numpy(float)
    n = max(int(round(cons.zupt_window_s / float(np.median(np.diff(t))))), 2)

    def mean_std(x):
        x0 = np.median(x[:n], axis=0)
        d = x - x0
        c1 = np.cumsum(np.vstack([np.zeros((1, 3)), d]), axis=0)
        c2 = np.cumsum(np.vstack([np.zeros((1, 3)), d * d]), axis=0)
        idx = np.arange(1, x.shape[0] + 1)
        lo = np.maximum(idx - n, 0)
        cnt = (idx - lo)[:, None].astype(float)
        mean = (c1[idx] - c1[lo]) / cnt
        return mean + x0, np.sqrt(np.maximum((c2[idx] - c2[lo]) / cnt - mean**2, 0.0))

    (wm, ws), (fm, fs) = mean_std(imu[S.GYRO].to_numpy()), mean_std(imu[S.ACC].to_numpy())
    i = np.arange(t.size)
    b = np.maximum(i - n, 0)
    return ((ws.max(axis=1) < cons.zupt_gyro_std_radps) & (np.linalg.norm(wm, axis=1) < cons.zupt_gyro_std_radps)
            & (fs.max(axis=1) < cons.zupt_acc_vibration_max_mps2)
            & (np.abs(np.linalg.norm(fm, axis=1) - g) < cons.zupt_acc_std_mps2)
            & (np.abs(wm - wm[b]).max(axis=1) < cons.zupt_gyro_change_radps)
            & (np.abs(fm - fm[b]).max(axis=1) < cons.zupt_acc_change_mps2)
            & ((t - t[np.maximum(i - n + 1, 0)]) >= 0.5 * cons.zupt_window_s))


@pytest.fixture(scope="module")
def imu() -> pd.DataFrame:
    """Alternating standstills (sensor noise only) and driving (turns, accelerations), gravity down."""
    rng = np.random.default_rng(5)
    t = 1.4e9 + np.arange(ROWS) / RATE_HZ
    moving = (np.arange(ROWS) // PERIOD_ROWS) % 2 == 1
    w = rng.normal(0.0, 2e-4, (ROWS, 3)) + moving[:, None] * 0.05 * np.sin(np.arange(ROWS) / 50.0)[:, None]
    f = rng.normal(0.0, 0.01, (ROWS, 3)) + moving[:, None] * rng.normal(0.0, 0.5, (ROWS, 3))
    f[:, 2] -= normal_gravity(0.7, 100.0)
    return pd.DataFrame({S.T: t, **{c: w[:, j] for j, c in enumerate(S.GYRO)},
                         **{c: f[:, j] for j, c in enumerate(S.ACC)}})


@pytest.mark.parametrize("block_rows", [7, 64, 1 << 14, 1 << 20])
@pytest.mark.parametrize("window_s", [0.05, 1.0, 150.0])
def test_block_flags_equal_the_whole_record_formula(imu, monkeypatch, block_rows, window_s):
    cons = ConstraintConfig(zupt_window_s=window_s)
    monkeypatch.setattr(stillness, "BLOCK_ROWS", block_rows)
    flags = stillness.detect_stillness(imu, cons, 0.7, 100.0)
    np.testing.assert_array_equal(flags, _whole_record(imu, cons, float(normal_gravity(0.7, 100.0))))


def test_standstills_are_found(imu):
    """Behaviour: the 1-s window flags most standstill rows and no driving row a full window after the start."""
    flags = stillness.detect_stillness(imu, ConstraintConfig(zupt_window_s=1.0), 0.7, 100.0)
    moving = (np.arange(ROWS) // PERIOD_ROWS) % 2 == 1
    settled = np.arange(ROWS) % PERIOD_ROWS >= RATE_HZ     # a 1-s trailing window lies inside the period
    assert not flags[moving & settled].any()
    assert flags[~moving].mean() > 0.8
