"""Backends behind one interface: ``run(dataset, cfg, progress) -> Solution``.

Each backend module registers a callable in :data:`BACKENDS` under its name. Backends that also run
online (``ekf``, ``isam2``) expose an incremental core so :mod:`fgnav.replay` can feed them as data arrive;
``run`` is that core driven over the whole log.

Nothing below this package imports gtsam except :mod:`fgnav.backends.graph`.
"""

from __future__ import annotations

import importlib
from typing import Callable

from ..config import Config
from ..types import Dataset, Solution

#: backend name -> "module:function" (imported lazily so that gtsam loads only when needed)
_REGISTRY: dict[str, str] = {
    "gnss": "fgnav.backends.gnss:run",
    "ekf": "fgnav.backends.ekf:run",
    "ekf-rts": "fgnav.backends.ekf:run_rts",
    "isam2": "fgnav.backends.graph:run_isam2",
    "batch": "fgnav.backends.graph:run_batch",
}


def get_backend(name: str) -> Callable[[Dataset, Config, bool], Solution]:
    """The ``run(dataset, cfg, progress=True) -> Solution`` callable of backend ``name``."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown backend {name!r}; choose one of {sorted(_REGISTRY)}")
    mod, fn = _REGISTRY[name].split(":")
    try:
        module = importlib.import_module(mod)
    except ModuleNotFoundError as e:
        if e.name == mod:
            raise NotImplementedError(f"backend {name!r} is not available yet ({mod} missing)") from None
        raise
    return getattr(module, fn)


def available_backends() -> list[str]:
    return list(_REGISTRY)
