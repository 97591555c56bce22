"""Loader options (``[dataset] options = {...}``): defaults, and unknown keys as errors naming the key."""

from __future__ import annotations

from ..config import ConfigError, DatasetConfig


def dataset_options(cfg: DatasetConfig, allowed: dict) -> dict:
    """``cfg.options`` over the defaults ``allowed``; unknown keys are errors naming the key."""
    unknown = sorted(set(cfg.options) - set(allowed))
    if unknown:
        raise ConfigError(f"config key 'dataset.options.{unknown[0]}': unknown option for dataset kind "
                          f"{cfg.kind!r}; allowed: {sorted(allowed)}")
    return {**allowed, **cfg.options}
