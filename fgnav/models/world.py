"""The Earth-fixed "world" frame ``w`` in which a backend keeps its state.

The EKF works in ECEF (``w = ecef``, the thesis's e-frame); a factor graph may prefer a local-level NED frame
fixed at an anchor (``w = ned0``). Measurement models in :mod:`fgnav.models.measurements` take a :class:`World`
so that both use the same equations: ``pos_w = R_w_ecef @ (pos_ecef - origin_ecef)``.
Both frames are Earth-fixed, so velocities relative to the Earth and angular rates relative to the Earth
(``omega_eb_b``) are the same in either.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..frames import R_ecef_ned, ecef_to_lla, lla_to_ecef


@dataclass(frozen=True)
class World:
    """An Earth-fixed Cartesian frame.

    Attributes
    ----------
    name : ``ecef`` or ``ned0``
    R_ecef_w : (3, 3) rotation taking world coordinates to ECEF
    origin_ecef : (3,) world origin in ECEF [m]
    """

    name: str
    R_ecef_w: np.ndarray
    origin_ecef: np.ndarray

    @property
    def R_w_ecef(self) -> np.ndarray:
        return self.R_ecef_w.T

    def pos_from_ecef(self, pos_ecef: np.ndarray) -> np.ndarray:
        """ECEF position(s) (..., 3) [m] -> world coordinates (..., 3) [m]."""
        return (np.asarray(pos_ecef, float) - self.origin_ecef) @ self.R_ecef_w

    def pos_to_ecef(self, pos_w: np.ndarray) -> np.ndarray:
        """World position(s) (..., 3) [m] -> ECEF (..., 3) [m]."""
        return np.asarray(pos_w, float) @ self.R_ecef_w.T + self.origin_ecef

    def lla(self, pos_w: np.ndarray):
        """World position (3,) -> (lat_rad, lon_rad, h_m)."""
        lat, lon, h = ecef_to_lla(self.pos_to_ecef(pos_w))
        return float(lat), float(lon), float(h)

    def R_w_ned(self, lat_rad: float, lon_rad: float) -> np.ndarray:
        """(3, 3) rotation taking the local NED frame at (lat, lon) to world coordinates."""
        return self.R_w_ecef @ R_ecef_ned(lat_rad, lon_rad)


#: the e-frame itself
ECEF = World("ecef", np.eye(3), np.zeros(3))


def local_ned(lat0_rad: float, lon0_rad: float, h0_m: float) -> World:
    """A local-level NED frame fixed to the Earth at the anchor (lat0, lon0, h0)."""
    return World("ned0", R_ecef_ned(lat0_rad, lon0_rad), lla_to_ecef(lat0_rad, lon0_rad, h0_m))
