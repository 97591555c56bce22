"""``[dataset] kind = "files"``: a user's own drive from per-stream tables (path, format, units, rotation, time base).

The Boulder car drive (data/rtklib_car) is read as the user's files and must equal the built-in reader; the same
IMU rewritten with other units, time bases and increments must read back the same; bad tables name the key."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.config import ConfigError, load_config
from fgnav.constants import STANDARD_GRAVITY_MPS2
from fgnav.datasets import load_dataset
from fgnav.datasets.real import load_rtklib_car
from fgnav.config import DatasetConfig
from fgnav.pipeline import REPO_CONFIGS, run

#: the files reader and the built-in one do the same arithmetic in another order [rad/s, m/s²]
ATOL_SAME_READ = 1e-9
#: increments ÷ the re-read Δt: GPS seconds (1.4e9) in float64 resolve 0.24 µs, 2.4e-5 of a 10 ms interval
RTOL_INCREMENT = 1e-4
#: time stamps through Unix UTC milliseconds and back [s]
ATOL_TIME_S = 1e-6
#: the first 30 s of the drive are a standstill: |f| within this of the local gravity (9.80 m/s² at 1600 m); the
#: accelerometer reads 14 mg (0.137 m/s²) high there (its turn-on bias, configs/rtklib-car.toml) [m/s²]
TOL_GRAVITY_MPS2 = 0.2
#: horizontal RMS of the EKF on the RTK track over the first 4 minutes, against the track itself [m]
MAX_HORIZONTAL_RMS_M = 0.5


@pytest.fixture(scope="module")
def car_files():
    return load_dataset(load_config(REPO_CONFIGS / "rtklib-car-files.toml").dataset)


def test_boulder_files_equal_the_builtin_reader(car_files):
    ref = load_rtklib_car(DatasetConfig(name="car", kind="rtklib-car"))
    np.testing.assert_allclose(car_files.imu[S.IMU_REQUIRED].to_numpy(), ref.imu[S.IMU_REQUIRED].to_numpy(),
                               rtol=0, atol=ATOL_SAME_READ)
    pd.testing.assert_frame_equal(car_files.gnss, ref.gnss)
    # the truth has positions and velocities, no attitude: only those are scored
    assert S.ATT[0] not in car_files.truth and S.VEL[0] in car_files.truth
    np.testing.assert_allclose(car_files.lever_arm_b_m, [0.0, -0.05, 0.0])


def test_gravity_at_rest_in_the_body_frame(car_files):
    still = car_files.imu[car_files.imu[S.T] < car_files.imu[S.T].iloc[0] + 30.0]
    f_b = still[S.ACC].to_numpy().mean(axis=0)
    assert abs(np.linalg.norm(f_b) - 9.80) < TOL_GRAVITY_MPS2
    # body z is down: at rest the specific force points up, f_z ≈ -g
    assert f_b[2] < -0.95 * np.linalg.norm(f_b)


def _write_variant(tmp_path, imu: pd.DataFrame, n=3000):
    """The body-frame IMU as a CSV in deg/s and g, as increments, stamped in Unix UTC milliseconds."""
    x = imu.iloc[:n]
    t = x[S.T].to_numpy()
    dt = np.r_[np.median(np.diff(t)), np.diff(t)]
    unix_utc_ms = (t + 315964800.0 - 18.0) * 1e3
    out = pd.DataFrame({"ms": unix_utc_ms})
    for c, name in zip(S.GYRO, "abc"):
        out[f"dtheta_{name}_deg"] = np.degrees(x[c].to_numpy()) * dt
    for c, name in zip(S.ACC, "abc"):
        out[f"dv_{name}_g_s"] = x[c].to_numpy() / STANDARD_GRAVITY_MPS2 * dt
    p = tmp_path / "imu_variant.csv"
    out.to_csv(p, index=False, float_format="%.17g")
    return p


def _variant_table(path, **over):
    t = {"path": str(path), "format": "csv", "time": "unix-utc", "time_scale": 1e-3, "gyro_unit": "deg/s",
         "acc_unit": "g", "values": "increments",
         "columns": {"t": "ms", "gyro_x": "dtheta_a_deg", "gyro_y": "dtheta_b_deg", "gyro_z": "dtheta_c_deg",
                     "acc_x": "dv_a_g_s", "acc_y": "dv_b_g_s", "acc_z": "dv_c_g_s"}}
    return {**t, **over}


def _load(imu: dict, gnss: dict, **kw):
    return load_dataset(DatasetConfig(name="user", kind="files", imu=imu, gnss=gnss, **kw))


def test_units_time_base_and_increments_read_back(tmp_path, car_files, data):
    p = _write_variant(tmp_path, car_files.imu)
    gnss = {"path": str(data / "rtklib_car" / "gnss_1934_sf.pos"), "format": "rtklib-pos"}
    d = _load(_variant_table(p), gnss)
    ref = car_files.imu.iloc[:3000]
    np.testing.assert_allclose(d.imu[S.T], ref[S.T], rtol=0, atol=ATOL_TIME_S)
    np.testing.assert_allclose(d.imu[S.GYRO + S.ACC].to_numpy(), ref[S.GYRO + S.ACC].to_numpy(), rtol=RTOL_INCREMENT,
                               atol=1e-9)


def test_a_rotation_by_euler_angles_turns_the_axes(tmp_path, car_files, data):
    p = _write_variant(tmp_path, car_files.imu)
    gnss = {"path": str(data / "rtklib_car" / "gnss_1934_sf.pos"), "format": "rtklib-pos"}
    # yaw 90 deg: R_b_sensor = Rz(90): sensor x -> body y, sensor y -> body -x
    d = _load(_variant_table(p, euler_b_sensor_deg=[0.0, 0.0, 90.0]), gnss)
    ref = car_files.imu.iloc[:3000]
    np.testing.assert_allclose(d.imu["acc_y_mps2"], ref["acc_x_mps2"], rtol=RTOL_INCREMENT, atol=1e-9)
    np.testing.assert_allclose(d.imu["acc_x_mps2"], -ref["acc_y_mps2"], rtol=RTOL_INCREMENT, atol=1e-9)


def test_stated_rad_s_on_a_deg_s_file_names_the_column(tmp_path, car_files, data):
    p = _write_variant(tmp_path, car_files.imu)
    gnss = {"path": str(data / "rtklib_car" / "gnss_1934_sf.pos"), "format": "rtklib-pos"}
    with pytest.raises(S.InputError, match="gyro"):
        _load(_variant_table(p, gyro_unit="rad/s"), gnss)


def test_fixes_without_sigmas_get_the_stated_default_and_a_warning(tmp_path, car_files):
    g = car_files.gnss
    p = tmp_path / "fixes.csv"
    pd.DataFrame({"t": g[S.T], "lat": g[S.LAT], "lon": g[S.LON], "alt": g[S.H]}).to_csv(p, index=False,
                                                                                        float_format="%.12f")
    imu = {"path": str(REPO_CONFIGS.parent / "data" / "rtklib_car" / "imu_1934_gpst.csv"), "format": "csv",
           "time": "gpst-unix", "columns": {"t": "gpst_unix_s", **{f"{s}_{a}": f"{s}_{a}_{'rps' if s == 'gyro' else 'mps2'}"
                                                                   for s in ("gyro", "acc") for a in "xyz"}}}
    gnss = {"path": str(p), "format": "csv", "columns": {"t": "t", "lat": "lat", "lon": "lon", "h": "alt"}}
    with pytest.warns(S.InputWarning, match="no sigma_north_m.*sigma_h_m = 3.0"):
        d = _load(imu, gnss)
    assert (d.gnss["sigma_north_m"] == 3.0).all() and (d.gnss["sigma_up_m"] == 5.0).all()
    d = _load(imu, {**gnss, "sigma_h_m": 0.5, "sigma_v_m": 1.0})
    assert (d.gnss["sigma_east_m"] == 0.5).all()


@pytest.mark.parametrize("table, key", [
    ({"path": "x.csv", "format": "csv", "colour": 1}, "dataset.imu.colour"),
    ({"path": "x.csv", "format": "excel"}, "dataset.imu.format"),
    ({"format": "csv"}, "dataset.imu.path"),
    ({"path": "x.csv", "format": "csv", "time": "tai"}, "dataset.imu.time"),
    ({"path": "x.csv", "format": "csv", "R_b_sensor": [[1, 0, 0], [0, 1, 0], [0, 0, 2]]}, "dataset.imu.R_b_sensor"),
])
def test_bad_stream_tables_name_the_key(table, key, data):
    gnss = {"path": str(data / "rtklib_car" / "gnss_1934_sf.pos"), "format": "rtklib-pos"}
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        _load(table, gnss)


def test_relative_paths_are_relative_to_the_config_file(tmp_path, data):
    sub = tmp_path / "cfgs"
    sub.mkdir()
    (sub / "my.toml").write_text(f'''[dataset]
kind = "files"
[dataset.imu]
path = "../imu.txt"
format = "kfgins"
week = 2300
[dataset.gnss]
path = "{(data / "rtklib_car" / "gnss_1934_sf.pos").as_posix()}"
format = "rtklib-pos"
''')
    cfg = load_config(sub / "my.toml")
    assert cfg.dataset.imu["path"] == str((tmp_path / "imu.txt").resolve())


@pytest.mark.slow
def test_boulder_files_config_runs_end_to_end(tmp_path):
    cfg = load_config(REPO_CONFIGS / "rtklib-car-files.toml")
    from fgnav.config import replace
    cfg = replace(cfg, dataset=replace(cfg.dataset, t_end_s=240.0))
    res = run(cfg, out_dir=tmp_path / "run", progress=False, figures=False)
    assert res.solution.info["reinitialisations"] == 0
    assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] < MAX_HORIZONTAL_RMS_M
    assert (tmp_path / "run" / "solution.nav").is_file() and (tmp_path / "run" / "solution.tum").is_file()


def test_the_readme_example_reads_the_same_as_the_packaged_config(tmp_path, data, car_files):
    """The README's first "Your own drive" example (Euler angles instead of the matrix) loads the same drive."""
    text = (REPO_CONFIGS.parents[1] / "README.md").read_text(encoding="utf-8")
    block = text.split("IMU CSV + RTKLIB `.pos`", 1)[1].split("```toml\n", 1)[1].split("```", 1)[0]
    (tmp_path / "configs").mkdir()
    (tmp_path / "data").symlink_to(data, target_is_directory=True)
    (tmp_path / "configs" / "boulder.toml").write_text(block)
    d = load_dataset(load_config(tmp_path / "configs" / "boulder.toml").dataset)
    # the Euler angles are printed to 1e-3 deg: 1.7e-5 rad of rotation on |f| ≈ 10 m/s² [m/s²]
    np.testing.assert_allclose(d.imu[S.ACC].to_numpy(), car_files.imu[S.ACC].to_numpy(), atol=5e-4)
    np.testing.assert_allclose(d.imu[S.T], car_files.imu[S.T], atol=0)


def test_a_time_offset_shifts_any_format(data, car_files):
    from fgnav.datasets.files import read_stream

    pos = str(data / "rtklib_car" / "gnss_1934_sf.pos")
    shifted = read_stream("gnss", {"path": pos, "format": "rtklib-pos", "time_offset_s": 0.5})
    np.testing.assert_allclose(shifted[S.T] - car_files.gnss[S.T], 0.5, atol=1e-6)
    with pytest.raises(ConfigError, match=r"dataset\.gnss\.time_offset_s"):
        read_stream("gnss", {"path": pos, "format": "rtklib-pos", "time_offset_s": "half"})


def test_a_magnetometer_column_map_rotates_with_the_imu(tmp_path, car_files, data):
    p = _write_variant(tmp_path, car_files.imu, n=500)
    raw = pd.read_csv(p)
    field_ut = np.array([20.0, -3.0, 45.0])                 # a constant field in the sensor axes [µT]
    for name, val in zip(("mx", "my", "mz"), field_ut):
        raw[name] = val
    raw.to_csv(p, index=False, float_format="%.17g")
    gnss = {"path": str(data / "rtklib_car" / "gnss_1934_sf.pos"), "format": "rtklib-pos"}
    table = _variant_table(p, euler_b_sensor_deg=[0.0, 0.0, 90.0])
    table["columns"] = {**table["columns"], "mag_x": "mx", "mag_y": "my", "mag_z": "mz"}
    d = _load(table, gnss)
    # Rz(90): sensor x -> body y, sensor y -> body -x; |B| unchanged
    np.testing.assert_allclose(d.imu[S.MAG].to_numpy()[0], [3.0, 20.0, 45.0], atol=1e-9)
