"""Section ``[ekf]``: the error-state EKF and its RTS smoother."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from .base import check


@dataclass(frozen=True)
class EkfConfig:
    #: 15: pos, vel, att, accel/gyro bias; 21: + scale factors; 27: + turn-on biases
    n_states: Literal[15, 21, 27] = 15
    #: output at the epochs (GNSS fixes, plus the constraint grid inside outages) (`gnss`) or at every IMU
    #: sample (`imu`)
    output: Literal["gnss", "imu"] = "gnss"
    #: covariance propagation step [s]: 0 = at every IMU sample with Φ = I + FΔt (thesis); > 0 = IMU samples are
    #: grouped into steps of about this length with the mean F and a second-order Φ (faster)
    cov_interval_s: float = 0.0
    #: coning/sculling compensation of the increments (mechanization step 1)
    coning_sculling: bool = True
    #: process noise (random walk) on estimated calibration states [unit/√s] (0 = random constants)
    calib_random_walk: float = 0.0
    #: how mounting angles / NHC point are estimated (``aiding.constraints.estimate_mounting`` /
    #: ``estimate_nhc_point``): `states` = extra filter states, NHC applied at every constraint slot whatever the
    #: policy; `pass` = a first calibration pass with those states over the whole drive, then the configured
    #: policy with the calibrated values fixed (not causal: the second pass uses values learnt from all the data)
    installation_calibration: Literal["states", "pass"] = "states"
    #: scale-factor states (n_states >= 21): regressor of their F columns. `previous` = the mean specific force /
    #: rate of the last completed window of ``sf_regressor_window_s`` (independent of the noise being
    #: integrated), axes within ``sf_regressor_min_snr`` noise sigmas of zero set to 0; `sample` = the covariance
    #: step's own measured mean (biased by the noise it contains: errors in variables)
    sf_regressor: Literal["previous", "sample"] = "previous"
    sf_regressor_window_s: float = 1.0
    sf_regressor_min_snr: float = 3.0
    #: between consecutive zero angular-rate update epochs (``aiding.constraints.zaru``) that the stillness
    #: detector flags, propagate the attitude with the known body rate (Earth rate) and the stop's process noise
    #: (zaru_sigma · Δt, the graph's zero-rotation factor) instead of the measured gyro: the gyro noise of a stop is
    #: not integrated, and the RTS pass smooths with the same Φ and Q; off = the ZARU observes the gyro bias only
    zaru_hold_attitude: bool = False

    def __post_init__(self):
        check(self.n_states in (15, 21, 27), "ekf.n_states", "must be 15, 21 or 27")
        check(self.cov_interval_s >= 0, "ekf.cov_interval_s", "must be >= 0")
        check(self.calib_random_walk >= 0, "ekf.calib_random_walk", "must be >= 0")
        check(self.sf_regressor_window_s > 0, "ekf.sf_regressor_window_s", "must be > 0")
        check(self.sf_regressor_min_snr >= 0, "ekf.sf_regressor_min_snr", "must be >= 0")
