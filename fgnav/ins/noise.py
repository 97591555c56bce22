"""Datasheet noise units -> SI densities, one place for every backend.

- angle random walk ARW [deg/√h]      -> gyro white-noise density [rad/s/√Hz] = ARW · (π/180) / 60
- velocity random walk VRW [m/s/√h]    -> accel white-noise density [m/s²/√Hz] = VRW / 60
- bias instability [deg/h], [mg]       -> steady-state sigma of a first-order Gauss-Markov bias [rad/s], [m/s²]
- Gauss-Markov driving-noise density   q = 2 σ² / τ  (thesis: q = 2σ²β, β = 1/τ)  [unit²/s]

A white noise of density N sampled at interval Δt has a per-sample sigma N / √Δt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..config.sensors import ImuNoiseConfig
from ..constants import DEG, STANDARD_GRAVITY_MPS2

DEG_PER_H = DEG / 3600.0
MG = 1e-3 * STANDARD_GRAVITY_MPS2
PPM = 1e-6


@dataclass(frozen=True)
class ImuNoiseSI:
    """IMU error model in SI units.

    gyro_wn_radps_rthz, acc_wn_mps2_rthz : white-noise densities (inflation applied)
    gyro_bias_sigma_radps, acc_bias_sigma_mps2 : Gauss-Markov steady-state sigmas
    bias_tau_s : Gauss-Markov correlation time
    gyro_bias_q, acc_bias_q : driving-noise densities 2σ²/τ [(rad/s)²/s], [(m/s²)²/s]
    gyro_turn_on_sigma_radps, acc_turn_on_sigma_mps2 : initial bias uncertainty
    gyro_sf_sigma, acc_sf_sigma : scale-factor sigmas [-]; sf_tau_s their correlation time
    """

    gyro_wn_radps_rthz: float
    acc_wn_mps2_rthz: float
    gyro_bias_sigma_radps: float
    acc_bias_sigma_mps2: float
    bias_tau_s: float
    gyro_turn_on_sigma_radps: float
    acc_turn_on_sigma_mps2: float
    gyro_sf_sigma: float
    acc_sf_sigma: float
    sf_tau_s: float

    @property
    def gyro_bias_q(self) -> float:
        return 2.0 * self.gyro_bias_sigma_radps**2 / self.bias_tau_s

    @property
    def acc_bias_q(self) -> float:
        return 2.0 * self.acc_bias_sigma_mps2**2 / self.bias_tau_s

    @property
    def gyro_sf_q(self) -> float:
        return 2.0 * self.gyro_sf_sigma**2 / self.sf_tau_s

    @property
    def acc_sf_q(self) -> float:
        return 2.0 * self.acc_sf_sigma**2 / self.sf_tau_s


def to_si(cfg: ImuNoiseConfig) -> ImuNoiseSI:
    """Convert the datasheet-unit configuration to SI (white-noise densities multiplied by ``noise_inflation``)."""
    return ImuNoiseSI(
        gyro_wn_radps_rthz=cfg.gyro_arw_deg_rthr * DEG / 60.0 * cfg.noise_inflation,
        acc_wn_mps2_rthz=cfg.acc_vrw_mps_rthr / 60.0 * cfg.noise_inflation,
        gyro_bias_sigma_radps=cfg.gyro_bias_sigma_deg_per_h * DEG_PER_H,
        acc_bias_sigma_mps2=cfg.acc_bias_sigma_mg * MG,
        bias_tau_s=cfg.bias_tau_s,
        gyro_turn_on_sigma_radps=cfg.gyro_turn_on_sigma_deg_per_h * DEG_PER_H,
        acc_turn_on_sigma_mps2=cfg.acc_turn_on_sigma_mg * MG,
        gyro_sf_sigma=cfg.gyro_sf_sigma_ppm * PPM,
        acc_sf_sigma=cfg.acc_sf_sigma_ppm * PPM,
        sf_tau_s=cfg.sf_tau_s,
    )


def white_sigma_per_sample(density: float, dt_s: float) -> float:
    """Per-sample standard deviation of a white noise of spectral density ``density`` sampled every ``dt_s``."""
    return float(density / np.sqrt(dt_s))
