"""The run configuration: one frozen dataclass per TOML section, loaded with ``tomllib``.

Unknown keys and bad values raise :class:`ConfigError` naming the key. ``[profile] platform`` and ``[imu] grade``
fill defaults from :mod:`.profiles` (defaults < profile < grade < the keys the file states). ``resolved_toml(cfg)`` gives the
complete configuration (defaults filled in) that every run writes next to its results.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

from ..backends import BACKEND_NAMES
from .base import ConfigError, check, dump_toml, from_dict, to_dict
from .dataset import DatasetConfig, OutageProtocol, resolve_stream_paths
from .ekf import EkfConfig
from .evaluation import EvaluationConfig, SectionConfig
from .graph import GraphConfig
from .preprocess import PreprocessConfig
from .profiles import GRADES, PLATFORMS, apply_presets, deep_merge
from .sensors import (MOVED_KEYS, AidingConfig, AidingPolicyConfig, AlignmentConfig, ConstraintConfig,
                      GnssAidingConfig, ImuNoiseConfig, OdometerConfig)

#: the backend names (of the catalogue, :data:`fgnav.backends.CATALOGUE`)
BACKENDS = BACKEND_NAMES


@dataclass(frozen=True)
class ProfileConfig:
    """Section ``[profile]``: the platform whose constraints and detector thresholds fill the defaults
    (:data:`fgnav.config.profiles.PLATFORMS`; keys the config states override them)."""

    platform: Literal["none", "car", "pedestrian", "phone-in-car"] = "none"


@dataclass(frozen=True)
class Config:
    """A complete run configuration."""

    backend: Literal[BACKEND_NAMES] = "ekf"
    profile: ProfileConfig = field(default_factory=ProfileConfig)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    imu: ImuNoiseConfig = field(default_factory=ImuNoiseConfig)
    aiding: AidingConfig = field(default_factory=AidingConfig)
    alignment: AlignmentConfig = field(default_factory=AlignmentConfig)
    ekf: EkfConfig = field(default_factory=EkfConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)
    preprocess: PreprocessConfig = field(default_factory=PreprocessConfig)
    evaluation: EvaluationConfig = field(default_factory=EvaluationConfig)


def _check_moved(data: dict) -> None:
    """A key of :data:`MOVED_KEYS` is an error that names where it went."""
    for old, new in MOVED_KEYS.items():
        node = data
        for part in old.split("."):
            node = node.get(part) if isinstance(node, dict) else None
            if node is None:
                break
        else:
            raise ConfigError(f"config key '{old}' moved to '{new}' (one aiding policy for every backend)")


def config_from_dict(data: dict, source: str = "") -> Config:
    """Build a :class:`Config` from a parsed TOML dict; errors name the key (and ``source``)."""
    try:
        _check_moved(data)
        return from_dict(Config, apply_presets(data))
    except ConfigError as e:
        raise ConfigError(f"{source}: {e}" if source else str(e)) from None


def read_toml(path: Path, chain: tuple = ()) -> dict:
    """Parse ``path``; a top-level ``extends = "other.toml"`` (relative to this file) is loaded first and
    overridden key by key, so that a variant config states only what differs."""
    if not path.is_file():
        raise ConfigError(f"config file {path} does not exist" + (f" (extended by {chain[-1]})" if chain else ""))
    if path.resolve() in chain:
        raise ConfigError(f"{path}: 'extends' forms a cycle")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    except UnicodeDecodeError as e:
        raise ConfigError(f"{path}: not a UTF-8 text file (TOML expected): {e.reason} at byte {e.start}") from None
    resolve_stream_paths(data, path.parent)
    base = data.pop("extends", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"{path}: config key 'extends' must be a file name")
    return deep_merge(read_toml(path.parent / base, chain + (path.resolve(),)), data)


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML config file (with ``extends`` resolved)."""
    path = Path(path)
    data = read_toml(path)
    cfg = config_from_dict(data, str(path))
    if not data:  # an empty file would run the default drive with every untuned default, silently
        raise ConfigError(f"{path}: the config is empty: say which data to use ([dataset] name and kind, or "
                          f"extends = \"<a shipped config>.toml\"; 'fgnav datasets' lists them)")
    return cfg


def resolved_toml(cfg: Config) -> str:
    """The complete configuration as TOML text."""
    return dump_toml(to_dict(cfg))


__all__ = [
    "BACKENDS", "Config", "ConfigError", "DatasetConfig", "OutageProtocol", "ImuNoiseConfig", "AidingConfig",
    "GnssAidingConfig", "ConstraintConfig", "OdometerConfig", "AlignmentConfig", "EkfConfig", "GraphConfig", "EvaluationConfig",
    "SectionConfig", "ProfileConfig", "PLATFORMS", "GRADES", "load_config", "config_from_dict", "resolved_toml", "check", "replace",
]
