"""Config loading: defaults, round trip of the resolved TOML, errors that name the key."""

import re
import tomllib

import pytest

from fgnav.config import Config, ConfigError, config_from_dict, load_config, resolved_toml
from fgnav.pipeline import REPO_CONFIGS, get_config


def test_defaults_round_trip_through_resolved_toml():
    cfg = Config()
    assert config_from_dict(tomllib.loads(resolved_toml(cfg))) == cfg


@pytest.mark.parametrize("data, key", [
    ({"ekf": {"nstates": 15}}, "ekf.nstates"),
    ({"aiding": {"gnss": {"lever_arm": [0, 0, 1]}}}, "aiding.gnss.lever_arm"),
    ({"colour": "red"}, "colour"),
])
def test_unknown_key_is_named(data, key):
    with pytest.raises(ConfigError, match=f"unknown config key '{key}'"):
        config_from_dict(data)


@pytest.mark.parametrize("data, key, what", [
    ({"imu": {"gyro_arw_deg_rthr": -1.0}}, "imu.gyro_arw_deg_rthr", "must be > 0"),
    ({"imu": {"gyro_arw_deg_rthr": 0.0}}, "imu.gyro_arw_deg_rthr", "must be > 0"),
    ({"imu": {"bias_tau_s": "long"}}, "imu.bias_tau_s", "must be a number"),
    ({"backend": "kalman"}, "backend", "must be one of"),
    ({"ekf": {"n_states": 16}}, "ekf.n_states", "must be one of"),
    ({"aiding": {"gnss": {"lever_arm_b_m": [0, 1]}}}, "aiding.gnss.lever_arm_b_m", "3 elements"),
    ({"aiding": {"gnss": {"pos_sigma_floor_m": 0.0}}}, "aiding.gnss.pos_sigma_floor_m", "must be > 0"),
    ({"aiding": {"constraints": {"nhc": "yes"}}}, "aiding.constraints.nhc", "true or false"),
    ({"evaluation": {"sections": [{"name": "a", "t_start_s": 10.0, "t_end_s": 5.0}]}},
     "evaluation.sections[a].t_end_s", "must be > t_start_s"),
])
def test_bad_values_name_the_key(data, key, what):
    with pytest.raises(ConfigError, match=re.escape(f"'{key}'") + ".*" + what):
        config_from_dict(data)


def test_bad_toml_and_missing_file_name_the_file(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("backend = \n")
    with pytest.raises(ConfigError, match="bad.toml: not valid TOML"):
        load_config(bad)
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(tmp_path / "missing.toml")
    typo = tmp_path / "typo.toml"
    typo.write_text("[imu]\ngyro_arw = 0.1\n")
    with pytest.raises(ConfigError, match=r"typo.toml.*imu.gyro_arw"):
        load_config(typo)


def test_every_shipped_config_loads():
    paths = sorted(REPO_CONFIGS.glob("*.toml"))
    assert any(p.stem == "hguide-hill" for p in paths)
    for p in paths:
        cfg = load_config(p)
        assert cfg.dataset.name == p.stem, f"{p}: dataset.name must equal the file name"


def test_default_config_is_hguide_hill():
    cfg = get_config(None)
    assert cfg.dataset.name == "hguide-hill" and cfg.dataset.kind == "hguide"
    assert get_config(None, "gnss").backend == "gnss"
    with pytest.raises(ConfigError, match="unknown backend"):
        get_config(None, "particle")


def test_extends_overrides_key_by_key(tmp_path):
    (tmp_path / "base.toml").write_text('backend = "ekf"\n[imu]\ngyro_arw_deg_rthr = 0.5\nacc_vrw_mps_rthr = 0.2\n')
    (tmp_path / "child.toml").write_text('extends = "base.toml"\n[imu]\nacc_vrw_mps_rthr = 0.3\n')
    cfg = load_config(tmp_path / "child.toml")
    assert cfg.imu.gyro_arw_deg_rthr == 0.5 and cfg.imu.acc_vrw_mps_rthr == 0.3 and cfg.backend == "ekf"
    (tmp_path / "loop.toml").write_text('extends = "loop.toml"\n')
    with pytest.raises(ConfigError, match="cycle"):
        load_config(tmp_path / "loop.toml")
    (tmp_path / "orphan.toml").write_text('extends = "nowhere.toml"\n')
    with pytest.raises(ConfigError, match="nowhere.toml does not exist"):
        load_config(tmp_path / "orphan.toml")


def test_outage_variant_differs_from_the_default_only_in_dataset():
    a, b = get_config("hguide-hill"), get_config("hguide-hill-outage")
    assert b.dataset.outages.duration_s == 60.0 and b.dataset.name == "hguide-hill-outage"
    assert (a.imu, a.aiding, a.alignment, a.ekf, a.graph) == (b.imu, b.aiding, b.alignment, b.ekf, b.graph)
