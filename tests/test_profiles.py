"""Platform profiles and IMU grade presets: precedence defaults < profile < grade < explicit keys, the preset
values, the shipped configs that use them."""

from __future__ import annotations

import tomllib

import pytest

from fgnav.config.profiles import GRADE_STATE_MODELS
from fgnav.config import (GRADES, PLATFORMS, Config, ConfigError, config_from_dict, load_config, resolved_toml)
from fgnav.pipeline import get_config, resolve_config_path
from fgnav.sim import imu as sim_imu

#: relative tolerance of a grade figure against the simulator preset it copies (rounded to 4 digits in the table)
RTOL_GRADE = 1e-3
#: a consumer grade worth scale-factor states: sensitivity tolerance of at least 1 % (10 000 ppm)
CONSUMER_SF_MIN_PPM = 1.0e4
DEFAULT = Config()


def test_no_profile_no_grade_is_the_defaults():
    assert config_from_dict({}) == DEFAULT
    assert config_from_dict({"profile": {"platform": "none"}, "imu": {"grade": "none"}}) == DEFAULT


def test_profile_sets_its_keys_and_an_explicit_key_wins():
    car = config_from_dict({"profile": {"platform": "car"}})
    cc = car.aiding.constraints
    assert cc.policy == "always" and cc.nhc and cc.estimate_mounting and cc.estimate_nhc_point
    # untouched keys keep the defaults
    assert cc.zupt_sigma_mps == DEFAULT.aiding.constraints.zupt_sigma_mps and car.imu == DEFAULT.imu
    own = config_from_dict({"profile": {"platform": "car"}, "aiding": {"constraints": {"estimate_nhc_point": False,
                                                                                      "policy": "thesis"}}})
    assert not own.aiding.constraints.estimate_nhc_point and own.aiding.constraints.policy == "thesis"
    assert own.aiding.constraints.estimate_mounting  # the rest of the profile still applies


def test_pedestrian_alignment_and_detector_thresholds():
    ped = config_from_dict({"profile": {"platform": "pedestrian"}})
    assert ped.alignment.min_speed_mps < 1.0 < DEFAULT.alignment.min_speed_mps  # walking speed 1.2-1.5 m/s
    assert ped.alignment.static_min_s < DEFAULT.alignment.static_min_s
    assert not ped.aiding.constraints.nhc
    assert ped.aiding.constraints.zupt_gyro_std_radps > DEFAULT.aiding.constraints.zupt_gyro_std_radps  # body sway


def test_phone_in_car_estimates_a_wide_mounting():
    ph = config_from_dict({"profile": {"platform": "phone-in-car"}}).aiding.constraints
    assert ph.estimate_mounting and ph.mounting_sigma_deg > DEFAULT.aiding.constraints.mounting_sigma_deg


def test_grade_over_profile_and_explicit_over_grade():
    cfg = config_from_dict({"profile": {"platform": "car"},
                            "imu": {"grade": "tactical", "gyro_arw_deg_rthr": 0.5}})
    assert cfg.imu.gyro_arw_deg_rthr == 0.5  # explicit
    assert cfg.imu.acc_vrw_mps_rthr == GRADES["tactical"]["acc_vrw_mps_rthr"]  # grade
    assert cfg.imu.noise_inflation == DEFAULT.imu.noise_inflation  # default (no grade sets it)


def test_consumer_grade_estimates_scale_factors_unless_stated():
    """A consumer MEMS's 1-3 % sensitivity tolerance is estimated (21 states); an explicit n_states wins, and the
    other grades keep the 15-state model."""
    assert config_from_dict({"imu": {"grade": "consumer"}}).ekf.n_states == 21
    assert config_from_dict({"imu": {"grade": "consumer"}, "ekf": {"n_states": 15}}).ekf.n_states == 15
    for grade in ("industrial", "tactical", "navigation", "none"):
        assert config_from_dict({"imu": {"grade": grade}}).ekf.n_states == 15, grade
    assert GRADES["consumer"]["gyro_sf_sigma_ppm"] >= CONSUMER_SF_MIN_PPM


def test_grades_are_ordered_by_class():
    keys = ("gyro_arw_deg_rthr", "gyro_bias_sigma_deg_per_h", "gyro_turn_on_sigma_deg_per_h", "acc_turn_on_sigma_mg",
            "gyro_sf_sigma_ppm")
    order = ("consumer", "industrial", "tactical", "navigation")
    for k in keys:
        vals = [GRADES[g][k] for g in order]
        # each class is better than the one before, except ARW: industrial MEMS (HG4930 0.04) beat the LN-200's
        # 0.07 deg/√h white noise; its bias stability is what makes the LN-200 tactical
        if k == "gyro_arw_deg_rthr":
            vals = [vals[0], vals[2], vals[3]]
        assert all(a > b for a, b in zip(vals, vals[1:])), k


@pytest.mark.parametrize("grade, model", [("tactical", sim_imu.LN200), ("industrial", sim_imu.HG4930),
                                          ("consumer", sim_imu.CONSUMER)])
def test_grades_match_the_simulator_presets(grade, model):
    ref = model.to_noise_config()
    for k, v in GRADES[grade].items():
        assert v == pytest.approx(getattr(ref, k), rel=RTOL_GRADE), k


def test_unknown_names_are_errors_naming_the_key():
    with pytest.raises(ConfigError, match=r"profile.platform.*'boat'"):
        config_from_dict({"profile": {"platform": "boat"}})
    with pytest.raises(ConfigError, match=r"imu.grade.*'military'"):
        config_from_dict({"imu": {"grade": "military"}})
    for table in (*PLATFORMS.values(), *({"imu": g} for g in GRADES.values()), *GRADE_STATE_MODELS.values()):
        config_from_dict(table)  # every preset key is a real config key with a valid value


def test_resolved_config_round_trips(tmp_path):
    cfg = config_from_dict({"profile": {"platform": "pedestrian"}, "imu": {"grade": "consumer"},
                            "alignment": {"static_min_s": 2.0}})
    text = resolved_toml(cfg)
    data = tomllib.loads(text)
    assert data["profile"]["platform"] == "pedestrian" and data["imu"]["grade"] == "consumer"
    assert data["alignment"]["static_min_s"] == 2.0 and data["alignment"]["min_speed_mps"] == 0.8
    (tmp_path / "r.toml").write_text(text)
    assert load_config(tmp_path / "r.toml") == cfg


def test_explicit_key_in_an_extended_file_wins(tmp_path):
    (tmp_path / "base.toml").write_text('[aiding.constraints]\nnhc_sigma_lateral_mps = 0.07\n')
    (tmp_path / "child.toml").write_text('extends = "base.toml"\n[profile]\nplatform = "car"\n')
    assert load_config(tmp_path / "child.toml").aiding.constraints.nhc_sigma_lateral_mps == 0.07


def test_kitti_config_is_profile_grade_and_documented_noise():
    cfg = get_config("kitti")
    assert cfg.profile.platform == "car" and cfg.imu.grade == "industrial"
    assert cfg.dataset.options == {"position_noise_m": 1.5, "seed": 1}
    # gtsam/Data/KittiEquivBiasedImu_metadata.txt: 0.01 m/s²/√Hz, 1.75e-4 rad/s/√Hz
    assert cfg.imu.acc_vrw_mps_rthr == pytest.approx(0.01 * 60.0)
    assert cfg.imu.gyro_arw_deg_rthr == pytest.approx(1.75e-4 * 180.0 / 3.141592653589793 * 60.0, rel=0.01)
    text = resolve_config_path("kitti").read_text()
    sections = {k for k in tomllib.loads(text)}
    assert sections == {"backend", "profile", "dataset", "imu"}  # nothing else stated
