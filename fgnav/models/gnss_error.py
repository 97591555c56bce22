"""The time-correlated (first-order Gauss-Markov) GNSS position error shared by the backends
(``aiding.gnss.correlated_error``).

The fixes' error is white (their reported covariance) plus g, a first-order Gauss-Markov process per local axis:
steady-state covariance Σ = diag(σ_h², σ_h², σ_v²) in the local NED axes (``correlated_sigma_h_m`` / ``_v_m``),
correlation time τ (``correlated_tau_s``). Its exact discretisation over Δt (Groves 2013 eq. 3.59 / 3.60):
g(t + Δt) = φ g(t) + w, φ = exp(−Δt/τ), Cov w = (1 − φ²) Σ.
"""

from __future__ import annotations

import numpy as np


def gm_phi(dt_s: float, tau_s: float) -> float:
    """Transition φ = exp(−Δt/τ) [-] of a first-order Gauss-Markov process over ``dt_s`` [s] with correlation
    time ``tau_s`` [s] (Groves 2013 eq. 3.59)."""
    return float(np.exp(-float(dt_s) / float(tau_s)))


def gnss_gm_cov(gnss_cfg, R_w_ned: np.ndarray) -> np.ndarray:
    """Steady-state covariance Σ (3, 3) of the Gauss-Markov GNSS position error in the world frame ``w`` [m²].

    ``gnss_cfg``: ``aiding.gnss`` (``correlated_sigma_h_m``, ``correlated_sigma_v_m``); ``R_w_ned`` (3, 3): the
    local NED axes (where Σ is diagonal) -> ``w``. Σ_w = R_w_ned diag(σ_h², σ_h², σ_v²) R_w_nedᵀ.
    """
    sig = np.array([gnss_cfg.correlated_sigma_h_m, gnss_cfg.correlated_sigma_h_m, gnss_cfg.correlated_sigma_v_m])
    R_w_ned = np.asarray(R_w_ned, float)
    return (R_w_ned * sig**2) @ R_w_ned.T


__all__ = ["gm_phi", "gnss_gm_cov"]
