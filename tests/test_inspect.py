"""``fgnav inspect`` on the Boulder car files (IMU CSV + RTKLIB .pos): the report, the mounting and noise it
estimates against the upstream figures, and the starter config it writes, which ``fgnav run`` runs as it is."""

from __future__ import annotations

import numpy as np
import pytest

from fgnav import inspect as I
from fgnav.cli import main
from fgnav.config import load_config
from fgnav.io.rtklib_car import R_body_sensor
from fgnav.pipeline import run
from fgnav.rotations import euler_to_R, log_so3

#: the mounting from levelling + driving vs the upstream orientation + misalignment: the car stands on a slope
#: at the first stop (the levelling takes it into the mounting), so a few degrees [deg]
MAX_MOUNT_ERROR_DEG = 3.0
#: target of issue 14: horizontal RMS against the RTK track, converged section [m]
MAX_HORIZONTAL_RMS_M = 0.5


@pytest.fixture(scope="module")
def written(data, tmp_path_factory):
    folder = tmp_path_factory.mktemp("inspect")
    cfg = folder / "car.toml"
    assert main(["inspect", str(data / "rtklib_car" / "imu_1934_gpst.csv"),
                 str(data / "rtklib_car" / "gnss_1934_sf.pos"), "--write-config", str(cfg)]) == 0
    return cfg


def test_the_report_and_the_mounting(written, capsys):
    cfg = load_config(written)
    imu = cfg.dataset.imu
    assert imu["format"] == "csv" and imu["time"] == "gpst-unix"
    assert imu["columns"]["gyro_y"] == "gyro_y_rps"
    R = np.asarray(imu["R_b_sensor"])
    err = np.degrees(np.linalg.norm(log_so3(R @ R_body_sensor().T)))
    assert err < MAX_MOUNT_ERROR_DEG
    # consumer MEMS with engine vibration: noise figures of the order the config measured by hand (2.9 deg/sqrt(h))
    assert 0.5 < cfg.imu.gyro_arw_deg_rthr < 10.0
    # RTK fixes: scored against themselves, with the floors of the hand-written config
    assert cfg.dataset.truth["format"] == "rtklib-pos"
    assert cfg.aiding.gnss.pos_sigma_floor_m == I.RTK_POS_FLOOR_M


def test_allan_deviation_of_white_noise():
    rng = np.random.default_rng(4)
    dt, sigma = 0.01, 0.02
    x = sigma * rng.standard_normal((200_000, 1))
    # white rate noise: σ_A(τ) = σ √(dt / τ)
    np.testing.assert_allclose(I.allan_deviation(x, dt, 1.0), sigma * np.sqrt(dt), rtol=0.05)


@pytest.mark.parametrize("rpy_deg", [(180.0, 0.0, 0.0), (5.0, -7.0, 0.0), (-120.0, 30.0, 0.0)])
def test_levelling_turns_gravity_onto_minus_z(rpy_deg):
    R_s_b = euler_to_R(*np.radians(rpy_deg)).T
    f_s = R_s_b @ np.array([0.0, 0.0, -9.8])
    np.testing.assert_allclose(I.level_rotation(f_s) @ f_s, [0.0, 0.0, -9.8], atol=1e-9)


def test_an_unknown_file_asks_for_the_format(tmp_path):
    p = tmp_path / "x.dat"
    p.write_text("1 2 3\n")
    with pytest.raises(ValueError, match="PATH=FORMAT"):
        I.guess(p)
    with pytest.raises(ValueError, match="'excel' is not one"):
        I.guess(p, "excel")


def test_inspect_of_a_bad_spec_is_one_error_line(tmp_path, capsys):
    p = tmp_path / "x.dat"
    p.write_text("1 2 3\n")
    assert main(["inspect", f"{p}=excel"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.slow
def test_the_written_config_runs_end_to_end(written):
    res = run(load_config(written), out_dir=None, progress=False, figures=False)
    assert res.solution.info["reinitialisations"] == 0
    assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] < MAX_HORIZONTAL_RMS_M
