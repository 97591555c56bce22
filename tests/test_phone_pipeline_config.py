"""One configuration for all phone sets (issue 6): the phone configs share every estimation setting."""

from __future__ import annotations

from pathlib import Path

import pytest

from fgnav.config import load_config, to_dict
from fgnav.config.preprocess import PreprocessConfig

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PHONE_SETS = ("hguide-motox", "nagoya-motox")
#: sections allowed to differ between phone configs (what data, how it is scored)
PER_SET_SECTIONS = {"dataset", "evaluation"}


def _sections(name: str) -> dict:
    d = to_dict(load_config(CONFIGS / f"{name}.toml"))
    return {k: v for k, v in d.items() if k not in PER_SET_SECTIONS}


@pytest.mark.parametrize("other", PHONE_SETS[1:])
def test_phone_configs_share_every_estimation_section(other):
    ref, cand = _sections(PHONE_SETS[0]), _sections(other)
    assert set(ref) == set(cand)
    for section in ref:
        assert cand[section] == ref[section], f"[{section}] differs between {PHONE_SETS[0]} and {other}"


def test_phone_configs_use_the_phone_preprocessing():
    pre = load_config(CONFIGS / f"{PHONE_SETS[0]}.toml").preprocess
    assert pre.static.seed_biases and pre.phone_gnss.derive_velocity


def test_other_shipped_configs_keep_preprocessing_off():
    others = [p for p in sorted(CONFIGS.glob("*.toml")) if p.stem not in PHONE_SETS]
    assert others
    for p in others:
        assert load_config(p).preprocess == PreprocessConfig(), p.name
