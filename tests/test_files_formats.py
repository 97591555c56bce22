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
from fgnav.io.android import R_B_PHONE_DEFAULT
from fgnav.io.common import gps_week_sow
from fgnav.pipeline import REPO_CONFIGS, run

LEAP_S, UNIX_GPS0_S = 18.0, 315964800.0
#: device clock (elapsedRealtimeNanos) = GPS time − this [s]
DEVICE_OFFSET_S = 1.436e9
SPAN_S = 200.0
MAX_HORIZONTAL_RMS_M = 0.5


@pytest.fixture(scope="module")
def car():
    return load_dataset(load_config(REPO_CONFIGS / "rtklib-car-files.toml").dataset)


def write_gnsslogger(car, path):
    """UncalGyro/UncalAccel rows (phone axes, R_phone_b = R_B_PHONE_DEFAULT.T) and 1 Hz Fix rows of the first
    SPAN_S seconds."""
    t0 = car.imu[S.T].iloc[0]
    imu = car.imu[car.imu[S.T] < t0 + SPAN_S]
    R_phone_b = R_B_PHONE_DEFAULT.T
    w, f = imu[S.GYRO].to_numpy() @ R_phone_b.T, imu[S.ACC].to_numpy() @ R_phone_b.T
    rows = ["# Version: v3.0.5.6 Platform: 13 Manufacturer: test Model: Boulder-car-as-phone"]
    for k, t in enumerate(imu[S.T].to_numpy()):
        utc_ms, e_ns = int(round((t + UNIX_GPS0_S - LEAP_S) * 1e3)), int(round((t - DEVICE_OFFSET_S) * 1e9))
        rows.append(f"UncalGyro,{utc_ms},{e_ns},{w[k, 0]:.17g},{w[k, 1]:.17g},{w[k, 2]:.17g},0.0,0.0,0.0")
        rows.append(f"UncalAccel,{utc_ms},{e_ns},{f[k, 0]:.17g},{f[k, 1]:.17g},{f[k, 2]:.17g},0.0,0.0,0.0")
    g = car.gnss[(car.gnss[S.T] < t0 + SPAN_S) & (np.abs(car.gnss[S.T] - np.round(car.gnss[S.T])) < 1e-3)]
    for _, r in g.iterrows():
        utc_ms, e_ns = int(round((r[S.T] + UNIX_GPS0_S - LEAP_S) * 1e3)), int(round((r[S.T] - DEVICE_OFFSET_S) * 1e9))
        v_n, v_e = r[S.VEL[0]], r[S.VEL[1]]
        rows.append(f"Fix,GPS,{r[S.LAT]:.12f},{r[S.LON]:.12f},{r[S.H]:.4f},{np.hypot(v_n, v_e):.3f},0.5,"
                    f"{np.degrees(np.arctan2(v_e, v_n)) % 360:.2f},{utc_ms},0.1,5.0,{e_ns},1.0,0")
    path.write_text("\n".join(rows) + "\n")
    return path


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
    # end to end: the car's noise settings on the phone-format streams, truth from the .pos
    base = load_config(REPO_CONFIGS / "rtklib-car-files.toml")
    cfg = replace(base, dataset=replace(base.dataset, imu={"path": str(p), "format": "gnsslogger"},
                                        gnss={"path": str(p), "format": "gnsslogger",
                                              "lever_arm_b_m": [0, -0.05, 0]}, t_end_s=SPAN_S - 5.0))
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
