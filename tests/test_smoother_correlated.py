"""``aiding.gnss.smoother_correlated_error``: the smoothers' (``ekf-rts``, ``batch``) Gauss-Markov fix-error mode
while the filters' ``correlated_error`` is ``"off"`` (:func:`fgnav.models.gnss_error.smoother_gm_mode`,
:func:`fgnav.backends.smoother_config`)."""

from __future__ import annotations

from dataclasses import replace

import pytest

from fgnav.backends import SMOOTHER_BACKENDS, smoother_config
from fgnav.config import Config, ConfigError
from fgnav.config.sensors import GnssAidingConfig
from fgnav.config.base import from_dict
from fgnav.models.gnss_error import smoother_gm_mode


def _cfg(**gnss) -> Config:
    cfg = Config()
    return replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, **gnss)))


def test_the_smoothers_follow_the_filters_by_default():
    gc = GnssAidingConfig()
    assert gc.correlated_error == "off" and gc.smoother_correlated_error == "same"
    assert smoother_gm_mode(gc) == "off"
    assert smoother_gm_mode(GnssAidingConfig(smoother_correlated_error="fixed")) == "fixed"
    assert set(SMOOTHER_BACKENDS) == {"ekf-rts", "batch"}
    cfg = Config()
    assert smoother_config(cfg) is cfg


@pytest.mark.parametrize("own, filters, expected", [
    ("same", "off", "off"), ("off", "off", "off"), ("reported", "off", "reported"),
    ("fixed", "reported", "reported"), ("same", "fixed", "fixed"), ("off", "reported", "reported"),
])
def test_an_explicit_filter_mode_wins_else_the_smoothers_own(own, filters, expected):
    gc = GnssAidingConfig(correlated_error=filters, smoother_correlated_error=own)
    assert smoother_gm_mode(gc) == expected


def test_lever_arm_estimation_keeps_the_smoothers_white():
    assert smoother_gm_mode(GnssAidingConfig(estimate_lever_arm=True)) == "off"


def test_smoother_config_changes_only_the_mode():
    cfg = _cfg(smoother_correlated_error="fixed")
    out = smoother_config(cfg)
    assert out.aiding.gnss.correlated_error == "fixed"
    assert replace(out.aiding.gnss, correlated_error="off") == cfg.aiding.gnss
    assert out.imu == cfg.imu and out.aiding.policy == cfg.aiding.policy
    same = _cfg(smoother_correlated_error="same")
    assert smoother_config(same) is same


def test_the_key_is_validated():
    cfg = from_dict(Config, {"aiding": {"gnss": {"smoother_correlated_error": "same"}}})
    assert cfg.aiding.gnss.smoother_correlated_error == "same"
    with pytest.raises(ConfigError, match="smoother_correlated_error"):
        from_dict(Config, {"aiding": {"gnss": {"smoother_correlated_error": "always"}}})
