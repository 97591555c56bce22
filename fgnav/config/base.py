"""Typed, validated configuration: frozen dataclasses filled from TOML.

``from_dict(cls, data, key_path)`` builds a dataclass from a dict, rejecting unknown keys and
values of the wrong type with a :class:`ConfigError` that names the full key (``ekf.gating.chi2_prob``).
A dataclass can check ranges in ``__post_init__`` by calling :func:`check`.

Every number read from a file is also checked against the physical bound of its unit (:data:`UNIT_BOUNDS`, chosen
by the key's unit suffix): a value beyond it (``gyro_bias_sigma_deg_per_h = 1e200``) is a typo or a unit error, and
would overflow the estimators' arithmetic.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, Literal, get_args, get_origin


class ConfigError(ValueError):
    """A bad configuration: the message names the key (and the file when known)."""


def check(ok: bool, key: str, message: str) -> None:
    """Raise :class:`ConfigError` for ``key`` unless ``ok``."""
    if not ok:
        raise ConfigError(f"config key '{key}': {message}")


#: key unit suffix -> largest physically meaningful magnitude in that unit (longest suffix first). Generous on
#: purpose: each is about 100× beyond the worst sensor or drive a user could have, far below float overflow.
UNIT_BOUNDS: tuple[tuple[str, float, str], ...] = (
    ("_deg_rthr", 1e2, "an angle random walk above 100 deg/√h"),
    ("_mps_rthr", 1e2, "a velocity random walk above 100 m/s/√h"),
    ("_deg_per_h", 1e6, "a gyro bias above 1e6 deg/h (280 deg/s)"),
    ("_radps", 1e2, "an angular rate above 100 rad/s (the 4000 deg/s full scale is 70 rad/s)"),
    ("_mps2", 1e4, "a specific force above 1000 g"),
    ("_mps", 1e4, "a speed above 10 km/s"),
    ("_ppm", 1e6, "a scale factor above 100 %"),
    ("_mg", 1e5, "an accelerometer bias above 100 g"),
    ("_deg", 1e3, "an angle above 1000 deg"),
    ("_ut", 1e4, "a magnetic field above 10 mT"),
    ("_hz", 1e6, "a rate above 1 MHz"),
    ("_s", 1e10, "a time beyond 1e10 s (GPS seconds are about 1.4e9)"),
    ("_m", 1e8, "a length beyond 1e8 m (far past the Moon's orbit / 4)"),
)
#: bound of a number whose key carries no unit (scales, probabilities, counts, tolerances)
UNITLESS_BOUND = 1e6


def _bound_of(key: str) -> tuple[float, str]:
    """(largest magnitude, what it would mean) for config key ``key`` (its last component, index removed)."""
    name = key.rsplit(".", 1)[-1].split("[", 1)[0]
    for suffix, bound, meaning in UNIT_BOUNDS:
        if name.endswith(suffix):
            return bound, meaning
    return UNITLESS_BOUND, "a unitless setting above 1e6"


def _check_bound(value: float, key: str) -> None:
    bound, meaning = _bound_of(key)
    check(abs(value) <= bound, key, f"{value:g} is not physically meaningful ({meaning}; |value| must be "
                                    f"<= {bound:g})")


def _convert(value: Any, tp: Any, key: str) -> Any:
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin in (typing.Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(errors[0] if errors else f"config key '{key}': bad value {value!r}")
    if origin is Literal:
        allowed = get_args(tp)
        check(value in allowed, key, f"must be one of {list(allowed)}, got {value!r}")
        return value
    if origin in (tuple, list):
        check(isinstance(value, (list, tuple)), key, f"must be a list, got {value!r}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            check(len(value) == len(args), key, f"must have {len(args)} elements, got {len(value)}")
            return tuple(_convert(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
        inner = args[0] if args else Any
        out = [_convert(v, inner, f"{key}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        check(isinstance(value, dict), key, f"must be a table, got {value!r}")
        _, vt = get_args(tp) or (str, Any)
        return {k: _convert(v, vt, f"{key}.{k}") for k, v in value.items()}
    if dataclasses.is_dataclass(tp):
        check(isinstance(value, dict), key, f"must be a table, got {value!r}")
        return from_dict(tp, value, key)
    if tp is float:
        check(isinstance(value, (int, float)) and not isinstance(value, bool), key, f"must be a number, got {value!r}")
        check(math.isfinite(value), key, f"must be a finite number, got {value!r}")
        _check_bound(float(value), key)
        return float(value)
    if tp is int:
        check(isinstance(value, int) and not isinstance(value, bool), key, f"must be an integer, got {value!r}")
        _check_bound(float(value), key)
        return value
    if tp is bool:
        check(isinstance(value, bool), key, f"must be true or false, got {value!r}")
        return value
    if tp is str:
        check(isinstance(value, str), key, f"must be a string, got {value!r}")
        return value
    return value


def from_dict(cls, data: dict, key_path: str = ""):
    """Build dataclass ``cls`` from ``data``; unknown keys and wrong types raise :class:`ConfigError`."""
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = [k for k in data if k not in fields]
    if unknown:
        k = f"{key_path}.{unknown[0]}" if key_path else unknown[0]
        raise ConfigError(f"unknown config key '{k}'; allowed here: {sorted(fields)}")
    kwargs = {}
    for name, value in data.items():
        k = f"{key_path}.{name}" if key_path else name
        kwargs[name] = _convert(value, hints[name], k)
    try:
        return cls(**kwargs)
    except TypeError as e:  # a required field is missing
        raise ConfigError(f"config section '{key_path or '<top>'}': {e}") from None


def to_dict(obj) -> Any:
    """Dataclass (nested) -> plain dict/list structure suitable for TOML/JSON."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    return obj


def dump_toml(data: dict) -> str:
    """Minimal TOML writer for the resolved config (tables, scalars, lists of scalars); ``None`` values are omitted."""
    def fmt(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v) if isinstance(v, int) or v == v else "nan"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(fmt(x) for x in v) + "]"
        raise TypeError(f"cannot write {v!r} to TOML")

    lines: list[str] = []

    def emit(table: dict, prefix: str):
        def is_table_list(v):
            return isinstance(v, (list, tuple)) and v and all(isinstance(x, dict) for x in v)

        scalars = {k: v for k, v in table.items()
                   if not isinstance(v, dict) and v is not None and not is_table_list(v)}
        subs = {k: v for k, v in table.items() if isinstance(v, dict)}
        arrays = {k: v for k, v in table.items() if is_table_list(v)}
        if prefix and (scalars or not (subs or arrays)):
            lines.append(f"\n[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {fmt(v)}")
        for k, items in arrays.items():
            name = f"{prefix}.{k}" if prefix else k
            for item in items:
                lines.append(f"\n[[{name}]]")
                lines.extend(f"{ik} = {fmt(iv)}" for ik, iv in item.items() if iv is not None)
        for k, v in subs.items():
            emit(v, f"{prefix}.{k}" if prefix else k)

    emit(data, "")
    return "\n".join(lines).lstrip("\n") + "\n"
