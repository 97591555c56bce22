"""Wheel-speed (odometer) synthesis from a :class:`fgnav.sim.trajectory.Trajectory`.

The odometer measures the forward speed of its point c_b (the rear axle, where the non-holonomic constraint
holds): row x of R_v_b (R_e_bᵀ v_e + ω_eb^b × c_b) (the model :class:`fgnav.models.measurements.OdometerMeas`),
plus white noise of standard deviation σ.
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from .trajectory import Trajectory


def simulate_odometer(traj: Trajectory, rate_hz: float, sigma_mps: float, seed: int,
                      point_b_m=(0.0, 0.0, 0.0), R_v_b: np.ndarray | None = None) -> pd.DataFrame:
    """Odometer samples over the trajectory: DataFrame (``t_s`` (n,) [s], ``speed_mps`` (n,) [m/s]).

    ``rate_hz`` sample rate [Hz]; ``sigma_mps`` white-noise sigma [m/s] (0: exact); ``point_b_m`` (3,) the
    odometer point relative to the IMU, body FRD [m]; ``R_v_b`` (3, 3) IMU body -> vehicle (default identity).
    """
    rng = np.random.default_rng(seed)
    t = np.arange(traj.t_start_s, traj.t_end_s + 1e-9, 1.0 / float(rate_hz))
    R_e_b = traj.R_ecef_b(t)
    v_b = np.einsum("nji,nj->ni", R_e_b, traj.vel_ecef(t))           # R_e_bᵀ v_e
    u_b = v_b + np.cross(traj.omega_eb_b(t), np.asarray(point_b_m, float))
    R_v_b = np.eye(3) if R_v_b is None else np.asarray(R_v_b, float)
    speed = u_b @ R_v_b[0] + rng.normal(0.0, float(sigma_mps), t.size)
    return pd.DataFrame({"t_s": t, "speed_mps": speed})


__all__ = ["simulate_odometer"]
