"""The NHC installation (mounting angles, NHC point) fitted to the relative motions of keyframe pairs
(:mod:`fgnav.backends.graph`, *Installation and lever arm*)."""

from __future__ import annotations

import gtsam
import numpy as np
from scipy.optimize import least_squares
from gtsam.symbol_shorthand import X

from ...constants import DEG
from ...rotations import R_to_euler, euler_to_R


class NhcCalibration:
    """Mounting angles (pitch, yaw of R_v_b) and NHC point c_b fitted to relative motions (alternating estimation).

    With the between-factor formulation the installation enters only the NHC noise model: the whitened NHC error
    of a keyframe pair is ``[R_v_b (ρ + ω × c_b)]_{y,z} / (σ Δt)`` with (ω, ρ) = Log(X_i⁻¹ X_j) — the NHC point's
    constant-twist velocity in vehicle axes. Given the trajectory, :meth:`fit` minimises these residuals over the
    installation (Gauss-Newton via ``scipy.optimize.least_squares``) with priors from ``[aiding.constraints]``;
    the mounting roll is not observable from NHC (it mixes two zero components) and stays at its initial value.
    The uncertainty of the fitted installation is not propagated into the state covariances.
    """

    def __init__(self, R_v_b: np.ndarray, c_b: np.ndarray, cons, estimate_mounting: bool, estimate_point: bool):
        self.rpy0 = R_to_euler(np.asarray(R_v_b, float))
        self.c0 = np.asarray(c_b, float).copy()
        self.rpy = self.rpy0.copy()
        self.c = self.c0.copy()
        self.sig_m = cons.mounting_sigma_deg * DEG
        self.sig_c = cons.nhc_point_sigma_m
        self.est_m, self.est_c = bool(estimate_mounting), bool(estimate_point)
        self.n_fits = 0

    @property
    def active(self) -> bool:
        return self.est_m or self.est_c

    @property
    def R_v_b(self) -> np.ndarray:
        return euler_to_R(*self.rpy)

    def _unpack(self, x):
        rpy, c = self.rpy0.copy(), self.c0.copy()
        i = 0
        if self.est_m:
            rpy[1:] = x[:2]
            i = 2
        if self.est_c:
            c = x[i:i + 3]
        return rpy, c

    def fit(self, xi: np.ndarray, dt: np.ndarray, sig: np.ndarray) -> None:
        """Fit to twists ``xi`` (n, 6) [ω, ρ] over ``dt`` (n,) with NHC sigmas ``sig`` (n, 2)."""
        if not self.active or xi.shape[0] < 5:
            return
        w, rho = xi[:, :3], xi[:, 3:]
        scale = 1.0 / (sig * dt[:, None])

        def resid(x):
            rpy, c = self._unpack(x)
            u = (rho + np.cross(w, c)) @ euler_to_R(*rpy).T
            r = [(u[:, 1:] * scale).ravel()]
            if self.est_m:
                r.append((x[:2] - self.rpy0[1:]) / self.sig_m)
            if self.est_c:
                r.append((x[-3:] - self.c0) / self.sig_c)
            return np.concatenate(r)

        x0 = np.array(([*self.rpy[1:]] if self.est_m else []) + ([*self.c] if self.est_c else []), float)
        sol = least_squares(resid, x0, method="trf")
        self.rpy, self.c = self._unpack(sol.x)
        self.n_fits += 1

    def info(self) -> dict:
        return {"mounting_rpy_deg": (self.rpy / DEG).tolist(), "nhc_point_b_m": self.c.tolist(),
                "estimated": {"mounting": self.est_m, "nhc_point": self.est_c}, "fits": self.n_fits}


def _twists(vals_or_poses, pairs: np.ndarray) -> np.ndarray:
    """Log(X_i⁻¹ X_j) (n, 6) for keyframe pairs (n, 2) from Values or a list of Pose3."""
    out = np.empty((pairs.shape[0], 6))
    for r, (i, j) in enumerate(pairs):
        if isinstance(vals_or_poses, gtsam.Values):
            a, b = vals_or_poses.atPose3(X(int(i))), vals_or_poses.atPose3(X(int(j)))
        else:
            a, b = vals_or_poses[int(i)], vals_or_poses[int(j)]
        out[r] = gtsam.Pose3.Logmap(a.between(b))
    return out
