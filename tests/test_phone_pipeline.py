"""The phone pipeline end to end: shipped phone settings + prepare() + the ekf backend on a Moto-X sim drive."""

from __future__ import annotations

import tomllib
import warnings
from dataclasses import replace
from pathlib import Path

import pytest

from fgnav.config import config_from_dict
from fgnav.config.preprocess import PreprocessConfig
from fgnav.pipeline import run

from phone_synth import DECLINATION_DEG, FIELD_UT, INCLINATION_DEG, add_magnetometer, phone_sim

PHONE_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "hguide-motox.toml"


def _phone_cfg(backend: str = "ekf", **mag):
    data = tomllib.loads(PHONE_CONFIG.read_text())
    data["backend"] = backend
    data["preprocess"].setdefault("magnetometer", {}).update(mag)
    data["evaluation"] = {"figures": False}
    return config_from_dict(data, str(PHONE_CONFIG))


@pytest.fixture(scope="module")
def sim_mag():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return add_magnetometer(phone_sim(seed=5))


@pytest.fixture(scope="module")
def runs(sim_mag):
    cfg = _phone_cfg(declination_deg=DECLINATION_DEG, expected_field_ut=FIELD_UT, inclination_deg=INCLINATION_DEG)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with_pre = run(cfg, out_dir=None, progress=False, data=sim_mag)
        without = run(replace(cfg, preprocess=PreprocessConfig()), out_dir=None, progress=False, data=sim_mag)
    return with_pre, without


def test_run_records_every_automatic_choice(runs):
    info = runs[0].metrics["preprocess"]
    assert {"phone_gnss", "clock", "static", "magnetometer"} <= set(info)
    assert info["static"]["applied"] and info["phone_gnss"]["applied"]
    assert isinstance(info["clock"]["offset_s"], float)
    assert isinstance(info["magnetometer"]["usable"], bool)
    assert runs[1].metrics["preprocess"] == {}


def test_magnetic_heading_reaches_the_filter_when_accepted(runs):
    info = runs[0].metrics["preprocess"]["magnetometer"]
    counts = runs[0].solution.info["update_counts"]
    n_heading = sum(v for k, v in counts.items() if k.startswith("heading"))
    assert (n_heading > 0) == info["applied"]


def test_preprocessing_improves_the_phone_solution(runs):
    with_pre, without = runs
    e1 = with_pre.metrics["errors"]["converged"]
    e0 = without.metrics["errors"]["converged"]
    # without the derived velocity and the removed 4 deg/s turn-on gyro bias the phone solution is not usable
    for q in ("heading_deg", "roll_deg", "pitch_deg"):
        assert e1[q]["rms"] < e0[q]["rms"], q
    assert e1["horizontal_m"]["rms"] < e0["horizontal_m"]["rms"]
