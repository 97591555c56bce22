"""Section ``[ekf]``: the error-state EKF and its RTS smoother."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .base import check


@dataclass(frozen=True)
class EkfConfig:
    #: 15: pos, vel, att, accel/gyro bias; 21: + scale factors; 27: + turn-on biases
    n_states: Literal[15, 21, 27] = 15
    #: output at GNSS epochs (`gnss`) or at every IMU sample (`imu`)
    output: Literal["gnss", "imu"] = "gnss"

    def __post_init__(self):
        check(self.n_states in (15, 21, 27), "ekf.n_states", "must be 15, 21 or 27")
