"""The measurement registry: every measurement kind a backend can receive, one model each.

A kind is registered once here; the EKF linearises its model (``linearize(nav, calib, world)``,
:mod:`fgnav.models.measurements`) and the factor graph builds its factor from the same entry
(:mod:`fgnav.backends.graph.factors`: a C++ gtsam factor where one exists, else a factor made from the model).
A measurement of a kind that is not registered is an error, never silently ignored. Adding a measurement = one
model class and one line in :data:`REGISTRY` (see ``odometer``).
"""

from __future__ import annotations

from .gnss_error import GnssErrorStep
from .measurements import (GnssPosMeas, GnssVelMeas, HeadingMeas, HeightMeas, NhcMeas, OdometerMeas, StepSpeedMeas,
                           ZaruMeas, ZuptMeas)

#: kind -> model class
REGISTRY: dict[str, type] = {
    "gnss_pos": GnssPosMeas,
    "gnss_vel": GnssVelMeas,
    "zupt": ZuptMeas,
    "zaru": ZaruMeas,
    "nhc": NhcMeas,
    "odometer": OdometerMeas,
    "step_speed": StepSpeedMeas,
    "height": HeightMeas,
    "heading": HeadingMeas,
    "gnss_err": GnssErrorStep,
}


class UnregisteredMeasurementError(KeyError):
    """A measurement of a kind :data:`REGISTRY` does not know reached a backend."""


def model_of(kind: str) -> type:
    """The model class of ``kind``; :class:`UnregisteredMeasurementError` when there is none."""
    try:
        return REGISTRY[kind]
    except KeyError:
        raise UnregisteredMeasurementError(
            f"measurement kind {kind!r} is not registered in fgnav.models.registry.REGISTRY "
            f"(known: {sorted(REGISTRY)})") from None


def check_registered(measurement) -> None:
    """Raise :class:`UnregisteredMeasurementError` unless ``measurement`` is an instance of its kind's model."""
    cls = model_of(measurement.kind)
    if not isinstance(measurement, cls):
        raise UnregisteredMeasurementError(
            f"measurement of kind {measurement.kind!r} is a {type(measurement).__name__}, not the registered "
            f"{cls.__name__}")


__all__ = ["REGISTRY", "UnregisteredMeasurementError", "model_of", "check_registered"]
