"""Every numeric config key rejects a physically absurd value with the key named (issue 17: ``1e300`` or
``gyro_bias_sigma_deg_per_h = 1e200`` passed validation and overflowed inside the estimators)."""

from __future__ import annotations

import dataclasses
import typing

import pytest

from fgnav.config import Config, ConfigError, config_from_dict
from fgnav.config.base import UNIT_BOUNDS, UNITLESS_BOUND, _bound_of

#: an absurd magnitude: beyond every unit bound, still a finite float
ABSURD = 1e200


def _numeric_keys(cls, path: tuple = ()) -> list[tuple[tuple, str]]:
    """(key path, 'scalar' | 'tuple') of every float/int field reachable from ``cls``."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, key = hints[f.name], path + (f.name,)
        subs = [a for a in (tp, *typing.get_args(tp)) if dataclasses.is_dataclass(a)]
        if subs:
            if typing.get_origin(tp) in (tuple, list):
                continue            # lists of tables (sections): checked through their own scalar keys below
            out += _numeric_keys(subs[0], key)
            continue
        text = str(tp)
        if "float" in text or "int" in text:
            out.append((key, "tuple" if typing.get_origin(tp) in (tuple, list) else "scalar"))
    return out


KEYS = _numeric_keys(Config)


def _nested(key: tuple, value) -> dict:
    d: dict = {}
    cur = d
    for k in key[:-1]:
        cur = cur.setdefault(k, {})
    cur[key[-1]] = value
    return d


def test_there_are_many_numeric_keys():
    assert len(KEYS) > 80


@pytest.mark.parametrize("key,shape", KEYS, ids=[".".join(k) for k, _ in KEYS])
def test_absurd_value_names_the_key(key, shape):
    value = [ABSURD, ABSURD, ABSURD] if shape == "tuple" else ABSURD
    if "int" in str(typing.get_type_hints(_owner(key))[key[-1]]) and "float" not in \
            str(typing.get_type_hints(_owner(key))[key[-1]]):
        value = 10 ** 200
    with pytest.raises(ConfigError) as e:
        config_from_dict(_nested(key, value))
    assert ".".join(key) in str(e.value)


def _owner(key: tuple):
    cls = Config
    for k in key[:-1]:
        tp = typing.get_type_hints(cls)[k]
        cls = next(a for a in (tp, *typing.get_args(tp)) if dataclasses.is_dataclass(a))
    return cls


def test_sections_times_are_bounded():
    with pytest.raises(ConfigError, match="evaluation.sections"):
        config_from_dict({"evaluation": {"sections": [{"name": "a", "t_start_s": 0.0, "t_end_s": ABSURD}]}})


@pytest.mark.parametrize("suffix,bound,_", UNIT_BOUNDS)
def test_bound_is_above_every_real_value_and_below_overflow(suffix, bound, _):
    # a bound must leave its square (variances) and its product with a long drive far from float overflow
    assert 1e2 <= bound <= 1e10
    assert _bound_of("x.y" + suffix) == (bound, _)


def test_unitless_bound_applies_to_keys_without_unit():
    assert _bound_of("aiding.gnss.pos_sigma_scale")[0] == UNITLESS_BOUND
