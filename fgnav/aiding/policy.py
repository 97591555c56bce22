"""The aiding policy shared by every backend: divergence thresholds, gate-run resets and robust weights.

Both the EKF (:mod:`fgnav.backends.ekf`) and the factor graph (:mod:`fgnav.backends.graph`) read these; nothing here
depends on a backend.
"""

from __future__ import annotations

#: a position / velocity standard deviation above this means the covariance has blown up [m], [m/s]
DIVERGED_POS_SIGMA_M = 1e4
DIVERGED_VEL_SIGMA_MPS = 1e3
#: floor of the robust weight (a singular S gives ‖ν‖_S = inf; R / w stays finite)
MIN_ROBUST_WEIGHT = 1e-6
#: a second gate-run reset this soon after the first is a divergence [s]
DIVERGENCE_WINDOW_S = 60.0
#: a bridged step longer than this (attitude σ growth 0.1 rad: the error state stops being small) re-initialises [s]
REINIT_GAP_S = 0.5


class DivergenceWarning(UserWarning):
    """The filter diverged (NaN, covariance blow-up, repeated gate-run resets, IMU gap) and was re-initialised."""


def book_gate_reset(reset_times: list, invalid: list, t_gnss_ok_s: float, t_s: float) -> bool:
    """Record a gate-run reset at ``t_s`` (shared by the EKF and the graph): the output since the last gated fix
    ``t_gnss_ok_s`` was wrong (appended to ``invalid``). Returns True when a reset at an earlier epoch lies within
    DIVERGENCE_WINDOW_S, i.e. the previous reset did not hold (lockout → re-initialisation)."""
    if reset_times and reset_times[-1] == t_s:
        return False                                        # pos and vel reset at the same epoch
    lockout = any(t_s - DIVERGENCE_WINDOW_S <= r < t_s for r in reset_times)
    reset_times.append(t_s)
    invalid.append((t_gnss_ok_s, t_s))
    return lockout


def robust_weight(kernel: str, r: float, k: float) -> float:
    """M-estimator weight w(r) of the normalised innovation norm ``r`` = √(νᵀ S⁻¹ ν) (dimensionless).

    Huber: w = 1 for r ≤ k, k / r above; Cauchy: w = 1 / (1 + (r / k)²) (Zhang 1997, "Parameter estimation
    techniques", Table 1; the weights of GTSAM's ``mEstimator.Huber`` / ``Cauchy``); ``none``: w = 1.
    """
    if kernel == "huber":
        return 1.0 if r <= k else k / r
    if kernel == "cauchy":
        return 1.0 / (1.0 + (r / k) ** 2)
    return 1.0
