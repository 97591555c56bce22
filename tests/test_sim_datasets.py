"""The benchmark sets: deterministic for a seed, the documented contents, outage windows, KF-GINS export."""

import importlib.util
from pathlib import Path
import warnings

import numpy as np
import pandas as pd
import pytest

from fgnav import frames
from fgnav import schema as S
from fgnav.config import ConfigError, DatasetConfig, load_config
from fgnav.constants import DEG
from fgnav.datasets import load_dataset, data_dir
from fgnav.io import kfgins
from fgnav.pipeline import REPO_CONFIGS
from fgnav.sim import gnss as simgnss
from fgnav.sim import imu as simimu

NAGOYA = data_dir() / "nagoya_urban"
RTKLIB = data_dir() / "rtklib_car"
HAVE_ONAVDATA = importlib.util.find_spec("onavdata") is not None


def _bench_generate():
    """``generate`` of ``bench/generate_sets.py`` (a bench tool, not part of the package)."""
    path = Path(__file__).resolve().parents[1] / "bench" / "generate_sets.py"
    spec = importlib.util.spec_from_file_location("bench_generate_sets", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.generate
META_KEYS = ("source", "truth_source", "imu_grade", "seed")
ATOL_EXACT_M = 1e-6  # perfect GNSS: fix = antenna truth to 1 µm


def _load(name_or_cfg):
    cfg = load_config(REPO_CONFIGS / f"{name_or_cfg}.toml").dataset if isinstance(name_or_cfg, str) else name_or_cfg
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.InputWarning)
        return load_dataset(cfg)


def _horizontal_error_m(fixes, truth):
    e = simgnss.error_series(fixes, truth)
    return np.hypot(e["err_east_m"], e["err_north_m"]).to_numpy()


def _short_sim(seed, **extra):
    return DatasetConfig(name="short", kind="sim", options={"duration_s": 400.0, "imu_grade": "ln200",
                                                           "gnss_model": "spp", "seed": seed, **extra})


def test_sim_set_is_deterministic_for_a_seed():
    a, b, c = _load(_short_sim(3)), _load(_short_sim(3)), _load(_short_sim(4))
    pd.testing.assert_frame_equal(a.imu, b.imu)
    pd.testing.assert_frame_equal(a.gnss, b.gnss)
    pd.testing.assert_frame_equal(a.truth, b.truth)
    assert not np.allclose(a.imu[S.GYRO].to_numpy(), c.imu[S.GYRO].to_numpy(), rtol=0, atol=0)
    assert not np.allclose(a.gnss[S.LAT].to_numpy(), c.gnss[S.LAT].to_numpy(), rtol=0, atol=0)
    for key in META_KEYS:
        assert key in a.meta
    assert a.meta["seed"] == 3 and a.meta["imu_grade"] == "ln200"
    # GPS seconds (~1.4e9 s) carry 0.24 µs resolution: Δt = 5 ms to 5e-5 relative
    assert a.imu_rate_hz == pytest.approx(200.0, rel=1e-4) and a.gnss_rate_hz == pytest.approx(1.0)


def test_unknown_option_names_the_key():
    with pytest.raises(ConfigError, match="dataset.options.speed"):
        _load(DatasetConfig(name="x", kind="sim", options={"speed": 3}))
    with pytest.raises(ConfigError, match="dataset.options.imu_grade"):
        _load(DatasetConfig(name="x", kind="sim", options={"imu_grade": "gold", "duration_s": 200.0}))


def test_sim_noise_free_is_a_perfect_30_minute_drive():
    d = _load("sim-noise-free")
    assert d.duration_s == pytest.approx(1800.0, abs=1.0)
    assert d.imu_rate_hz == pytest.approx(200.0, rel=1e-4)
    assert d.meta["imu_grade"] == "perfect" and d.meta["gnss_model"] == "perfect"
    truth = d.truth
    t = d.gnss[S.T].to_numpy()
    assert np.all(d.gnss[S.POS_SIGMA].to_numpy() == 0.01) and np.all(d.gnss[S.VEL_SIGMA].to_numpy() == 0.01)
    speed = np.hypot(truth[S.VEL[0]], truth[S.VEL[1]]).to_numpy()
    assert np.mean(speed < 1e-6) > 0.1  # stops and the initial standstill
    assert truth[S.H].max() - truth[S.H].min() > 20.0  # hills
    assert np.sum(np.abs(np.diff(np.unwrap(truth["heading_deg"].to_numpy() * DEG)))) > 4 * np.pi  # turns, figure-8
    # the same drive rebuilt: GNSS = antenna truth exactly, and the IMU equals a perfect synthesis
    from fgnav.datasets.synthetic import SIM_ANCHOR_LLA, SIM_T0_S
    from fgnav.sim import car_drive

    traj = car_drive((SIM_ANCHOR_LLA[0] * DEG, SIM_ANCHOR_LLA[1] * DEG, SIM_ANCHOR_LLA[2]), t_start_s=SIM_T0_S,
                     duration_s=1800.0, heading0_deg=30.0)
    pos, _, _ = simgnss.antenna_truth(traj, t, d.lever_arm_b_m)
    p_fix = frames.lla_to_ecef(d.gnss[S.LAT].to_numpy() * DEG, d.gnss[S.LON].to_numpy() * DEG, d.gnss[S.H])
    np.testing.assert_allclose(p_fix, pos, atol=ATOL_EXACT_M, rtol=0)
    imu = simimu.perfect_imu(traj, 200.0, t_end_s=traj.t_start_s + 10.0)
    np.testing.assert_allclose(d.imu[S.GYRO + S.ACC].to_numpy()[:len(imu)], imu[S.GYRO + S.ACC].to_numpy(),
                               atol=1e-12, rtol=0)


def test_generate_writes_kfgins_files_that_read_back(tmp_path):
    cfg_path = tmp_path / "tiny-sim.toml"
    cfg_path.write_text('[dataset]\nname = "tiny-sim"\nkind = "sim"\n'
                        'options = { duration_s = 200.0, imu_grade = "motox", gnss_model = "spp", seed = 5 }\n')
    paths = _bench_generate()(str(cfg_path), seed=6, out_dir=tmp_path / "out")
    d = _load(DatasetConfig(name="tiny-sim", kind="sim", options={"duration_s": 200.0, "imu_grade": "motox",
                                                                   "gnss_model": "spp", "seed": 6}))
    import json

    meta = json.loads(open(paths["meta"]).read())
    assert meta["seed"] == 6
    week = meta["kfgins_gps_week"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.InputWarning)
        imu = kfgins.read_kfgins_imu(paths["imu"], week, rate_hz=d.imu_rate_hz)
    np.testing.assert_allclose(imu[S.T], d.imu[S.T], atol=1e-9, rtol=0)
    np.testing.assert_allclose(imu[S.GYRO + S.ACC].to_numpy()[1:], d.imu[S.GYRO + S.ACC].to_numpy()[1:],
                               rtol=1e-9, atol=1e-12)
    gnss = kfgins.read_kfgins_gnss(paths["gnss"], week)
    np.testing.assert_allclose(gnss[[S.LAT, S.LON, S.H]], d.gnss[[S.LAT, S.LON, S.H]], rtol=0, atol=1e-9)
    nav = kfgins.read_kfgins_nav(paths["truth_nav"])
    np.testing.assert_allclose(nav[S.H], d.truth[S.H], atol=1e-9, rtol=0)


@pytest.mark.skipif(not HAVE_ONAVDATA, reason="needs the onavdata package (HGuide drives)")
def test_hguide_hill_outage_windows():
    d = _load("hguide-hill-outage")
    w = [(a - d.t_display0_s, b - d.t_display0_s) for a, b in d.outages]
    assert len(w) == 3
    # issue 3: windows about 189-249, 369-429, 549-609 s of system time
    for (a, b), expect in zip(w, (189.0, 369.0, 549.0)):
        assert a == pytest.approx(expect, abs=1.5)
        assert b - a == pytest.approx(60.0)
    assert len(d.gnss_available()) < len(d.gnss) - 170


def test_rtklib_car_spp_set():
    d = _load("rtklib-car")
    assert d.gnss_rate_hz == pytest.approx(1.0)
    assert np.all(np.diff(d.gnss[S.T].to_numpy()) > 0.99)
    assert np.all(d.gnss["quality"] == 5)
    model = simgnss.SPP
    np.testing.assert_allclose(d.gnss[S.POS_SIGMA[0]], model.pos_sigma_h_m)
    assert d.truth is not None and len(d.truth) > 3 * len(d.gnss)  # truth = the 4 Hz RTK track
    err = _horizontal_error_m(d.gnss, d.truth)
    # added errors: per axis √(0.4² + 1²) ≈ 1.08 m -> horizontal RMS ≈ 1.5 m; 550 s is only ~5 correlation
    # times of the 120 s bias, so only the order of magnitude is checked
    assert 0.5 < np.sqrt(np.mean(err**2)) < 4.0
    assert d.meta["seed"] == 1 and "truth_source" in d.meta


def test_nagoya_sets_carry_the_real_fixes_and_a_synthetic_imu():
    from fgnav.io.nagoya import read_nagoya_fixes, read_nagoya_reference

    fixes = read_nagoya_fixes(NAGOYA / "rover_1Hz_spp.pos")
    ref = read_nagoya_reference(NAGOYA / "reference.csv")
    for name, grade, rate in (("nagoya-ln200", "ln200", 200.0), ("nagoya-motox", "motox", 25.51)):
        d = _load(name)
        assert d.meta["imu_grade"] == grade
        assert d.imu_rate_hz == pytest.approx(rate, rel=0.01)
        tf = fixes[S.T].to_numpy()
        np.testing.assert_array_equal(d.gnss[S.T].to_numpy(), tf[tf > ref[S.T].iloc[0]])
        # truth = the POS LV reference (the fitted trajectory): centimetres from it
        err = _horizontal_error_m(ref.assign(**{c: 1.0 for c in S.POS_SIGMA}), d.truth)
        assert np.sqrt(np.mean(err**2)) < 0.05
    # the synthetic IMU is the reference trajectory's: same seed, same IMU
    d2 = _load("nagoya-motox")
    pd.testing.assert_frame_equal(d.imu, d2.imu)


@pytest.mark.skipif(not HAVE_ONAVDATA, reason="needs the onavdata package (HGuide drives)")
def test_hguide_motox_phone_set():
    d = _load("hguide-motox")
    assert d.meta["imu_grade"] == "motox" and d.meta["gnss_model"] == "phone"
    assert d.imu_rate_hz == pytest.approx(25.5, abs=0.2)
    assert not any(c in d.gnss.columns for c in S.VEL)
    hacc = d.gnss[S.HACC].to_numpy()
    assert hacc.min() >= 6.0 and hacc.max() <= 10.0
    np.testing.assert_allclose(d.gnss[S.POS_SIGMA[2]], 2.0 * hacc)
    err = _horizontal_error_m(d.gnss, d.truth)
    # accuracy = 68 % radius; over one drive (~10 correlation times) the share inside is loosely 68 %
    assert 0.4 < np.mean(err < hacc) < 0.9
    dt = np.diff(d.imu[S.T].to_numpy())
    assert np.std(dt) > 1e-3  # jittery time stamps


def test_imu_rate_override_and_grade_option():
    traj_cfg = _short_sim(1, imu_grade="hg4930", imu_rate_hz=50.0, duration_s=200.0)
    d = _load(traj_cfg)
    assert d.imu_rate_hz == pytest.approx(50.0, rel=1e-4)
    assert d.meta["imu_grade"] == "hg4930"
    assert simimu.grade("hg4930").rate_hz == 100.0


def test_sim_with_transplanted_urban_errors():
    d = _load(DatasetConfig(name="urban-sim", kind="sim", options={
        "duration_s": 1200.0, "imu_grade": "perfect", "imu_rate_hz": 10.0, "gnss_errors": "nagoya"}))
    from fgnav.datasets.synthetic import SIM_ANCHOR_LLA, SIM_T0_S
    from fgnav.sim import car_drive

    traj = car_drive((SIM_ANCHOR_LLA[0] * DEG, SIM_ANCHOR_LLA[1] * DEG, SIM_ANCHOR_LLA[2]), t_start_s=SIM_T0_S,
                     duration_s=1200.0, heading0_deg=30.0)
    ant = traj.truth(np.arange(traj.t_start_s, traj.t_end_s, 0.1), lever_arm_b_m=d.lever_arm_b_m)
    st = simgnss.fix_error_stats(d.gnss, ant)
    assert st.horiz_rms_m == pytest.approx(9.8, abs=0.05)  # the Nagoya figures (data/nagoya_urban/README.md)
    assert st.horiz_p95_m == pytest.approx(13.9, abs=0.05)
    assert len(st.gaps_s) == 6
    assert d.meta["gnss_model"] == "nagoya"
