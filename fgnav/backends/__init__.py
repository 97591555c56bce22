"""Backends behind one interface: ``run(dataset, cfg, progress) -> Solution``, and the one catalogue of them.

:data:`CATALOGUE` lists every backend once: its name, a one-line description, where its ``run`` lives
(``"module:function"``, imported lazily so that gtsam loads only when a graph backend runs), whether it runs online
(``fgnav replay``; its output is causal), whether it is a smoother, and the causal backend it smooths
(``ekf-rts`` → ``ekf``, ``batch`` → ``isam2``). The CLI choices, ``fgnav compare``'s default rows, the replay's
online backends, the config's allowed ``backend`` values and the tests' parametrisations all read it.

This module imports nothing from fgnav at module level (the config layer reads the names from it); nothing
below this package imports gtsam except the graph backend.
"""

from __future__ import annotations

import functools
import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable

if TYPE_CHECKING:  # type hints only: at run time this module imports nothing from fgnav
    from ..config import Config
    from ..types import Dataset, Solution


@dataclass(frozen=True)
class BackendEntry:
    """One backend of the catalogue.

    Attributes
    ----------
    name : backend name (``cfg.backend``, ``--backend``, the row key of ``fgnav compare``)
    description : one line for ``--help`` and the README
    target : ``"module:function"`` of its ``run(dataset, cfg, progress) -> Solution``
    online : runs causally, one epoch at a time (``fgnav replay`` can drive it; latency is meaningful)
    smoother : its output uses later data (offline)
    causal_partner : for a smoother, the causal backend whose pass it smooths (None otherwise)
    estimator : for an online backend, ``"module:function"`` of ``(dataset, cfg, initial) ->`` its step-API
        estimator (:class:`fgnav.backends.api.Estimator`), which ``fgnav replay`` drives
    """

    name: str
    description: str
    target: str
    online: bool = False
    smoother: bool = False
    causal_partner: str | None = None
    estimator: str | None = None


#: every backend, in the order of the reports (raw fixes, filters and their smoothers)
CATALOGUE: tuple[BackendEntry, ...] = (
    BackendEntry("gnss", "the raw GNSS fixes as a solution (the baseline row)", "fgnav.backends.gnss:run"),
    BackendEntry("ekf", "error-state EKF, causal", "fgnav.backends.ekf:run", online=True,
                 estimator="fgnav.backends.ekf:online_estimator"),
    BackendEntry("ekf-rts", "the EKF forward pass smoothed by Rauch-Tung-Striebel", "fgnav.backends.ekf:run_rts",
                 smoother=True, causal_partner="ekf"),
    BackendEntry("isam2", "incremental factor graph (iSAM2), causal fixed-lag output and a final smoothed pass",
                 "fgnav.backends.graph:run_isam2", online=True, estimator="fgnav.backends.graph:online_estimator"),
    BackendEntry("batch", "batch factor graph (Levenberg-Marquardt over the whole drive)",
                 "fgnav.backends.graph:run_batch", smoother=True, causal_partner="isam2"),
)

_BY_NAME: dict[str, BackendEntry] = {e.name: e for e in CATALOGUE}

#: every backend name, catalogue order
BACKEND_NAMES: tuple[str, ...] = tuple(e.name for e in CATALOGUE)
#: backends that run online (causal output; ``fgnav replay``)
ONLINE_BACKENDS: tuple[str, ...] = tuple(e.name for e in CATALOGUE if e.online)
#: smoothers (offline output)
SMOOTHER_BACKENDS: tuple[str, ...] = tuple(e.name for e in CATALOGUE if e.smoother)
#: navigation backends (every backend but the raw-fixes baseline)
NAVIGATION_BACKENDS: tuple[str, ...] = tuple(e.name for e in CATALOGUE if e.online or e.smoother)


def backend_entry(name: str) -> BackendEntry:
    """The catalogue entry of ``name`` (ValueError naming the choices if unknown)."""
    if name not in _BY_NAME:
        raise ValueError(f"unknown backend {name!r}; choose one of {list(BACKEND_NAMES)}")
    return _BY_NAME[name]


def _load(target: str, name: str):
    mod, fn = target.split(":")
    try:
        module = importlib.import_module(mod)
    except ModuleNotFoundError as e:
        if e.name == mod:
            raise NotImplementedError(f"backend {name!r} is not available yet ({mod} missing)") from None
        raise
    return getattr(module, fn)


def get_backend(name: str) -> Callable[[Dataset, Config, bool], Solution]:
    """The ``run(dataset, cfg, progress=True) -> Solution`` callable of backend ``name``; its position sigmas
    include the consider term of the fixes' correlated error (:mod:`fgnav.backends.consider`)."""
    entry = backend_entry(name)
    run = _load(entry.target, name)

    @functools.wraps(run)
    def run_with_consider(data: Dataset, cfg: Config, progress: bool = True) -> Solution:
        from .consider import add_consider_sigmas  # noqa: PLC0415 (the catalogue imports no backend code)

        cfg = smoother_config(cfg) if entry.smoother else cfg
        return add_consider_sigmas(run(data, cfg, progress), data, cfg)

    return run_with_consider


def smoother_config(cfg: Config) -> Config:
    """``cfg`` as a smoother runs it: ``aiding.gnss.correlated_error`` set to
    :func:`fgnav.models.gnss_error.smoother_gm_mode` (``smoother_correlated_error`` while the filters' mode is
    ``"off"``); unchanged otherwise."""
    from dataclasses import replace  # noqa: PLC0415

    from ..models.gnss_error import smoother_gm_mode  # noqa: PLC0415 (the catalogue imports no fgnav at load)

    gc = cfg.aiding.gnss
    mode = smoother_gm_mode(gc)
    if mode == gc.correlated_error:
        return cfg
    return replace(cfg, aiding=replace(cfg.aiding, gnss=replace(gc, correlated_error=mode)))


def get_estimator_factory(name: str) -> Callable:
    """``(dataset, cfg, initial) -> Estimator`` of online backend ``name`` (ValueError if it does not run online)."""
    entry = backend_entry(name)
    if entry.estimator is None:
        raise ValueError(f"backend {name!r} does not run online; choose one of {list(ONLINE_BACKENDS)}")
    return _load(entry.estimator, name)


def available_backends() -> list[str]:
    return list(BACKEND_NAMES)


__all__ = ["BACKEND_NAMES", "CATALOGUE", "NAVIGATION_BACKENDS", "ONLINE_BACKENDS", "SMOOTHER_BACKENDS",
           "BackendEntry", "available_backends", "backend_entry", "get_backend", "get_estimator_factory",
           "smoother_config"]
