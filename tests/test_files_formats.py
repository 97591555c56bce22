"""``kind = "files"`` with the other formats: a GnssLogger log written from the Boulder drive (UncalGyro/UncalAccel
in phone axes on the device clock, Fix rows), KF-GINS text written from it, and the built-in HGuide and KITTI files
read as a user's streams must equal their built-in loaders; the GnssLogger and KF-GINS configs run end to end."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.config import DatasetConfig, load_config, replace
from fgnav.datasets import load_dataset
from fgnav.io import kfgins
from fgnav.examples import SPAN_S, write_examples, write_gnsslogger
from fgnav.io.common import gps_week_sow
from fgnav.pipeline import REPO_CONFIGS, run

MAX_HORIZONTAL_RMS_M = 0.5


@pytest.fixture(scope="module")
def car():
    return load_dataset(load_config(REPO_CONFIGS / "rtklib-car-files.toml").dataset)


def test_gnsslogger_streams_read_back_the_drive(car, tmp_path):
    p = write_gnsslogger(car, tmp_path / "gnss_log.txt")
    d = load_dataset(DatasetConfig(name="phone", kind="files", imu={"path": str(p), "format": "gnsslogger"},
                                   gnss={"path": str(p), "format": "gnsslogger"}))
    # rows are interval means (trapezoid of two samples) stamped at the later sample: compare with the same means
    ref = car.imu.set_index(S.T)
    k = np.searchsorted(ref.index.to_numpy(), d.imu[S.T].to_numpy() - 1e-4)
    assert np.all(np.abs(ref.index.to_numpy()[k] - d.imu[S.T].to_numpy()) < 1e-5)
    mean = 0.5 * (ref[S.ACC].to_numpy()[k] + ref[S.ACC].to_numpy()[k - 1])
    np.testing.assert_allclose(d.imu[S.ACC].to_numpy(), mean, atol=1e-6)
    fix = car.gnss.set_index(S.T)
    kg = np.searchsorted(fix.index.to_numpy(), d.gnss[S.T].to_numpy() - 1e-4)
    np.testing.assert_allclose(d.gnss[S.LAT].to_numpy(), fix[S.LAT].to_numpy()[kg], atol=1e-9)
    # end to end: the car's noise settings on the phone-format streams, truth from the .pos; the streams were
    # written from the drive with its stated IMU delay applied, so the offset between them is stated: zero
    base = load_config(REPO_CONFIGS / "rtklib-car-files.toml")
    cfg = replace(base, dataset=replace(base.dataset, imu={"path": str(p), "format": "gnsslogger"},
                                        gnss={"path": str(p), "format": "gnsslogger",
                                              "lever_arm_b_m": [0, -0.05, 0]}, t_end_s=SPAN_S - 5.0))
    cfg = replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, time_offset=0.0)))
    res = run(cfg, out_dir=None, progress=False, figures=False)
    assert res.solution.info["reinitialisations"] == 0
    assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] < MAX_HORIZONTAL_RMS_M


def test_kfgins_streams_and_config_end_to_end(car, tmp_path):
    cut = car.imu[car.imu[S.T] < car.imu[S.T].iloc[0] + SPAN_S]
    week = kfgins.write_kfgins_imu(tmp_path / "imu.txt", cut)
    gweek = kfgins.write_kfgins_gnss(tmp_path / "gnss.txt", car.gnss)
    base = load_config(REPO_CONFIGS / "rtklib-car-files.toml")
    imu = {"path": str(tmp_path / "imu.txt"), "format": "kfgins", "week": week, "rate_hz": 100.0}
    gnss = {"path": str(tmp_path / "gnss.txt"), "format": "kfgins", "week": gweek, "lever_arm_b_m": [0, -0.05, 0]}
    cfg = replace(base, dataset=replace(base.dataset, imu=imu, gnss=gnss, t_end_s=SPAN_S - 5.0))
    d = load_dataset(cfg.dataset)
    # row 0 has no previous stamp: written with the median Δt, read with 1 / rate_hz; the rest use their own Δt
    np.testing.assert_allclose(d.imu[S.GYRO + S.ACC].to_numpy()[1:], cut[S.GYRO + S.ACC].to_numpy()[1:len(d.imu)],
                               rtol=1e-6, atol=1e-9)
    assert gps_week_sow(d.imu[S.T].iloc[0])[0] == week
    res = run(cfg, out_dir=None, progress=False, figures=False)
    assert res.solution.info["reinitialisations"] == 0
    assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] < MAX_HORIZONTAL_RMS_M


def test_hguide_and_kitti_files_equal_the_builtin_loaders():
    from fgnav.io import hguide, kitti

    folder = hguide.drive_dir("hill")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        own = load_dataset(DatasetConfig(name="h", kind="files", imu={"path": str(folder), "format": "hguide"},
                                         gnss={"path": str(folder), "format": "hguide"},
                                         truth={"path": str(folder), "format": "hguide"}))
        ref = load_dataset(DatasetConfig(name="h", kind="hguide"))
    np.testing.assert_array_equal(own.imu[S.IMU_REQUIRED].to_numpy(), ref.imu[S.IMU_REQUIRED].to_numpy())
    np.testing.assert_array_equal(own.truth[S.ATT].to_numpy(), ref.truth[S.ATT].to_numpy())
    kd = kitti.gtsam_data_dir()
    own = load_dataset(DatasetConfig(name="k", kind="files",
                                     imu={"path": str(kd / kitti.IMU_FILE), "format": "kitti"},
                                     gnss={"path": str(kd / kitti.GPS_FILE), "format": "kitti"}))
    ref = load_dataset(DatasetConfig(name="k", kind="kitti"))
    np.testing.assert_array_equal(own.imu[S.IMU_REQUIRED].to_numpy(), ref.imu[S.IMU_REQUIRED].to_numpy())
    np.testing.assert_array_equal(own.gnss[[S.LAT, S.LON]].to_numpy(), ref.gnss[[S.LAT, S.LON]].to_numpy())


@pytest.mark.slow
def test_the_example_configs_run_end_to_end(tmp_path):
    """python -m fgnav.examples DIR: each written config (NMEA + IMU CSV, GnssLogger, ROS 2 bag) runs as it is."""
    for path in write_examples(tmp_path):
        res = run(load_config(path), out_dir=None, progress=False, figures=False)
        assert res.solution.info["reinitialisations"] == 0, path.name
        assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] < MAX_HORIZONTAL_RMS_M, path.name
