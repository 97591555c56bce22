"""The graph's Earth-fixed local-level NED frame ``t`` and covariance conversions into it
(:mod:`fgnav.backends.graph`, *Frame*)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...constants import OMEGA_IE_ECEF
from ...frames import R_ecef_ned, gravity_ecef, lla_to_ecef
from ...models.world import World, local_ned


@dataclass
class LocalFrame:
    """The Earth-fixed NED tangent frame ``t`` of the graph, anchored at (lat0, lon0, h0)."""

    world: World
    lat0_rad: float
    lon0_rad: float
    h0_m: float

    @classmethod
    def at(cls, lat_rad: float, lon_rad: float, h_m: float) -> "LocalFrame":
        return cls(local_ned(lat_rad, lon_rad, h_m), lat_rad, lon_rad, h_m)

    @property
    def omega_ie_t(self) -> np.ndarray:
        """Earth rate in ``t`` [rad/s], (3,)."""
        return self.world.R_w_ecef @ OMEGA_IE_ECEF

    def gravity_t(self, pos_t: np.ndarray) -> np.ndarray:
        """Gravity (gravitation + centrifugal) at ``pos_t`` expressed in ``t`` [m/s²], (3,)."""
        return self.world.R_w_ecef @ gravity_ecef(self.world.pos_to_ecef(pos_t))

    def pos_t(self, lat_rad, lon_rad, h_m) -> np.ndarray:
        return self.world.pos_from_ecef(lla_to_ecef(lat_rad, lon_rad, h_m))

    def R_t_ned(self, lat_rad, lon_rad) -> np.ndarray:
        """(3, 3) or (n, 3, 3): local NED at (lat, lon) -> ``t``."""
        return self.world.R_w_ecef @ R_ecef_ned(lat_rad, lon_rad)


def _pose_cov_to_tangent(R_t_b: np.ndarray, cov_att_t: np.ndarray, cov_pos_t: np.ndarray) -> np.ndarray:
    """6x6 Pose3 covariance [rot_b, trans_b] from world-frame attitude and position covariances."""
    P = np.zeros((6, 6))
    P[:3, :3] = R_t_b.T @ cov_att_t @ R_t_b
    P[3:, 3:] = R_t_b.T @ cov_pos_t @ R_t_b
    return P


def _ned_cov_t(R_t_ned: np.ndarray, sigma_ned: np.ndarray, cov_ned: np.ndarray | None) -> np.ndarray:
    """(3, 3) covariance in ``t`` of a GNSS measurement: its full NED covariance (``aiding.gnss.full_covariance``)
    or its NED sigmas."""
    if cov_ned is None:
        return (R_t_ned * np.asarray(sigma_ned, float) ** 2) @ R_t_ned.T
    return R_t_ned @ np.asarray(cov_ned, float) @ R_t_ned.T
