"""Bad configuration: unknown keys, wrong types, impossible values (negative/zero sigmas), unreadable files and
dataset options of the wrong type all give a :class:`ConfigError` naming the key (and the file).

The fields are found by walking the config dataclasses, so new sections and keys are covered as they appear.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from pathlib import Path

import pytest

from fgnav.config import Config, ConfigError, DatasetConfig, config_from_dict, load_config
from fgnav.datasets import load_dataset


def _leaves(cls, path=()):
    """(key path, type) of every non-dataclass field under ``cls``."""
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints[f.name]
        if dataclasses.is_dataclass(tp):
            yield from _leaves(tp, path + (f.name,))
        else:
            yield path + (f.name,), tp


def _sections(cls, path=()):
    yield path
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            yield from _sections(hints[f.name], path + (f.name,))


def _nest(path, value) -> dict:
    d = value
    for k in reversed(path):
        d = {k: d}
    return d


def _is_float(tp) -> bool:
    return tp is float or (typing.get_origin(tp) in (typing.Union, __import__("types").UnionType)
                           and float in typing.get_args(tp))


LEAVES = list(_leaves(Config))
SECTIONS = list(_sections(Config))
FLOATS = [".".join(p) for p, tp in LEAVES if _is_float(tp)]
#: standard deviations and noise densities: must be > 0
SIGMAS = [k for k in FLOATS if any(w in k.rsplit(".", 1)[-1] for w in ("sigma", "_std_", "_arw_", "_vrw_"))]
#: documented exceptions: a zero scale-factor sigma holds the scale factors fixed (``>= 0`` in ImuNoiseConfig)
ZERO_SIGMA_ALLOWED = {"imu.gyro_sf_sigma_ppm", "imu.acc_sf_sigma_ppm"}


def _rejects(key: str, value) -> ConfigError | None:
    try:
        config_from_dict(_nest(tuple(key.split(".")), value))
    except ConfigError as e:
        return e
    return None


def test_the_walk_finds_the_sigmas():
    assert len(SIGMAS) >= 20 and "imu.gyro_arw_deg_rthr" in SIGMAS and "alignment.sigma_pos_m" in SIGMAS


@pytest.mark.parametrize("section", [".".join(s) for s in SECTIONS])
def test_unknown_key_in_every_section_is_named(section):
    key = f"{section}.no_such_key" if section else "no_such_key"
    with pytest.raises(ConfigError, match=rf"unknown config key '{key}'"):
        config_from_dict(_nest(tuple(key.split(".")), 1.0))


@pytest.mark.parametrize("key", SIGMAS)
def test_negative_sigma_is_an_error_naming_the_key(key):
    err = _rejects(key, -1.0)
    assert err is not None, f"{key} = -1.0 accepted"
    assert key in str(err)


@pytest.mark.parametrize("key", [k for k in SIGMAS if k not in ZERO_SIGMA_ALLOWED])
def test_zero_sigma_is_an_error_naming_the_key(key):
    err = _rejects(key, 0.0)
    assert err is not None, f"{key} = 0.0 accepted"
    assert key in str(err)


@pytest.mark.parametrize("key", SIGMAS)
def test_nan_sigma_is_an_error_naming_the_key(key):
    err = _rejects(key, math.nan)
    assert err is not None and key in str(err)


def test_infinite_sigmas_are_errors():
    accepted = [k for k in SIGMAS if _rejects(k, math.inf) is None]
    assert not accepted, f"inf accepted for {accepted}"


@pytest.mark.parametrize("key, value", [("alignment.max_yaw_rate_radps", -1.0), ("alignment.max_yaw_rate_radps", 0.0),
                                        ("alignment.static_min_s", -1.0),
                                        ("dataset.outages.start_after_first_fix_s", math.nan)])
def test_impossible_alignment_and_outage_values_are_errors(key, value):
    assert _rejects(key, value) is not None


def _wrong_value(tp):
    """A value of the wrong type for a field of type ``tp``."""
    if tp is str:
        return 1.5
    if typing.get_origin(tp) is typing.Literal:
        return "no-such-choice"
    if typing.get_origin(tp) in (list, tuple, dict):
        return "abc"
    if tp is bool:
        return "yes"
    return "abc"


@pytest.mark.parametrize("key, tp", [(".".join(p), tp) for p, tp in LEAVES if tp is not typing.Any],
                         ids=[".".join(p) for p, tp in LEAVES if tp is not typing.Any])
def test_wrong_type_is_an_error_naming_the_key(key, tp):
    if key == "dataset.options":
        pytest.skip("free-form table checked by the loaders (below)")
    err = _rejects(key, _wrong_value(tp))
    assert err is not None, f"{key} = {_wrong_value(tp)!r} accepted"
    assert key.split(".")[-1] in str(err)


# -------------------------------------------------------------------------------------------------- files
def test_missing_file_and_folder_name_the_path(tmp_path):
    with pytest.raises(ConfigError, match=rf"config file {tmp_path}/none.toml does not exist"):
        load_config(tmp_path / "none.toml")
    with pytest.raises(ConfigError, match=rf"config file {tmp_path} does not exist"):
        load_config(tmp_path)


def test_bad_toml_names_file_and_line(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text('backend = "ekf"\n[imu\ngyro_arw_deg_rthr = 0.1\n')
    with pytest.raises(ConfigError, match=rf"{p}: not valid TOML: .*line 2"):
        load_config(p)


def test_error_inside_a_file_names_file_and_key(tmp_path):
    p = tmp_path / "neg.toml"
    p.write_text("[aiding.gnss]\npos_sigma_floor_m = -0.5\n")
    with pytest.raises(ConfigError, match=rf"{p}: config key 'aiding.gnss.pos_sigma_floor_m': must be > 0"):
        load_config(p)


@pytest.mark.parametrize("text", ["", "# nothing\n\n"])
def test_empty_config_is_refused_naming_what_is_missing(tmp_path, text):
    """An empty config used to run the default drive with untuned defaults (2.43 m instead of 0.15 m)."""
    p = tmp_path / "empty.toml"
    p.write_text(text)
    with pytest.raises(ConfigError, match=rf"{p}: the config is empty: say which data to use \(\[dataset\]"):
        load_config(p)


def test_binary_file_is_a_config_error_naming_the_file(tmp_path):
    p = tmp_path / "bin.toml"
    p.write_bytes(bytes(range(256)))
    with pytest.raises(ConfigError, match=str(p)):
        load_config(p)


# ----------------------------------------------------------------------------------------- dataset options
@pytest.mark.parametrize("kind, options, key", [
    ("hguide", {"drive": 5}, "drive"), ("hguide", {"root": 5}, "root"), ("hguide", {"hill": True}, "hill"),
    ("kitti", {"anchor_lla": "abc"}, "anchor_lla"), ("kitti", {"anchor_lla": 5}, "anchor_lla"),
    ("kitti", {"anchor_lla": [49.0, 8.4]}, "anchor_lla"), ("kitti", {"sigma_m": "x"}, "sigma_m"),
    ("kitti", {"sigma_m": -1.0}, "sigma_m"), ("kitti", {"sigma_m": 0.0}, "sigma_m"), ("kitti", {"folder": 5}, "folder"),
    ("kfgins", {"imu": "a", "gnss": "b"}, "week"), ("kfgins", {"imu": "a", "gnss": "b", "week": "2300"}, "week"),
    ("kfgins", {"imu": "a", "gnss": "b", "week": 2300.5}, "week"),
    ("kfgins", {"imu": 5, "gnss": "b", "week": 1}, "imu"),
    ("kfgins", {"imu": "a", "gnss": "b", "week": 1, "rate_hz": "x"}, "rate_hz"),
    ("kfgins", {"imu": "a", "gnss": "b", "week": 1, "rate_hz": -100.0}, "rate_hz"),
    ("kfgins", {"imu": "a", "gnss": "b", "week": 1, "lever_arm_b_m": "abc"}, "lever_arm_b_m"),
    ("kfgins", {"imu": "a", "gnss": "b", "week": 1, "lever_arm_b_m": [0, 0]}, "lever_arm_b_m"),
    ("rtklib-car", {"time_offset_s": "x"}, "time_offset_s"), ("rtklib-car", {"folder": 5}, "folder"),
    ("sim", {"no_such_option": 1}, "no_such_option"), ("sim", {"imu_grade": "brick"}, "imu_grade"),
])
def test_dataset_option_of_wrong_type_or_value_is_named(kind, options, key):
    with pytest.raises(ConfigError, match=rf"config key 'dataset\.options\.{key}'"):
        load_dataset(DatasetConfig(name="x", kind=kind, options=options))


@pytest.mark.parametrize("kind, options", [("sim", {"seed": "x"}), ("rtklib-car-spp", {"seed": [1]})])
def test_synthetic_dataset_option_errors_name_the_key(kind, options):
    with pytest.raises(ConfigError, match=r"config key 'dataset\.options\."):
        load_dataset(DatasetConfig(name="x", kind=kind, options=options))


def test_unknown_dataset_kind_names_the_key():
    with pytest.raises(ValueError, match=r"config key 'dataset.kind': unknown dataset kind 'nope'"):
        load_dataset(DatasetConfig(name="x", kind="nope"))


def test_missing_data_folder_names_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(Path(tmp_path) / "none")):
        load_dataset(DatasetConfig(name="x", kind="rtklib-car", options={"folder": str(tmp_path / "none")}))
