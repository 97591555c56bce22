"""Real-drive loaders (fgnav.datasets.real) through the dataset registry: Dataset fields and options."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.config import ConfigError, DatasetConfig
from fgnav.datasets import load_dataset
from fgnav.io import kfgins


def _load(kind, **options):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.InputWarning)
        return load_dataset(DatasetConfig(name=f"test-{kind}", kind=kind, options=options))


@pytest.fixture(scope="module")
def hill():
    pytest.importorskip("onavdata")
    return _load("hguide")


def test_hguide_default_is_the_hill_drive(hill):
    assert "hill" in hill.meta["source"]
    assert hill.imu_rate_hz == pytest.approx(100.0, abs=0.1)
    assert hill.gnss_rate_hz == pytest.approx(1.0, abs=0.01)
    assert hill.duration_s == pytest.approx(691.4, abs=1.0)
    assert hill.t_display0_s == pytest.approx(hill.imu[S.T].iloc[0] - 19.29, abs=0.01)
    assert hill.lever_arm_b_m is None          # not given by the data set
    assert hill.meta["clock_residual_max_s"] < 1e-4
    assert "InsMode 4" in hill.meta["truth_source"]


def test_hguide_stoplight_and_bad_options():
    pytest.importorskip("onavdata")
    d = _load("hguide", drive="stoplight")
    assert "stoplight" in d.meta["source"] and len(d.truth) > 10000
    with pytest.raises(ConfigError, match=r"dataset\.options\.drive.*'valley'"):
        _load("hguide", drive="valley")
    with pytest.raises(ConfigError, match=r"dataset\.options\.drvie"):
        _load("hguide", drvie="hill")


def test_rtklib_car_dataset(data):
    d = _load("rtklib-car")
    np.testing.assert_allclose(d.lever_arm_b_m, [0.0, -0.05, 0.0])
    np.testing.assert_allclose(d.R_v_b, np.eye(3))
    assert d.gnss_rate_hz == pytest.approx(4.0)
    assert d.meta["imu_time_offset_s"] == -0.125
    assert len(d.truth) == len(d.gnss) and "roll_deg" not in d.truth


def test_kitti_dataset():
    d = _load("kitti")
    assert d.imu_rate_hz == pytest.approx(100.0, abs=0.5)
    assert "ASSUMED anchor" in d.meta["gps_frame"]
    assert "not GPS time" in d.meta["time"]
    d2 = _load("kitti", anchor_lla=[48.0, 8.0, 0.0])
    assert d2.gnss[S.LAT].iloc[0] == pytest.approx(48.0, abs=0.01)


def test_kfgins_dataset_from_written_files(hill, tmp_path):
    """Write a minute of the hill drive in KF-GINS formats and load it back as a dataset."""
    t0 = hill.t_display0_s
    sl = lambda df: df.loc[(df[S.T] >= t0 + 200) & (df[S.T] < t0 + 260)].reset_index(drop=True)  # noqa: E731
    imu, gnss, truth = sl(hill.imu), sl(hill.gnss), sl(hill.truth)
    week = kfgins.write_kfgins_imu(tmp_path / "imu.txt", imu)
    kfgins.write_kfgins_gnss(tmp_path / "gnss.txt", gnss)
    kfgins.write_kfgins_nav(tmp_path / "truth.nav", truth)
    d = _load("kfgins", imu=str(tmp_path / "imu.txt"), gnss=str(tmp_path / "gnss.txt"),
              truth=str(tmp_path / "truth.nav"), week=week, lever_arm_b_m=[0.0, 0.0, -1.0])
    np.testing.assert_allclose(d.imu[S.GYRO + S.ACC].to_numpy(), imu[S.GYRO + S.ACC].to_numpy(), atol=1e-9)
    np.testing.assert_allclose(d.gnss[S.VEL].to_numpy(), gnss[S.VEL].to_numpy(), atol=1e-9)
    np.testing.assert_allclose(d.truth[S.ATT].to_numpy(), truth[S.ATT].to_numpy(), atol=1e-9)
    np.testing.assert_allclose(d.lever_arm_b_m, [0.0, 0.0, -1.0])
    with pytest.raises(ConfigError, match=r"dataset\.options\.week.*required"):
        _load("kfgins", imu=str(tmp_path / "imu.txt"), gnss=str(tmp_path / "gnss.txt"))
