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


class GnssErrorStep:
    """The Gauss-Markov transition of the correlated fix error between two fixes, as a (linear) model.

    residual r = −(g_k − φ g_{k−1}) at the estimates (z = 0), Jacobians ∂h/∂δg_k = I, ∂h/∂δg_{k−1} = −φ I,
    covariance (1 − φ²) Σ_w (the discretisation of the module docstring). The EKF propagates the same φ and Q in
    its state transition; the graph makes one linear factor of it.

    Attributes
    ----------
    t_s : time of the later fix [s]
    phi : φ over the interval [-]
    cov_w : (3, 3) steady-state covariance Σ_w in the world frame [m²]
    """

    kind = "gnss_err"

    def __init__(self, t_s: float, phi: float, cov_w: np.ndarray):
        self.t_s, self.phi, self.cov_w = float(t_s), float(phi), np.asarray(cov_w, float)

    def linearize_pair(self, g_prev_w: np.ndarray, g_w: np.ndarray):
        """(residual (3,), {"gnss_err": I, "gnss_err_prev": −φ I}, covariance (3, 3)) at the two estimates."""
        r = -(np.asarray(g_w, float) - self.phi * np.asarray(g_prev_w, float))
        jac = {"gnss_err": np.eye(3), "gnss_err_prev": -self.phi * np.eye(3)}
        return r, jac, (1.0 - self.phi**2) * self.cov_w


__all__ = ["gm_phi", "gnss_gm_cov", "GnssErrorStep"]
