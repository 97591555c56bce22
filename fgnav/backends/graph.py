"""The ``isam2`` and ``batch`` backends: one GTSAM factor graph over the shared epochs, models and alignment.

Frame
    A local-level **NED** frame ``t`` fixed to the Earth at the alignment position (:func:`fgnav.models.world.local_ned`;
    GTSAM navigation frame, ``PreintegrationCombinedParams`` with gravity pointing +z). Because ``t`` is Earth-fixed,
    velocities are Earth-relative and the Earth rate enters the preintegration through ``setOmegaCoriolis(ω_ie^t)``
    (rotation of the frame and the Coriolis term, first order). Gravity is NOT taken as constant: every keyframe
    interval gets its own parameters with the gravity vector (J2 gravitation + centrifugal,
    :func:`fgnav.frames.gravity_ecef`) at the interval's start position expressed in ``t`` — over 5 km the direction
    of gravity in a fixed tangent frame turns by 0.8 mrad (7.7 mm/s² horizontal), which a constant gravity would
    book as accelerometer bias.
Keyframes
    One per epoch of the shared stream (:func:`fgnav.models.stream.iter_epochs`: GNSS fixes and constraint slots);
    where epochs are sparser than ``graph.keyframe_rate_hz`` extra keyframes (no measurements) are inserted.
    Variables per keyframe k: ``x_k`` Pose3 (R_t_b, p_t of the IMU), ``v_k`` velocity in ``t``, ``b_k`` IMU bias
    (accel, gyro); with scale factors also ``s_k`` and ``e_k`` (below). Optional ``l0``: the GNSS lever arm
    (``aiding.gnss.estimate_lever_arm``).
Factors
    - ``CombinedImuFactor`` (bias random walk with density 2σ²/τ of the configured Gauss-Markov bias). IMU rows are
      mean rates over their interval (fgnav convention); the specific force is rotation-compensated to the interval
      mid-point, f + ½ Δθ × f (thesis mechanization step 4), because GTSAM rotates each sample with the attitude at
      the start of the sample interval.
    - GNSS position with lever arm ``GPSFactorArm`` (error p + R l − z), or ``GPSFactorArmCalib`` with the lever arm
      variable; GNSS velocity: a velocity prior at the IMU after removing the lever-arm velocity R (ω_eb × l)
      (computed at the predicted state).
    - ZUPT: zero-velocity prior (gated on its normalised innovation against the predicted velocity, as the EKF
      gates every measurement: a creeping car looks still to an IMU); between two consecutive standstill keyframes
      also an identity ``BetweenFactorPose3``
      (zero displacement; with ``aiding.constraints.zaru`` also zero rotation, sigma
      ``aiding.constraints.zaru_sigma_radps`` · Δt).
    - NHC (see below), height (a translation prior whose information acts along the local up axis only), external
      heading (a rotation prior whose information acts about the local down axis only).
    - Priors on x_0, v_0, b_0 from :func:`fgnav.ins.alignment.align` (the same initial state as the EKF).
    - Robust kernels (Huber, Cauchy) per measurement type (``graph.robust_kernel_*``), and the shared chi-square
      gate (``aiding.gnss.gate_probability``) on GNSS position and velocity against the predicted state (covariance:
      the previous keyframe's marginals carried over the interval plus the preintegration noise, cross-covariances
      ignored). After ``graph.gate_reset_count`` consecutive rejections of a kind the next one is accepted: a run
      of rejections means the state is wrong, and gating it out forever would lock the filter out.
Non-holonomic constraint without Python callbacks
    NHC says the NHC point c (vehicle axes R_v_b) moves along the vehicle's x axis. Between keyframes i and j the
    relative motion of the vehicle frame P = X·T (T = (R_b_v, c_b)) is P_i⁻¹P_j = T⁻¹ (X_i⁻¹ X_j) T, and its SE(3)
    logarithm (ω, ρ) is the constant twist that produces it: ρ = the NHC point's velocity in vehicle axes × Δt for
    a constant-twist (constant speed and curvature) motion. NHC is therefore ρ_y = ρ_z = 0, i.e. a
    ``BetweenFactorPose3(x_i, x_j, identity)`` (error Log(X_i⁻¹X_j)) whose square-root information is
    ``S Ad(T⁻¹) / (σ Δt)`` (S picks ρ_y, ρ_z): rotation and forward displacement stay free. Everything is C++; the
    cost per factor does not depend on the size of the graph (the Python ``CustomFactor`` alternative,
    ``graph.nhc_factor = "custom"``, receives a copy of the solver's whole Values on every call).
Scale factors (``graph.scale_factors``; ``auto`` = on when ``ekf.n_states >= 21``, the EKF's 21-state model)
    Per keyframe a variable ``s_k`` (accelerometer, gyro per-axis scale factors, error model ω̃ = b + (1 + s) ω as
    :mod:`fgnav.sim.imu`) with the prior ``imu.*_sf_sigma_ppm`` and a random walk of density 2σ²/``imu.sf_tau_s``,
    and per interval an *effective bias* ``e_k``: the rows are divided by (1 + ŝ) before preintegration, and the
    remaining scale-factor error acts as a rate-proportional bias, mapped into the preintegrated measurement through
    its bias Jacobian (``ImuFactor`` on ``e_k`` plus a linear factor tying ``e_k`` to ``b_{k-1}`` and ``s_{k-1}``;
    see :meth:`GraphNavigator._imu_factors_sf`). All C++; about 2-3x the cost per keyframe, flat with length.
Innovations
    ``Solution.innovations`` holds the causal pass's pre-update innovations with the EKF's columns: the shared
    model's ``z − h`` at the predicted state, in ECEF, with the predicted covariance (previous marginals carried
    over the interval plus the preintegration noise) and the measurement noise; ``accepted`` is False for gated
    fixes. With ``aiding.gnss.correlated_error`` the GNSS position's h includes the predicted error φ ĝ and S its
    covariance and its cross-covariance with the predicted position — the residual and S the gate uses.
GNSS covariance
    Position/velocity factors use the shared measurement's covariance: its NED sigmas, or with
    ``aiding.gnss.full_covariance`` the receiver's full covariance (:func:`fgnav.models.stream.full_covariances_ned`).
Time-correlated GNSS position error (``aiding.gnss.correlated_error``)
    The fixes' error is white (the covariance above) plus a first-order Gauss-Markov part g (world frame,
    steady-state Σ = diag(σ_h², σ_h², σ_v²) in NED, correlation time τ), the EKF's augmented states as graph
    variables: per fix a Point3 ``g_k`` holding the *apparent lever arm* a_k = l + R̂_kᵀ g_k, so that the GNSS
    factor is the C++ ``GPSFactorArmCalib(x_k, g_k, z)`` with error p + R a − z = p + R l + g − z (exact up to
    (R R̂ᵀ − I) g, i.e. the attitude correction times g: millimetres). The Gauss-Markov dynamics between
    consecutive fixes, g_k − φ g_j ~ N(0, (1 − φ²) Σ) with φ = exp(−Δt/τ) (exact discretisation, Groves 2013
    eq. 3.59), and the prior g ~ N(0, Σ) at the first fix of a chain are linear in a with R̂ fixed at the keyframe's
    predicted attitude: ``LinearContainerFactor`` s of exact Jacobian factors (C++, flat cost).
Installation and lever arm (``estimate_mounting``, ``estimate_nhc_point``, ``estimate_lever_arm``)
    In the causal pass they are graph variables (``m0`` = T_b_v, ``l0``), jointly estimated like the EKF's extra
    states: the NHC factors of :func:`nhc_installation_factor` and the GNSS velocity factors of
    :func:`gnss_velocity_lever_factor` are Python factors, but inside the fixed-lag smoother the Values handed to
    them are bounded by the window, so their cost stays flat. The whole-graph solves (final smoothing, batch)
    replace them by C++ factors built with the current estimates (NHC between-factors; lever-compensated velocity
    priors plus the velocities' information on the lever arm as a prior on ``l0``) and alternate solve → refit
    (:class:`NhcCalibration`) ``graph.installation_iterations`` times; the installation's own uncertainty is not
    propagated there.
isam2 (filtered output)
    ``IncrementalFixedLagSmoother`` (lag ``graph.lag_s``, bounded latency) or one full ``ISAM2``
    (``graph.smoother = "full"``). After every keyframe: the estimate of the newest state and its marginal
    covariance — the real-time-style output in ``Solution.traj``.
isam2 (smoothed output)
    The fixed-lag smoother marginalizes states older than the lag, so its window cannot re-estimate a 60 s outage.
    Every factor is also kept in a full graph; each state's estimate is saved at the moment it leaves the window,
    and at the end the full graph is solved by a fresh iSAM2 (batch elimination, relinearized to convergence)
    started from those estimates; marginal covariances come from its Bayes tree. This costs one batch solve at the
    end instead of an ever-growing iSAM2 alongside the filter (measured: its latency grows 0.5 → 15 ms per epoch
    over an hour). With ``smoother = "full"`` the same convergence step runs on the incremental iSAM2 itself.
batch
    Levenberg–Marquardt over the whole graph, initialised from the causal (fixed-lag) run, ``Marginals``.
IMU-rate output (``graph.output = "imu"``; filtered, smoothed and batch alike)
    The rows are the keyframes, exactly as with ``output = "keyframe"`` (estimate and marginals; column
    ``keyframe`` True), and every IMU sample between them, integrated with GTSAM's preintegration from the
    preceding keyframe (:func:`integrate_interval`; bias and scale-factor columns carried forward from that
    keyframe). Sigmas of the
    rows between keyframes come from the covariance of the prediction: the keyframe's joint marginal P of
    (x, v, b) (:func:`joint_tangent_cov`, one ``jointMarginalCovariance`` per keyframe) through the prediction's
    Jacobians Φ = [∂nav/∂nav_k, ∂nav/∂b] plus ``preintMeasCov`` Q — the covariance the IMU factor itself assigns,
    so that the row just before a measurement-free keyframe carries that keyframe's marginal. It is evaluated
    at sigma nodes every :data:`SIGMA_NODE_S` (and at the interval's end) in the loop that integrates the IMU,
    and the sigmas are interpolated linearly between nodes. Filtered rows use the causal marginal (a causal
    prediction; the row just before a keyframe is its pre-update prediction). Smoothed and batch rows integrate
    from the smoothed keyframe and end on the next one (:func:`_imu_rate_smoothed`); their sigmas are the
    fixed-interval combination of the two neighbouring smoothed keyframes: the conditional of the state between
    two keyframes given both (no measurement acts in between) averaged over their joint smoothed marginal
    (:func:`bridge_cov`; ``preintMeasCov`` mapped into the NavState tangent, :func:`preint_cov_to_tangent`), and
    their states that conditional's mean (the bridge gain times the end mismatch, interpolated between nodes).
Failures
    IMU values are checked first (:func:`fgnav.schema.check_imu_for_run`: non-finite values are an
    :class:`fgnav.schema.InputError` naming the column and row; gaps longer than ``schema.IMU_BRIDGE_MAX_S`` an
    :class:`fgnav.schema.InputWarning`; they are bridged by the next row's mean rate inside the preintegration).
    GTSAM's "indeterminant linear system" errors become :class:`GraphSolverError` naming the variable (``x12``) and
    its time. In the final smoothing and batch solve a failure near a variable is recovered once by adding a weak
    prior on it (reported in ``info["recovered"]``).
Divergence and re-initialisation (the EKF's rules and constants, :mod:`fgnav.backends.ekf`)
    Divergence = an IMU step longer than ``REINIT_GAP_S`` (too long to bridge), a non-finite or exploding marginal
    covariance of the newest state (position σ > ``DIVERGED_POS_SIGMA_M``, velocity σ > ``DIVERGED_VEL_SIGMA_MPS``)
    or a second gate-run reset within ``DIVERGENCE_WINDOW_S`` of the first. Then the backend warns
    (:class:`fgnav.aiding.DivergenceWarning`), re-aligns with :func:`fgnav.ins.alignment.align` on the data
    after the event only, and starts a new chain: the next keyframe sits at the new alignment time with priors on
    x, v, b (and s) from it and no IMU/NHC/ZUPT factor to the old chain (the installation and lever-arm variables
    stay shared). Epochs before the new alignment produce no keyframe. The whole-graph solves treat the chains as
    disconnected components, each with its own priors. Counted in ``info["reinitialisations"]`` (details in
    ``info["divergences"]``); output rows from the last GNSS fix that passed the gate before a gate-run reset or a
    divergence up to that event are marked ``valid = False`` (``info["invalid_intervals_s"]``), filtered and
    smoothed alike.
Graceful stop
    The causal pass polls :func:`fgnav.runctl.stop_requested` every :data:`STOP_CHECK_KEYFRAMES` keyframes. A
    stopped run returns what exists with ``info["partial"] = True``: the filtered trajectory up to the last
    processed keyframe. The whole-graph solve is skipped (it can take minutes on a long log, and a stop asks for
    the results now): ``isam2`` has no ``smoothed`` solution, ``batch`` returns the causal filtered trajectory
    (``info["partial_output"]`` says which).
"""

from __future__ import annotations

import bisect
import logging
import re
import time
import warnings
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np
import pandas as pd
from scipy.stats import chi2
from gtsam.symbol_shorthand import B, E, G, L, M, V, X
from gtsam.symbol_shorthand import S as SF

from .. import runctl
from .. import schema as S
from ..config import Config, ConfigError
from ..constants import DEG, OMEGA_IE_ECEF
from ..frames import R_ecef_ned, ecef_to_lla, gravity_ecef, lla_to_ecef
from ..ins.alignment import align, realign_after
from ..ins.noise import to_si
from ..models.gnss_error import gm_phi, gnss_gm_cov
from ..models.installation import initial_calib
from ..models.measurements import Calib, HeightMeas, NavPoint
from ..models.stream import T_EPS_S, imu_arrays, imu_segment, iter_epochs
from ..models.world import ECEF, World, local_ned
from ..rotations import R_to_euler, exp_so3, log_so3, skew
from ..types import Dataset, InitialState, Solution
from ..aiding.policy import (DIVERGED_POS_SIGMA_M, DIVERGED_VEL_SIGMA_MPS, DIVERGENCE_WINDOW_S, REINIT_GAP_S,
                             DivergenceWarning, book_gate_reset)

log = logging.getLogger(__name__)

#: sub-steps shorter than this are skipped [s]
MIN_DT_S = 1e-9
#: weight of the "free" rows of rank-deficient square-root informations (keeps them invertible) [-]
FREE_ROW_WEIGHT = 1e-9
#: position change after which the gravity vector of the preintegration is recomputed [m]
GRAVITY_UPDATE_M = 20.0
#: smallest sigma of scale-factor priors and random walks (a configured 0 ppm means "known") [-]
SF_SIGMA_MIN = 1e-9
#: the causal pass polls fgnav.runctl.stop_requested() every this many keyframes (as the EKF every 200 epochs)
STOP_CHECK_KEYFRAMES = 200
#: the causal pass records the solver's factor-slot count every this many keyframes (``info["latency_blocks"]``)
SOLVER_COUNT_KEYFRAMES = 100
#: IMU-rate output: the covariance is propagated at sigma nodes this far apart (and at every keyframe) and the
#: sigmas are interpolated linearly in between [s] (module docstring, *IMU-rate output*). Measured on a 180 s
#: drive (tests/test_graph_output_sigma.py, seed 0): sigmas within 0.13 % of nodes at every IMU row (0.5 s:
#: 2.4 %), at about half the run's CPU time of every-row nodes
SIGMA_NODE_S = 0.1


#: columns of ``Solution.innovations`` (as the EKF's, :mod:`fgnav.backends.ekf`)
INNOVATION_COLUMNS = [S.T, "kind", "component", "innovation", "sigma", "normalized", "accepted", "nis"]


class GraphSolverError(RuntimeError):
    """The factor-graph solver failed; the message names the variable, its time and a likely cause."""


# ---------------------------------------------------------------------------------------------------------------
# the local frame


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


# ---------------------------------------------------------------------------------------------------------------
# noise models and factors


def _robust(kind: str, k: float, base):
    if kind == "none":
        return base
    est = gtsam.noiseModel.mEstimator.Huber.Create(k) if kind == "huber" else gtsam.noiseModel.mEstimator.Cauchy.Create(k)
    return gtsam.noiseModel.Robust.Create(est, base)


def _pose_cov_to_tangent(R_t_b: np.ndarray, cov_att_t: np.ndarray, cov_pos_t: np.ndarray) -> np.ndarray:
    """6x6 Pose3 covariance [rot_b, trans_b] from world-frame attitude and position covariances."""
    P = np.zeros((6, 6))
    P[:3, :3] = R_t_b.T @ cov_att_t @ R_t_b
    P[3:, 3:] = R_t_b.T @ cov_pos_t @ R_t_b
    return P


def nhc_sqrt_information(R_v_b: np.ndarray, nhc_point_b_m: np.ndarray, sigma_lat_mps: float, sigma_vert_mps: float,
                         dt_s: float) -> np.ndarray:
    """Square-root information (6, 6) of the NHC between-factor on Log(X_i⁻¹ X_j) = [ω; ρ] (GTSAM order).

    Rows 4, 5 are S Ad(T⁻¹) / (σ Δt) with T = (R_b_v, c_b) the vehicle frame at the NHC point (see module doc);
    the other rows carry a negligible weight so that the matrix stays invertible.
    """
    T = gtsam.Pose3(gtsam.Rot3(R_v_b.T), np.asarray(nhc_point_b_m, float))
    Ad = T.inverse().AdjointMap()
    R = np.zeros((6, 6))
    R[:4] = Ad[:4] * FREE_ROW_WEIGHT
    R[4] = Ad[4] / (sigma_lat_mps * dt_s)
    R[5] = Ad[5] / (sigma_vert_mps * dt_s)
    return R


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
        from ..rotations import euler_to_R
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
        from scipy.optimize import least_squares
        from ..rotations import euler_to_R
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


def nhc_installation_factor(ki: int, kj: int, km: int, sig_lat_mps: float, sig_vert_mps: float, dt_s: float,
                            kernel: str = "none", k: float = 1.345):
    """NHC between keyframes i, j with the installation T_b_v = (R_b_v, c_b) as a variable (Python CustomFactor).

    error = rows (y, z) of Log(T⁻¹ X_i⁻¹ X_j T) (the NHC point's constant-twist displacement in vehicle axes),
    sigmas σ Δt. Jacobians (B = T⁻¹ A T, ξ = Log B, J = LogmapDerivative(B) = J_r⁻¹(ξ)):
    ∂ξ/∂X_j = J Ad(T⁻¹), ∂ξ/∂X_i = −J Ad(B⁻¹) Ad(T⁻¹), ∂ξ/∂T = J (I − Ad(B⁻¹)) (right perturbations).
    Used in the causal pass only, where the Values handed to Python are bounded by the fixed-lag window.
    """
    model = _robust(kernel, k, gtsam.noiseModel.Diagonal.Sigmas(np.array([sig_lat_mps * dt_s, sig_vert_mps * dt_s])))

    def error(this, values, H):
        Xi, Xj, T = values.atPose3(ki), values.atPose3(kj), values.atPose3(km)
        Ti = T.inverse()
        Bp = Ti.compose(Xi.between(Xj)).compose(T)
        xi = gtsam.Pose3.Logmap(Bp)
        if H is not None:
            J = gtsam.Pose3.LogmapDerivative(Bp)[4:6]
            Ad_Ti = Ti.AdjointMap()
            Ad_Bi = Bp.inverse().AdjointMap()
            H[0] = -J @ Ad_Bi @ Ad_Ti
            H[1] = J @ Ad_Ti
            H[2] = J @ (np.eye(6) - Ad_Bi)
        return xi[4:6]

    return gtsam.CustomFactor(model, [ki, kj, km], error)


def gnss_velocity_lever_factor(kx: int, kv: int, kl: int, z_ant_t: np.ndarray, omega_eb_b: np.ndarray, model):
    """GNSS antenna velocity with the lever arm as a variable (Python CustomFactor, causal pass only).

    error = v + R (ω_eb × l) − z (thesis: Δv = R_b (ω_eb^b × l^b)); Jacobians for right perturbations:
    ∂/∂X = [−R [(ω × l)×], 0], ∂/∂v = I, ∂/∂l = R [ω×].
    """
    z = np.asarray(z_ant_t, float).copy()
    w = np.asarray(omega_eb_b, float).copy()
    w_x = skew(w)

    def error(this, values, H):
        pose = values.atPose3(kx)
        v = values.atVector(kv)
        l_b = values.atPoint3(kl)
        R = pose.rotation().matrix()
        u_b = np.cross(w, l_b)
        if H is not None:
            H[0] = np.hstack([-R @ skew(u_b), np.zeros((3, 3))])
            H[1] = np.eye(3)
            H[2] = R @ w_x
        return v + R @ u_b - z

    return gtsam.CustomFactor(model, [kx, kv, kl], error)


def _nhc_custom_factor(kx: int, kv: int, R_v_b: np.ndarray, c_b: np.ndarray, omega_eb_b: np.ndarray, model):
    """NHC as a Python CustomFactor on (x, v): h = rows (y, z) of R_v_b (R_t_bᵀ v + ω_eb × c) (for comparison)."""
    Sv = np.ascontiguousarray(R_v_b[1:3])
    wc = np.cross(omega_eb_b, c_b)

    def error(this, values, H):
        pose = values.atPose3(kx)
        v = values.atVector(kv)
        R = pose.rotation().matrix()
        v_b = R.T @ v
        if H is not None:
            H[0] = np.hstack([Sv @ skew(v_b), np.zeros((2, 3))])
            H[1] = Sv @ R.T
        return Sv @ (v_b + wc)

    return gtsam.CustomFactor(model, [kx, kv], error)


def _isam2_of(solver):
    """The ISAM2 inside ``solver`` (an ``IncrementalFixedLagSmoother``'s, or the solver itself)."""
    return solver.getISAM2() if isinstance(solver, gtsam.IncrementalFixedLagSmoother) else solver


def _ned_cov_t(R_t_ned: np.ndarray, sigma_ned: np.ndarray, cov_ned: np.ndarray | None) -> np.ndarray:
    """(3, 3) covariance in ``t`` of a GNSS measurement: its full NED covariance (``aiding.gnss.full_covariance``)
    or its NED sigmas."""
    if cov_ned is None:
        return (R_t_ned * np.asarray(sigma_ned, float) ** 2) @ R_t_ned.T
    return R_t_ned @ np.asarray(cov_ned, float) @ R_t_ned.T


def _partial_sqrt_info(rows: np.ndarray, dim: int = 6) -> np.ndarray:
    """A (dim, dim) square-root information with the given leading rows and negligible weight elsewhere."""
    R = np.eye(dim) * FREE_ROW_WEIGHT
    R[: rows.shape[0]] = rows
    # rotate the free rows away from the informative ones so the matrix has full rank
    q, _ = np.linalg.qr(np.vstack([rows, np.eye(dim)]).T)
    R[rows.shape[0]:] = q[:, rows.shape[0]:dim].T * FREE_ROW_WEIGHT
    return R


# ---------------------------------------------------------------------------------------------------------------
# results of the causal pass


@dataclass
class _State:
    pose: gtsam.Pose3
    vel: np.ndarray
    bias: gtsam.imuBias.ConstantBias
    sf: np.ndarray | None = None          # scale factors [acc, gyro] (6,) [-] when estimated


class _ImuOut:
    """IMU-rate output of the causal pass (``graph.output = "imu"``): the predicted state at every IMU sub-step
    (``at_key`` = row indices of the predictions at keyframe times, which the output replaces by the keyframes)
    and the sigma nodes (keyframe joint marginals and propagated covariances, NavState tangent [rot_b, pos_b,
    vel_b]).

    The rows live in growing arrays (about 130 bytes per row); ``t``, ``R``, ``p``, ``v`` are views of the filled
    part, ``io["t"]`` etc. read them as the former dict of lists did (:mod:`fgnav.replay`).
    """

    def __init__(self) -> None:
        self.n = 0
        self._buf = {"t": np.empty(0), "R": np.empty((0, 3, 3)), "p": np.empty((0, 3)), "v": np.empty((0, 3))}
        self.node_t: list = []
        self.node_R: list = []
        self.node_p: list = []
        self.node_P9: list = []
        self.P_start: np.ndarray | None = None          # (15, 15) joint marginal of the newest keyframe
        self.intervals: list = []                       # (k, params, f_c, w, dts, t_ends) to re-integrate
        self.at_key: list = []
        self.node_every: int = 1                        # a sigma node every this many IMU sub-steps

    def extend(self, t, R, p, v) -> None:
        m = len(t)
        if self.n + m > self._buf["t"].shape[0]:
            cap = max(2 * self._buf["t"].shape[0], self.n + m, 1024)
            for key, arr in self._buf.items():
                grown = np.empty((cap,) + arr.shape[1:])
                grown[:self.n] = arr[:self.n]
                self._buf[key] = grown
        for key, x in zip(("t", "R", "p", "v"), (t, R, p, v)):
            self._buf[key][self.n:self.n + m] = x
        self.n += m

    def __getitem__(self, key: str) -> np.ndarray:
        return self._buf[key][:self.n]

    t = property(lambda self: self["t"])
    R = property(lambda self: self["R"])
    p = property(lambda self: self["p"])
    v = property(lambda self: self["v"])


@dataclass
class _Causal:
    """Everything the causal pass produces."""

    t_key: list = field(default_factory=list)             # time of keyframe k
    filt_R: list = field(default_factory=list)
    filt_p: list = field(default_factory=list)
    filt_v: list = field(default_factory=list)
    filt_bias: list = field(default_factory=list)
    filt_P_pose: list = field(default_factory=list)
    filt_P_vel: list = field(default_factory=list)
    filt_sf: list = field(default_factory=list)            # scale-factor estimates [acc, gyro] when estimated
    latency_s: list = field(default_factory=list)          # solver wall time per keyframe update
    latency_cpu_s: list = field(default_factory=list)      # solver CPU time (all threads) per keyframe update
    epoch_time_s: list = field(default_factory=list)       # wall time per keyframe (factors + solver + output)
    solver_factors: list = field(default_factory=list)     # (t_s, factor slots, live factors) inside the iSAM2
    graph: gtsam.NonlinearFactorGraph = field(default_factory=gtsam.NonlinearFactorGraph)
    departed: gtsam.Values = field(default_factory=gtsam.Values)   # estimates when leaving the window
    imu_out: _ImuOut | None = None
    counts: dict = field(default_factory=dict)
    nhc_meta: list = field(default_factory=list)           # (factor index, k, Δt, σ_lat, σ_vert) per NHC factor
    filt_pose: list = field(default_factory=list)
    solver: object = None
    lever_key: int | None = None
    install_key: int | None = None
    vel_meta: list = field(default_factory=list)           # (factor index, k, z_ant_t, ω_eb_b, model, cov) with a lever
    innov: list = field(default_factory=list)              # pre-update innovations, rows as INNOVATION_COLUMNS
    stopped: bool = False                                  # ended early by fgnav.runctl.stop_requested()


# ---------------------------------------------------------------------------------------------------------------
# the graph builder and causal run


class GraphNavigator:
    """Builds the factor graph epoch by epoch and runs the incremental solver (the causal pass).

    Parameters
    ----------
    dataset, cfg : inputs and configuration (``[imu]``, ``[aiding]``, ``[alignment]``, ``[graph]``)
    initial : initial state (default: :func:`fgnav.ins.alignment.align`)
    """

    def __init__(self, dataset: Dataset, cfg: Config, initial: InitialState | None = None):
        # non-finite IMU values: InputError naming column and row; gaps over schema.IMU_BRIDGE_MAX_S: InputWarning
        S.check_imu_for_run(dataset.imu, source=f"{dataset.name}: IMU")
        self.data = dataset
        self.cfg = cfg
        self.gc = cfg.graph
        self.noise = to_si(cfg.imu)
        self.init = initial if initial is not None else align(dataset, cfg)
        self.calib, self.calib_info = initial_calib(dataset, cfg)
        self.frame = LocalFrame.at(self.init.lat_rad, self.init.lon_rad, self.init.h_m)
        self.res = _Causal()
        #: per-axis scale-factor variables (``graph.scale_factors``; ``auto`` = ``ekf.n_states >= 21``)
        self.sf_on = (self.gc.scale_factors == "on"
                      or (self.gc.scale_factors == "auto" and cfg.ekf.n_states >= 21))
        self.info: dict = {"frame": "local-level NED fixed at the alignment position",
                           "anchor_lla_deg_m": [self.init.lat_rad / DEG, self.init.lon_rad / DEG, self.init.h_m],
                           "earth_rate": bool(self.gc.use_earth_rate), "nhc_factor": self.gc.nhc_factor,
                           "smoother": self.gc.smoother, "lag_s": self.gc.lag_s,
                           "factorization": self.gc.factorization, "scale_factors": self.sf_on,
                           **self.calib_info}
        cc = cfg.aiding.constraints
        self.nhc_calib = NhcCalibration(self.calib.R_v_b, self.calib.nhc_point_b_m, cc, cc.estimate_mounting,
                                        getattr(cc, "estimate_nhc_point", False))
        if self.nhc_calib.active and self.gc.nhc_factor != "between":
            warnings.warn("graph.nhc_factor = 'custom' does not estimate the mounting/NHC point; using the "
                          "initial values", stacklevel=2)
            self.nhc_calib.est_m = self.nhc_calib.est_c = False
        self._gravity_pos = None
        self._params = None
        self._last_zupt_k = -10
        self._last_gnss_height = None
        p_gate = cfg.aiding.gnss.gate_probability
        self._chi2 = {d: float(chi2.ppf(p_gate, d)) for d in (1, 2, 3)} if p_gate > 0 else {}
        self._gate_run: dict[str, int] = {}
        self._lever_hat = np.asarray(self.calib.lever_arm_b_m, float)
        self._sf_d_prev = None
        self._install_hat = None          # causal estimate of (R_v_b, c_b) when the installation is a variable
        self.info["gnss_covariance"] = "full" if cfg.aiding.gnss.full_covariance else "diagonal"
        gnss_cfg = cfg.aiding.gnss
        if gnss_cfg.correlated_error and gnss_cfg.estimate_lever_arm:
            raise ConfigError("aiding.gnss.correlated_error with estimate_lever_arm is not supported by the graph "
                              "backends (both use the GNSS factor's lever-arm slot)")
        #: Gauss-Markov GNSS error chain: (k, t_s, R̂_t_b, ĝ_t) of the last fix with a g variable, and the new
        #: variables' initial values / stamps for the next solver update
        self._gm_last: tuple | None = None
        self._gm_keys: set[int] = set()
        self._extra_values = gtsam.Values()
        self._extra_stamps: dict = {}
        # divergence handling (module docstring)
        self._t_now = self.init.t_s
        self._t_gnss_ok = self.init.t_s       # last GNSS position that passed the gate (no reset)
        self._reset_times: list[float] = []
        self._lockout = False
        self._pending: InitialState | None = None
        self._chain_starts = {0}
        self.invalid: list[tuple[float, float]] = []
        self.divergences: list[dict] = []

    # --- parameters ------------------------------------------------------------------------------------
    def _imu_params(self, pos_t: np.ndarray):
        if self._params is not None and np.linalg.norm(pos_t - self._gravity_pos) < GRAVITY_UPDATE_M:
            return self._params
        n = self.noise
        p = gtsam.PreintegrationCombinedParams(self.frame.gravity_t(pos_t))
        p.setGyroscopeCovariance(np.eye(3) * n.gyro_wn_radps_rthz**2)
        p.setAccelerometerCovariance(np.eye(3) * n.acc_wn_mps2_rthz**2)
        p.setIntegrationCovariance(np.eye(3) * self.gc.integration_sigma**2)
        # Gauss-Markov bias approximated by a random walk of the same driving density q = 2σ²/τ
        p.setBiasOmegaCovariance(np.eye(3) * n.gyro_bias_q)
        p.setBiasAccCovariance(np.eye(3) * n.acc_bias_q)
        if self.gc.use_earth_rate:
            p.setOmegaCoriolis(self.frame.omega_ie_t)
        self._params, self._gravity_pos = p, np.asarray(pos_t, float).copy()
        return p

    def _isam2_params(self, tight: bool = False, factorization: str | None = None,
                      reuse_factor_slots: bool = False) -> gtsam.ISAM2Params:
        """iSAM2 parameters. ``reuse_factor_slots`` (the fixed-lag smoother only): marginalisation empties factor
        slots, which iSAM2 keeps (5 per keyframe, 17 491 after an hour for 43 live factors) and which make its
        periodic batch re-elimination slower as the drive goes on (solver p95 0.65 → 0.93 ms over the hour;
        ``findUnusedFactorSlots`` keeps it flat). A full iSAM2 never empties slots, and the flag would make each of
        its updates scan the whole graph for free slots, so it is off there."""
        p = gtsam.ISAM2Params()
        p.findUnusedFactorSlots = reuse_factor_slots
        if tight:
            p.setRelinearizeThreshold(1e-12)
            p.relinearizeSkip = 1
            gn = gtsam.ISAM2GaussNewtonParams()
            gn.setWildfireThreshold(0.0)
            p.setOptimizationParams(gn)
        else:
            p.setRelinearizeThreshold(self.gc.relinearize_threshold)
            p.relinearizeSkip = self.gc.relinearize_skip
        p.setFactorization("QR" if (factorization or self.gc.factorization) == "qr" else "CHOLESKY")
        return p

    # --- error messages --------------------------------------------------------------------------------
    def describe_key(self, key: int) -> str:
        sym = gtsam.Symbol(key)
        name = f"{chr(sym.chr())}{sym.index()}"
        what = {"x": "pose", "v": "velocity", "b": "IMU bias", "l": "GNSS lever arm", "e": "effective IMU bias",
                "s": "IMU scale factors", "g": "GNSS correlated error (apparent lever arm)"}.get(chr(sym.chr()),
                                                                                                "variable")
        k = sym.index()
        if chr(sym.chr()) in "xvbesg" and k < len(self.res.t_key):
            return f"{name} ({what} at t = {self.res.t_key[k]:.3f} s)"
        return f"{name} ({what})"

    def solver_error(self, exc: Exception, during: str) -> GraphSolverError:
        msg = str(exc)
        m = re.search(r"variable\s+(\d+)", msg)
        if m is None:
            first = next((line for line in msg.splitlines() if line.strip()), type(exc).__name__)
            return GraphSolverError(f"{during}: GTSAM failed: {first.strip()}")
        where = self.describe_key(int(m.group(1)))
        hint = ("the system is indeterminate there: a variable without enough constraints (a missing prior, a "
                "rank-deficient factor) or badly scaled noise (try graph.factorization = 'qr')")
        return GraphSolverError(f"{during}: the linear system is indeterminate near {where}; {hint}")

    @staticmethod
    def key_in_error(exc: Exception) -> int | None:
        m = re.search(r"variable\s+(\d+)", str(exc))
        return int(m.group(1)) if m else None

    # --- initial factors -------------------------------------------------------------------------------
    def _initial(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict,
                 ini: InitialState | None = None, k: int = 0) -> _State:
        """Priors on x_k, v_k, b_k (and s_k) from the alignment ``ini`` (default: the initial one); at k = 0 also
        the static lever-arm and installation variables."""
        ini = self.init if ini is None else ini
        fr = self.frame
        R_t_ned = fr.R_t_ned(ini.lat_rad, ini.lon_rad)
        R_t_b = R_t_ned @ ini.R_ned_b
        p_t = fr.pos_t(ini.lat_rad, ini.lon_rad, ini.h_m)
        v_t = R_t_ned @ ini.vel_ned_mps
        pose = gtsam.Pose3(gtsam.Rot3(R_t_b), p_t)
        cov_att = R_t_ned @ np.diag(ini.sigma_att_rad**2) @ R_t_ned.T
        cov_pos = R_t_ned @ np.diag(ini.sigma_pos_ned_m**2) @ R_t_ned.T
        P0 = _pose_cov_to_tangent(R_t_b, cov_att, cov_pos)
        bias = gtsam.imuBias.ConstantBias(np.asarray(ini.acc_bias_mps2, float), np.asarray(ini.gyro_bias_radps, float))
        graph.add(gtsam.PriorFactorPose3(X(k), pose, gtsam.noiseModel.Gaussian.Covariance(P0)))
        graph.add(gtsam.PriorFactorVector(V(k), v_t, gtsam.noiseModel.Gaussian.Covariance(
            R_t_ned @ np.diag(ini.sigma_vel_ned_mps**2) @ R_t_ned.T)))
        graph.add(gtsam.PriorFactorConstantBias(B(k), bias, gtsam.noiseModel.Diagonal.Sigmas(
            np.concatenate([ini.sigma_acc_bias_mps2, ini.sigma_gyro_bias_radps]))))
        values.insert(X(k), pose)
        values.insert(V(k), v_t)
        values.insert(B(k), bias)
        for key in (X(k), V(k), B(k)):
            stamps[key] = ini.t_s
        sf0 = None
        if self.sf_on:
            sf0 = np.zeros(6)
            n = self.noise
            sig = np.maximum(np.r_[np.full(3, n.acc_sf_sigma), np.full(3, n.gyro_sf_sigma)], SF_SIGMA_MIN)
            graph.add(gtsam.PriorFactorVector(SF(k), sf0, gtsam.noiseModel.Diagonal.Sigmas(sig)))
            values.insert(SF(k), sf0)
            stamps[SF(k)] = ini.t_s
        if k > 0:
            return _State(pose, v_t, bias, sf0)
        if self.cfg.aiding.gnss.estimate_lever_arm:
            self.res.lever_key = L(0)
            graph.add(gtsam.PriorFactorPoint3(L(0), self.calib.lever_arm_b_m,
                                              gtsam.noiseModel.Isotropic.Sigma(3, self.cfg.aiding.gnss.lever_arm_sigma_m)))
            values.insert(L(0), np.asarray(self.calib.lever_arm_b_m, float))
            stamps[L(0)] = ini.t_s
        c = self.nhc_calib
        if c.active:
            self.res.install_key = M(0)
            T0 = gtsam.Pose3(gtsam.Rot3(c.R_v_b.T), c.c)
            tight = 1e-6
            sig = np.array([tight, c.sig_m if c.est_m else tight, c.sig_m if c.est_m else tight,
                            *(np.full(3, c.sig_c) if c.est_c else np.full(3, tight))])
            graph.add(gtsam.PriorFactorPose3(M(0), T0, gtsam.noiseModel.Diagonal.Sigmas(sig)))
            values.insert(M(0), T0)
            stamps[M(0)] = ini.t_s
        return _State(pose, v_t, bias, sf0)

    # --- measurement factors ---------------------------------------------------------------------------
    def _predicted_cov(self, pim, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Approximate predicted position, velocity and attitude covariances in ``t`` at the new keyframe (for
        gating and the innovations; attitude: world-frame left perturbation).

        Previous keyframe's marginals carried over Δt (cross-covariances ignored: a conservative gate) plus the
        preintegration noise (GTSAM order [rot, pos, vel, ...], frame of the previous keyframe).
        """
        res = self.res
        R = res.filt_R[-1]
        Pp, Pv = res.filt_P_pose[-1], res.filt_P_vel[-1]
        C = pim.preintMeasCov()
        P_att = R @ Pp[:3, :3] @ R.T
        g_x = skew(np.asarray(self._params.n_gravity, float))
        P_pos = R @ Pp[3:, 3:] @ R.T + dt_s**2 * Pv + R @ C[3:6, 3:6] @ R.T
        P_vel = Pv + dt_s**2 * g_x @ P_att @ g_x.T + R @ C[6:9, 6:9] @ R.T
        P_att_new = P_att + R @ C[:3, :3] @ R.T
        return P_pos, P_vel, P_att_new

    def _record_innovation(self, t_s: float, m, nav_e: NavPoint, calib: Calib, P_e: dict | None) -> int:
        """Append the pre-update innovation of ``m`` to ``res.innov`` (rows as the EKF's); returns the first row.

        The shared model's residual ``z − h`` at the predicted state in ECEF (the EKF's world frame, so that the
        components compare line by line) and ``S = Σ J P Jᵀ + R`` over the position, velocity and attitude blocks
        of the predicted covariance (cross-covariances and the bias/installation uncertainty neglected). With the
        correlated GNSS error, ``calib.gnss_err_w_m`` is its prediction φ ĝ, ``P_e["gnss_err"]`` its predicted
        covariance and ``P_e["pos_gnss_err"]`` its cross-covariance with the predicted position (ECEF,
        :meth:`_gm_predict`): the residual and S the gate decided on.
        """
        first = len(self.res.innov)
        if P_e is None:
            return first
        lin = m.linearize(nav_e, calib, ECEF)
        S_cov = np.array(lin.cov, float)
        for block in ("pos", "vel", "att", "gnss_err"):
            J = lin.jac.get(block)
            if J is not None and block in P_e:
                S_cov = S_cov + J @ P_e[block] @ J.T
        if "pos_gnss_err" in P_e:
            # cross-covariance of the predicted position and GNSS error (_gm_predict)
            Jc = lin.jac["pos"] @ P_e["pos_gnss_err"] @ lin.jac["gnss_err"].T
            S_cov = S_cov + Jc + Jc.T
        y = lin.residual
        try:
            nis = float(y @ np.linalg.solve(S_cov, y))
        except np.linalg.LinAlgError:
            nis = float("inf")
        sig = np.sqrt(np.diag(S_cov))
        for i in range(y.size):
            self.res.innov.append([t_s, m.kind, i, float(y[i]), float(sig[i]), float(y[i] / sig[i]), True, nis])
        return first

    def _mark_rejected(self, first: int) -> None:
        for row in self.res.innov[first:]:
            row[6] = False

    def _gate(self, kind: str, r: np.ndarray, S_cov: np.ndarray) -> bool:
        """True if the innovation ``r`` passes the chi-square gate (``aiding.gnss.gate_probability``)."""
        p = self.cfg.aiding.gnss.gate_probability
        if p <= 0:
            return True
        nis = float(r @ np.linalg.solve(S_cov, r))
        if nis > self._chi2[r.size]:
            n_rej = self._gate_run.get(kind, 0) + 1
            if n_rej <= self.gc.gate_reset_count:
                self._gate_run[kind] = n_rej
                self.res.counts[f"{kind}_gated"] = self.res.counts.get(f"{kind}_gated", 0) + 1
                return False
            # a long run of rejections means the state, not the measurements, is wrong: accept again
            self.res.counts[f"{kind}_gate_reset"] = self.res.counts.get(f"{kind}_gate_reset", 0) + 1
            self._gate_run_reset(self._t_now)
        elif kind == "gnss_pos":
            self._t_gnss_ok = self._t_now
        self._gate_run[kind] = 0
        return True

    # --- divergence (module docstring) -----------------------------------------------------------------
    def _gate_run_reset(self, t_s: float) -> None:
        """Book a gate-run reset at ``t_s``: the output since the last gated fix was wrong; a second reset within
        DIVERGENCE_WINDOW_S (at an earlier epoch) means the reset did not hold (as the EKF)."""
        self._lockout |= book_gate_reset(self._reset_times, self.invalid, self._t_gnss_ok, t_s)

    def divergence(self) -> str | None:
        """Why the newest state must be re-initialised, or None (the EKF's tests on the marginals)."""
        res = self.res
        Pp, Pv = res.filt_P_pose[-1], res.filt_P_vel[-1]
        if not all(np.all(np.isfinite(a)) for a in (Pp, Pv, res.filt_p[-1], res.filt_v[-1], res.filt_R[-1])):
            return "NaN/inf in the state or its marginal covariance"
        d_pos, d_vel = np.diag(Pp)[3:], np.diag(Pv)
        if min(d_pos.min(), d_vel.min()) < 0:
            return "negative variance in the marginal covariance"
        if d_pos.max() > DIVERGED_POS_SIGMA_M**2 or d_vel.max() > DIVERGED_VEL_SIGMA_MPS**2:
            return (f"covariance blow-up (position sigma {np.sqrt(d_pos.max()):.3g} m, velocity sigma "
                    f"{np.sqrt(d_vel.max()):.3g} m/s)")
        if self._lockout:
            return (f"a second GNSS gate-run reset within {DIVERGENCE_WINDOW_S:g} s: the reset onto the fixes did "
                    "not hold")
        return None

    def diverged(self, reason: str, t_detected: float, t_from: float) -> bool:
        """Record, warn, and schedule a re-alignment from the data after ``t_from``; True if impossible."""
        t_bad = min([self._t_gnss_ok] + [a for a, b in self.invalid if b > t_detected - DIVERGENCE_WINDOW_S])
        self.invalid.append((t_bad, t_detected))
        event = {"t_detected_s": t_detected, "reason": reason, "invalid_from_s": t_bad}
        self.divergences.append(event)
        try:
            self._pending = realign_after(self.data, self.cfg, t_from)
        except (ValueError, ConfigError) as e:
            event["realigned"] = f"impossible ({e}); output ends here"
            warnings.warn(f"{self.cfg.backend}: graph diverged at t = {t_detected:.3f} s ({reason}); re-alignment "
                          f"impossible ({e}): the solution ends there", DivergenceWarning, stacklevel=4)
            return True
        event["t_realigned_s"] = self._pending.t_s
        warnings.warn(f"{self.cfg.backend}: graph diverged at t = {t_detected:.3f} s ({reason}); re-initialised "
                      f"from the GNSS fixes at t = {self._pending.t_s:.3f} s (new chain)", DivergenceWarning,
                      stacklevel=4)
        return False

    def _new_chain(self, k: int, solver, window: list, fixed_lag: bool) -> _State:
        """Keyframe ``k`` at the pending alignment's time with its priors and no link to keyframe k - 1."""
        ini, self._pending = self._pending, None
        res = self.res
        res.t_key.append(float(ini.t_s))
        graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        self._initial(graph, values, stamps, ini, k)
        for static_key in (res.lever_key, res.install_key):
            if static_key is not None:
                stamps[static_key] = float(ini.t_s)
        if fixed_lag:
            self._save_departing(solver, window, float(ini.t_s) - self.gc.lag_s)
        window.append(k)
        self._chain_starts.add(k)
        self._update(solver, graph, values, stamps, fixed_lag, k)
        self._store_output(k, solver)
        self._last_zupt_k = -10
        self._last_gnss_height = None
        self._gm_last = None
        self._sf_d_prev = None
        self._gate_run = {}
        self._reset_times = []
        self._lockout = False
        self._t_gnss_ok = float(ini.t_s)
        self._t_now = float(ini.t_s)
        res.counts["reinitialisations"] = res.counts.get("reinitialisations", 0) + 1
        return self._estimate(solver, k)

    def _measurement_factors(self, k: int, t_s: float, meas: list, pred: _State, omega_ib_b: np.ndarray,
                             dt_prev_s: float, graph: gtsam.NonlinearFactorGraph, pim=None) -> None:
        gc, cc, gg = self.cfg.aiding.gnss, self.cfg.aiding.constraints, self.gc
        fr = self.frame
        R_hat = pred.pose.rotation().matrix()
        omega_eb_b = omega_ib_b - pred.bias.gyroscope() - (R_hat.T @ fr.omega_ie_t if gg.use_earth_rate else 0.0)
        lever = self._lever_hat
        counts = self.res.counts
        zupt_here = False
        P_pos_pred = P_vel_pred = P_e = nav_e = calib = None
        if pim is not None and self.res.filt_P_pose:
            P_pos_pred, P_vel_pred, P_att_pred = self._predicted_cov(pim, dt_prev_s)
            R_e_t = fr.world.R_ecef_w
            P_e = {"pos": R_e_t @ P_pos_pred @ R_e_t.T, "vel": R_e_t @ P_vel_pred @ R_e_t.T,
                   "att": R_e_t @ P_att_pred @ R_e_t.T}
            nav_e = NavPoint(fr.world.pos_to_ecef(pred.pose.translation()), R_e_t @ pred.vel, R_e_t @ R_hat,
                             omega_eb_b)
            R_v_b_hat, c_hat = self._install_hat or (self.nhc_calib.R_v_b, self.nhc_calib.c)
            calib = Calib(np.asarray(lever, float), R_v_b_hat, c_hat)
        for m in meas:
            kind = m.kind
            counts[kind] = counts.get(kind, 0) + 1
            # the predicted Gauss-Markov GNSS error (φ ĝ, its covariance P_g in t) before the innovation, so that
            # the recorded z − h and S are the ones the gate uses: h = p + R l + φ ĝ, S += R_e_t P_g R_e_tᵀ
            gm = (self._gm_predict(t_s, self._R_t_ned0(), k - 1 if k > 0 else None, dt_prev_s)
                  if kind == "gnss_pos" and gc.correlated_error else None)
            if kind in ("gnss_pos", "gnss_vel", "zupt", "heading") or (kind == "nhc" and k > 0):
                if gm is not None and P_e is not None:
                    R_e_t = fr.world.R_ecef_w
                    first = self._record_innovation(
                        t_s, m, nav_e, replace(calib, gnss_err_w_m=R_e_t @ gm[0]),
                        {**P_e, "gnss_err": R_e_t @ gm[1] @ R_e_t.T, "pos_gnss_err": R_e_t @ gm[2] @ R_e_t.T})
                else:
                    first = self._record_innovation(t_s, m, nav_e, calib, P_e)
            if kind == "gnss_pos":
                z_t = fr.world.pos_from_ecef(m.pos_ecef)
                R_t_ned = fr.R_t_ned(m.lat_rad, m.lon_rad)
                cov = _ned_cov_t(R_t_ned, m.sigma_ned_m, m.cov_ned_m2)
                if P_pos_pred is not None:
                    r = z_t - (pred.pose.translation() + R_hat @ lever)
                    S_gate = P_pos_pred + cov
                    if gm is not None:
                        r = r - gm[0]
                        S_gate = S_gate + gm[1] + gm[2] + gm[2].T
                    if not self._gate(kind, r, S_gate):
                        self._mark_rejected(first)
                        continue
                kern = gg.robust_kernel_gnss_pos if gg.robust_kernel_gnss_pos != "default" else gc.robust_kernel
                model = _robust(kern, gc.robust_k, gtsam.noiseModel.Gaussian.Covariance(cov))
                if gm is not None:
                    self._gm_factors(k, t_s, R_hat, lever, gm[0], graph)
                    graph.add(gtsam.GPSFactorArmCalib(X(k), G(k), z_t, model))
                elif self.res.lever_key is not None:
                    graph.add(gtsam.GPSFactorArmCalib(X(k), self.res.lever_key, z_t, model))
                else:
                    graph.add(gtsam.GPSFactorArm(X(k), z_t, lever, model))
            elif kind == "gnss_vel":
                R_t_ned = fr.R_t_ned(m.lat_rad, m.lon_rad)
                v_t = R_t_ned @ np.asarray(m.vel_ned_mps, float) - R_hat @ np.cross(omega_eb_b, lever)
                cov = _ned_cov_t(R_t_ned, m.sigma_ned_mps, m.cov_ned_mps2)
                if P_vel_pred is not None and not self._gate(kind, v_t - pred.vel, P_vel_pred + cov):
                    self._mark_rejected(first)
                    continue
                kern = gg.robust_kernel_gnss_vel if gg.robust_kernel_gnss_vel != "default" else gc.robust_kernel
                model = _robust(kern, gc.robust_k, gtsam.noiseModel.Gaussian.Covariance(cov))
                if self.res.lever_key is not None:
                    z_ant_t = R_t_ned @ np.asarray(m.vel_ned_mps, float)
                    self.res.vel_meta.append((self.res.graph.size() + graph.size(), k, z_ant_t, omega_eb_b.copy(),
                                              model, cov))
                    graph.add(gnss_velocity_lever_factor(X(k), V(k), self.res.lever_key, z_ant_t, omega_eb_b, model))
                else:
                    graph.add(gtsam.PriorFactorVector(V(k), v_t, model))
            elif kind == "zupt":
                # the shared rule: an IMU-stillness ZUPT only while our own speed is low (a vibration-free steady
                # drive looks still to an IMU)
                if m.source == "imu_still" and np.linalg.norm(pred.vel) > cc.zupt_imu_max_speed_mps:
                    counts["zupt_rejected_moving"] = counts.get("zupt_rejected_moving", 0) + 1
                    del self.res.innov[first:]          # as the EKF: not a measurement at speed
                    continue
                # the EKF's chi-square gate on every measurement: a stillness detection while the vehicle creeps
                # (e.g. reversing at 0.4 m/s into a parking space) contradicts the predicted velocity; no gate-run
                # reset for constraints (as the EKF)
                if P_vel_pred is not None and self._chi2:
                    S_z = P_vel_pred + np.eye(3) * m.sigma_mps**2
                    if float(pred.vel @ np.linalg.solve(S_z, pred.vel)) > self._chi2[3]:
                        counts["zupt_gated"] = counts.get("zupt_gated", 0) + 1
                        self._mark_rejected(first)
                        continue
                model = _robust(gg.robust_kernel_zupt, gg.robust_k_constraints,
                                gtsam.noiseModel.Isotropic.Sigma(3, m.sigma_mps))
                graph.add(gtsam.PriorFactorVector(V(k), np.zeros(3), model))
                if self._last_zupt_k == k - 1 and k > 0:
                    # zero displacement (velocity sigma · Δt) and, with aiding.constraints.zaru, zero rotation
                    # (angular-rate sigma · Δt; Groves 2013 §15.3.3); Pose3 tangent order [rotation, translation]
                    if cc.zaru:
                        base = gtsam.noiseModel.Diagonal.Sigmas(np.concatenate(
                            [np.full(3, cc.zaru_sigma_radps * dt_prev_s), np.full(3, m.sigma_mps * dt_prev_s)]))
                    else:
                        rows = np.hstack([np.zeros((3, 3)), np.eye(3) / (m.sigma_mps * dt_prev_s)])
                        base = gtsam.noiseModel.Gaussian.SqrtInformation(_partial_sqrt_info(rows))
                    graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), gtsam.Pose3(), _robust(
                        gg.robust_kernel_zupt, gg.robust_k_constraints, base)))
                zupt_here = True
            elif kind == "nhc":
                if k == 0:
                    continue
                if gg.nhc_factor == "between":
                    self.res.nhc_meta.append((self.res.graph.size() + graph.size(), k, dt_prev_s,
                                              m.sigma_lateral_mps, m.sigma_vertical_mps))
                    if self.res.install_key is not None:
                        graph.add(nhc_installation_factor(X(k - 1), X(k), self.res.install_key, m.sigma_lateral_mps,
                                                          m.sigma_vertical_mps, dt_prev_s, gg.robust_kernel_nhc,
                                                          gg.robust_k_constraints))
                    else:
                        graph.add(self.nhc_between(k, dt_prev_s, m.sigma_lateral_mps, m.sigma_vertical_mps))
                else:
                    model = _robust(gg.robust_kernel_nhc, gg.robust_k_constraints, gtsam.noiseModel.Diagonal.Sigmas(
                        np.array([m.sigma_lateral_mps, m.sigma_vertical_mps])))
                    graph.add(_nhc_custom_factor(X(k), V(k), self.calib.R_v_b, self.calib.nhc_point_b_m,
                                                 omega_eb_b, model))
            elif kind == "height":
                if self._last_gnss_height is None:
                    continue
                _, h_ref, sig_ref = self._last_gnss_height
                sig = max(sig_ref, gg.height_sigma_floor_m)
                if P_e is not None:
                    self._record_innovation(t_s, HeightMeas(m.t_s, h_ref, sig), nav_e, calib, P_e)
                p_hat = pred.pose.translation()
                lat, lon, h_hat = fr.world.lla(p_hat)
                up_t = -fr.R_t_ned(lat, lon)[:, 2]
                z = p_hat + up_t * (h_ref - h_hat)
                Rsi = _partial_sqrt_info((up_t / sig)[None, :], 3)
                graph.add(gtsam.PoseTranslationPrior3D(X(k), z, _robust(
                    gg.robust_kernel_height, gg.robust_k_constraints, gtsam.noiseModel.Gaussian.SqrtInformation(Rsi, False))))
            elif kind == "heading":
                p_hat = pred.pose.translation()
                lat, lon, _ = fr.world.lla(p_hat)
                R_t_ned = fr.R_t_ned(lat, lon)
                psi_hat = R_to_euler(R_t_ned.T @ R_hat)[2]
                d_psi = float(np.angle(np.exp(1j * (m.heading_rad - psi_hat))))
                d_t = R_t_ned[:, 2]
                R_meas = exp_so3(d_psi * d_t) @ R_hat
                Rsi = _partial_sqrt_info(((R_hat.T @ d_t) / m.sigma_rad)[None, :], 3)
                graph.add(gtsam.PoseRotationPrior3D(X(k), gtsam.Rot3(R_meas), _robust(
                    gg.robust_kernel_heading, gg.robust_k_constraints,
                    gtsam.noiseModel.Gaussian.SqrtInformation(Rsi, False))))
            else:
                counts[f"ignored_{kind}"] = counts.get(f"ignored_{kind}", 0) + 1
        if zupt_here:
            self._last_zupt_k = k

    def _R_t_ned0(self) -> np.ndarray:
        """NED axes at the anchor in t (the Gauss-Markov Σ is defined there; over a city they turn by < 1e-3)."""
        return self.frame.R_t_ned(self.frame.lat0_rad, self.frame.lon0_rad)

    def _gm_predict(self, t_s: float, R_t_ned: np.ndarray, k_prev: int | None = None, dt_s: float = 0.0
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Predicted Gauss-Markov GNSS error at ``t_s`` in t: (φ ĝ_j, φ² P_j + (1 − φ²) Σ, C), or (0, Σ, 0) at the
        first fix of a chain.

        C (3, 3) = Cov(p̂, ĝ) is the cross-covariance of the predicted IMU position (carried from keyframe
        ``k_prev`` over ``dt_s``: p + v Δt) with the predicted error, φ (Cov(p_prev, g_j) + Δt Cov(v_prev, g_j))
        from one joint marginal of (x_prev, v_prev, g_j). A fix determines p + g much better than either (the
        filter's estimates of p and g are strongly negatively correlated), so without C the innovation covariance
        of h = p + R l + g overstates the spread (measured on tests/test_gnss_correlated.py, seed 1: normalised
        innovation RMS 0.51 without C, EKF 1.01).
        """
        Sig = gnss_gm_cov(self.cfg.aiding.gnss, R_t_ned)
        C = np.zeros((3, 3))
        if self._gm_last is None:
            return np.zeros(3), Sig, C
        k_j, t_j, R_j, g_j = self._gm_last
        phi = gm_phi(t_s - t_j, self.cfg.aiding.gnss.correlated_tau_s)
        solver = self.res.solver
        try:
            g_j = R_j @ (np.asarray(solver.calculateEstimatePoint3(G(k_j)), float) - self._lever_hat)
            P_j = R_j @ solver.marginalCovariance(G(k_j)) @ R_j.T
        except (RuntimeError, IndexError, ValueError):   # already marginalized out of the window
            return phi * g_j, Sig, C
        if k_prev is not None:
            src = _isam2_of(solver)
            try:
                J = np.asarray(src.jointMarginalCovariance(gtsam.KeyVector([X(k_prev), V(k_prev), G(k_j)]))
                               .fullMatrix(), float)
            except (RuntimeError, IndexError, ValueError):
                J = None
            if J is not None:
                # order [rot_b, pos_b (x), v_t, a_j]: δp_t = R δp_b, δg_t = R_j δa
                R_p = self.res.filt_R[k_prev]
                C = phi * (R_p @ J[3:6, 9:12] + dt_s * J[6:9, 9:12]) @ R_j.T
        return phi * g_j, phi**2 * P_j + (1.0 - phi**2) * Sig, C

    def _gm_factors(self, k: int, t_s: float, R_hat: np.ndarray, lever: np.ndarray, g_pred: np.ndarray,
                    graph: gtsam.NonlinearFactorGraph) -> None:
        """Variable g_k (apparent lever arm a = l + R̂ᵀ g, module docstring) with its Gauss-Markov prior or the
        transition factor from the previous fix's variable."""
        gc = self.cfg.aiding.gnss
        lever = np.asarray(lever, float)
        Sig = gnss_gm_cov(gc, self._R_t_ned0())
        lin = gtsam.Values()
        lin.insert(G(k), np.zeros(3))
        # Jacobian factors take diagonal noise only: whiten by the Cholesky factor, Σ = C Cᵀ
        unit = gtsam.noiseModel.Unit.Create(3)
        if self._gm_last is None:
            # g_k = R̂ (a_k − l) ~ N(0, Σ)
            Ci = np.linalg.inv(np.linalg.cholesky(Sig))
            jf = gtsam.JacobianFactor(G(k), Ci @ R_hat, Ci @ R_hat @ lever, unit)
        else:
            k_j, t_j, R_j, _ = self._gm_last
            phi = gm_phi(t_s - t_j, gc.correlated_tau_s)
            lin.insert(G(k_j), np.zeros(3))
            # g_k − φ g_j = R̂_k a_k − φ R̂_j a_j − (R̂_k − φ R̂_j) l ~ N(0, (1 − φ²) Σ)
            Ci = np.linalg.inv(np.linalg.cholesky((1.0 - phi**2) * Sig))
            jf = gtsam.JacobianFactor(G(k_j), -phi * Ci @ R_j, G(k), Ci @ R_hat, Ci @ (R_hat - phi * R_j) @ lever,
                                      unit)
        graph.add(gtsam.LinearContainerFactor(jf, lin))
        self._extra_values.insert(G(k), lever + R_hat.T @ g_pred)
        self._extra_stamps[G(k)] = float(t_s)
        self._gm_keys.add(k)
        self._gm_last = (k, float(t_s), R_hat.copy(), np.asarray(g_pred, float).copy())

    def nhc_between(self, k: int, dt_s: float, sig_lat: float, sig_vert: float):
        """The NHC between-factor of keyframes (k-1, k) with the current installation estimate."""
        c = self.nhc_calib
        Rsi = nhc_sqrt_information(c.R_v_b, c.c, sig_lat, sig_vert, dt_s)
        model = _robust(self.gc.robust_kernel_nhc, self.gc.robust_k_constraints,
                        gtsam.noiseModel.Gaussian.SqrtInformation(Rsi, False))
        return gtsam.BetweenFactorPose3(X(k - 1), X(k), gtsam.Pose3(), model)

    def refit_installation(self, poses) -> None:
        """Fit the mounting/NHC point to the NHC keyframe pairs of ``poses`` (Values or list of Pose3)."""
        meta = self.res.nhc_meta
        if not self.nhc_calib.active or not meta:
            return
        m = np.asarray(meta, float)
        pairs = np.column_stack([m[:, 1] - 1, m[:, 1]]).astype(int)
        self.nhc_calib.fit(_twists(poses, pairs), m[:, 2], m[:, 3:5])

    def graph_for_smoothing(self, vals: gtsam.Values | None) -> gtsam.NonlinearFactorGraph:
        """The full graph with C++ factors only, for the whole-graph solves.

        The causal pass's Python factors (NHC with the installation variable, GNSS velocity with the lever-arm
        variable) are replaced by NHC between-factors with the current installation estimate and velocity priors
        compensated with the lever arm and attitude of ``vals`` (the latest solution); the alternation in
        :func:`_smooth` refits both.
        """
        res = self.res
        if not ((self.nhc_calib.active and res.nhc_meta) or res.vel_meta):
            return res.graph
        skip = {int(m[0]) for m in res.nhc_meta} if self.nhc_calib.active else set()
        skip |= {int(m[0]) for m in res.vel_meta}
        g = gtsam.NonlinearFactorGraph()
        for i in range(res.graph.size()):
            f = res.graph.at(i)
            if i in skip or (res.install_key is not None and res.install_key in f.keys()):
                continue
            g.add(f)
        if self.nhc_calib.active:
            for _, k, dt, sl, sv in res.nhc_meta:
                g.add(self.nhc_between(int(k), dt, sl, sv))
        if res.vel_meta:
            # velocity priors compensated with the current lever arm, and the velocities' information on the lever
            # arm as a prior on l: its gradient at the current velocities equals the joint factor's (thesis
            # Δv = R (ω × l)), so the alternation's fixed point is the joint optimum (the lever covariance counts
            # the velocity information twice and is optimistic)
            l_b = np.asarray(vals.atPoint3(res.lever_key), float)
            info = np.zeros((3, 3))
            rhs = np.zeros(3)
            for _, k, z, w, model, cov in res.vel_meta:
                R = vals.atPose3(X(int(k))).rotation().matrix()
                g.add(gtsam.PriorFactorVector(V(int(k)), z - R @ np.cross(w, l_b), model))
                A = R @ skew(w)
                Wc = np.linalg.inv(cov)
                info += A.T @ Wc @ A
                rhs += A.T @ Wc @ (z - vals.atVector(V(int(k))))
            if np.linalg.cond(info) < 1e12:
                g.add(gtsam.PriorFactorPoint3(res.lever_key, np.linalg.solve(info, rhs),
                                              gtsam.noiseModel.Gaussian.Information(info)))
        return g

    # --- the causal pass -------------------------------------------------------------------------------
    def run(self, progress: bool = False) -> _Causal:
        """Process every epoch; fill the filtered output and the full graph.

        Every :data:`STOP_CHECK_KEYFRAMES` keyframes :func:`fgnav.runctl.stop_requested` is polled; when set, the
        pass ends before the next epoch with everything processed so far and ``res.stopped = True``.
        """
        gg = self.gc
        res = self.res
        fixed_lag = gg.smoother == "fixed_lag"
        solver = (gtsam.IncrementalFixedLagSmoother(gg.lag_s, self._isam2_params(reuse_factor_slots=True)) if fixed_lag
                  else gtsam.ISAM2(self._isam2_params()))
        res.solver = solver
        graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        state = self._initial(graph, values, stamps)
        res.t_key.append(self.init.t_s)
        want_imu = gg.output == "imu"
        if want_imu:
            res.imu_out = _ImuOut()
        self._update(solver, graph, values, stamps, fixed_lag, 0)
        self._store_output(0, solver)
        state = self._estimate(solver, 0)
        window: list[int] = [0]
        t_imu_all = self.data.imu[S.T].to_numpy(float)
        node_every = max(1, int(round(SIGMA_NODE_S / float(np.median(np.diff(t_imu_all)))))) if want_imu else 0
        if want_imu:
            res.imu_out.node_every = node_every      # the smoothed rows re-integrate with the same nodes
        stream_info: dict = {}
        epochs = iter_epochs(self.data, self.cfg, self.init.t_s, info=stream_info,
                             force_nhc=self.nhc_calib.active)
        kf_dt = 1.0 / gg.keyframe_rate_hz
        pbar = None
        if progress:
            from tqdm import tqdm
            pbar = tqdm(total=self.data.duration_s, unit="s", desc=f"{self.cfg.backend}", leave=False)
        k = 0
        k_stop_check = 0
        t_imu = self.data.imu[S.T].to_numpy(float)
        omega_last = np.zeros(3)
        for ep in epochs:
            if k >= k_stop_check:
                k_stop_check = k + STOP_CHECK_KEYFRAMES
                if runctl.stop_requested():
                    res.stopped = True
                    break
            seg = ep.segment
            if self._pending is not None:
                if ep.t_s < self._pending.t_s - T_EPS_S:
                    continue                         # waiting for the new alignment: no keyframe
                t_new = float(self._pending.t_s)
                k += 1
                state = self._new_chain(k, solver, window, fixed_lag)
                seg = imu_segment(*imu_arrays(self.data), t_new, ep.t_s)
            if seg.n == 0:
                res.counts["empty_epochs"] = res.counts.get("empty_epochs", 0) + 1
                continue
            # the longest IMU row interval touching this segment (a long row may be split over several epochs)
            row_dt = t_imu[seg.rows] - t_imu[np.maximum(seg.rows - 1, 0)]
            gap = float(row_dt.max())
            if gap > REINIT_GAP_S:
                t_gap_end = float(t_imu[seg.rows[int(np.argmax(row_dt))]])
                if self.diverged(f"IMU gap of {gap:.2f} s: too long to bridge", ep.t_s, max(t_gap_end, ep.t_s)):
                    break
                continue
            # split a long segment into keyframes at most kf_dt apart (only the last carries measurements)
            bounds = [seg.t_start_s]
            n_sub = int(np.ceil((seg.t_end_s - seg.t_start_s) / kf_dt - 1e-6))
            for i in range(1, n_sub):
                bounds.append(seg.t_start_s + i * (seg.t_end_s - seg.t_start_s) / n_sub)
            bounds.append(seg.t_end_s)
            t_start_sub = np.concatenate([[seg.t_start_s], seg.t_s[:-1]])
            for j in range(1, len(bounds)):
                tic = time.perf_counter()
                ta, tb = bounds[j - 1], bounds[j]
                last = j == len(bounds) - 1
                # sub-steps of this keyframe interval (split at the bounds; rows are mean rates)
                s0 = np.maximum(t_start_sub, ta)
                s1 = np.minimum(seg.t_s, tb)
                dts = s1 - s0
                use = dts > MIN_DT_S
                if not use.any():
                    continue
                w = seg.gyro_radps[use]
                f = seg.acc_mps2[use]
                dts = dts[use]
                t_ends = s1[use]
                if self.sf_on:
                    # the current scale-factor estimate applied to the raw rows: ω' = ω̃ / (1 + ŝ_g), likewise f'
                    sf_hat = state.sf
                    w = w / (1.0 + sf_hat[3:])
                    f = f / (1.0 + sf_hat[:3])
                    e_vec = state.bias.vector() / (1.0 + sf_hat)
                    bias_lin = gtsam.imuBias.ConstantBias(e_vec[:3], e_vec[3:])
                else:
                    bias_lin = state.bias
                # rotation compensation of the specific force to the sample's mid-interval attitude (thesis step 4)
                f_c = f + 0.5 * np.cross(w * dts[:, None], f)
                params = self._imu_params(state.pose.translation())
                pim = (gtsam.PreintegratedImuMeasurements(params, bias_lin) if self.sf_on
                       else gtsam.PreintegratedCombinedMeasurements(params, bias_lin))
                nav0 = gtsam.NavState(state.pose, state.vel)
                if want_imu:
                    self._imu_rows(k, params, pim, nav0, bias_lin, f_c, w, dts, t_ends, node_every)
                else:
                    for i in range(dts.size):
                        pim.integrateMeasurement(f_c[i], w[i], float(dts[i]))
                omega_last = w[-1]
                k += 1
                res.t_key.append(float(tb))
                pred_nav = pim.predict(nav0, bias_lin)
                # pred.bias: the bias as seen by the (scale-factor corrected) rows, for the measurement models
                pred = _State(pred_nav.pose(), pred_nav.velocity(), bias_lin)
                graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
                values.insert(X(k), pred.pose)
                values.insert(V(k), pred.vel)
                values.insert(B(k), state.bias)
                for key in (X(k), V(k), B(k)):
                    stamps[key] = float(tb)
                if self.sf_on:
                    self._imu_factors_sf(k, pim, w, f_c, dts, state, bias_lin, graph, values, stamps, float(tb))
                else:
                    graph.add(gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), B(k), pim))
                for static_key in (res.lever_key, res.install_key):
                    if static_key is not None:
                        stamps[static_key] = float(tb)     # never marginalize the static calibration variables
                self._t_now = float(tb)
                if last and ep.measurements:
                    self._measurement_factors(k, float(tb), ep.measurements, pred, omega_last, tb - ta, graph, pim)
                if fixed_lag:
                    self._save_departing(solver, window, float(tb) - gg.lag_s)
                window.append(k)
                self._update(solver, graph, values, stamps, fixed_lag, k)
                self._store_output(k, solver)
                state = self._estimate(solver, k)
                if res.lever_key is not None and last and ep.gnss:
                    self._lever_hat = np.asarray(solver.calculateEstimatePoint3(res.lever_key), float)
                if res.install_key is not None and last:
                    T = solver.calculateEstimatePose3(res.install_key)
                    self._install_hat = (T.rotation().matrix().T, np.asarray(T.translation(), float))
                if last and ep.gnss:
                    self._last_gnss_height = (float(tb), self.frame.world.lla(res.filt_p[-1])[2],
                                              float(np.sqrt(res.filt_P_pose[-1][5, 5])))
                res.epoch_time_s.append(time.perf_counter() - tic)
                reason = self.divergence()
                if reason is not None:
                    stop = self.diverged(reason, float(tb), float(tb))
                    break
            else:
                stop = False
            if stop:
                break
            if pbar is not None:
                pbar.update(seg.t_end_s - seg.t_start_s)
        if pbar is not None:
            pbar.close()
        for key_k in window:
            self._save_one(solver, key_k)
        if res.lever_key is not None:
            res.departed.insert(res.lever_key, solver.calculateEstimatePoint3(res.lever_key))
        self.info["stream"] = stream_info
        if res.install_key is not None:
            T = solver.calculateEstimatePose3(res.install_key)
            self.nhc_calib.rpy = R_to_euler(T.rotation().matrix().T)
            self.nhc_calib.c = np.asarray(T.translation(), float)
            self.info["installation_causal"] = self.nhc_calib.info()
        return res

    def _update(self, solver, graph, values, stamps, fixed_lag: bool, k: int) -> None:
        if self._extra_values.size():
            values.insert(self._extra_values)
            stamps.update(self._extra_stamps)
            self._extra_values, self._extra_stamps = gtsam.Values(), {}
        if fixed_lag and self._gm_last is not None:
            # the last correlated-error variable stays in the window until the next fix links to it (GNSS gaps)
            stamps[G(self._gm_last[0])] = float(self.res.t_key[k])
        tic = time.perf_counter()
        cpu = time.process_time()
        try:
            if fixed_lag:
                solver.update(graph, values, stamps)
            else:
                solver.update(graph, values)
        except RuntimeError as e:
            raise self.solver_error(e, f"isam2 update at keyframe {k} (t = {self.res.t_key[k]:.3f} s)") from None
        self.res.latency_s.append(time.perf_counter() - tic)
        self.res.latency_cpu_s.append(time.process_time() - cpu)
        if k % SOLVER_COUNT_KEYFRAMES == 0:
            # slots, including empty ones (the fixed-lag smoother reuses them: _isam2_params reuse_factor_slots)
            fg = _isam2_of(solver).getFactorsUnsafe()
            self.res.solver_factors.append((float(self.res.t_key[k]), int(fg.size()), int(fg.nrFactors())))
        self.res.graph.push_back(graph)

    def _imu_factors_sf(self, k: int, pim, w_radps: np.ndarray, f_mps2: np.ndarray, dts: np.ndarray,
                        state: _State, bias_lin, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values,
                        stamps: dict, t_s: float) -> None:
        """IMU factors of the interval (k-1, k] with scale-factor variables (all C++).

        The rows were divided by (1 + ŝ) (ŝ = the estimate of ``s_{k-1}``) before preintegration. With the error
        model ω̃ = b + (1 + s) ω (per axis, :mod:`fgnav.sim.imu`) the corrected rows are exactly
        ω' = ω + [b + ω (s − ŝ)] / (1 + ŝ): the preintegration sees the *effective bias*
        e = [b + ω (s − ŝ)] / (1 + ŝ), which varies with the rate ω. Over the interval ω is replaced by its mean
        ω̄ (bias-corrected rows), so that the scale-factor correction enters the preintegrated measurement through
        the preintegration's own bias Jacobian:

        - ``ImuFactor(x_{k-1}, v_{k-1}, x_k, v_k, e_k)``: the preintegrated measurement with the effective bias
          ``e_k`` of the interval (first-order bias correction inside GTSAM);
        - a linear factor (``LinearContainerFactor``) ``(1 + ŝ) e_k − b_{k-1} − ω̄ (s_{k-1} − ŝ) = 0``, sigma
          √(q Δt / 3) (the interval mean of the bias random walk relative to its start) — the same for the
          specific force (accelerometer);
        - ``BetweenFactorConstantBias(b_{k-1}, b_k)``: bias random walk q Δt (q = 2σ²/τ, as without scale factors);
        - ``BetweenFactorVector(s_{k-1}, s_k)``: scale-factor random walk of density 2σ_sf²/τ_sf (``imu.sf_tau_s``;
          the Gauss-Markov process approximated like the biases).
        """
        n = self.noise
        dt = float(dts.sum())
        sf_hat = state.sf
        e_hat = bias_lin.vector()
        # mean bias-corrected specific force and rate over the interval [acc, gyro] (6,)
        d_here = np.r_[(f_mps2 * dts[:, None]).sum(0) / dt - e_hat[:3],
                       (w_radps * dts[:, None]).sum(0) / dt - e_hat[3:]]
        # the regressor of the scale factor must not contain this interval's noise (errors in variables: with
        # its own noisy mean the fit explains noise by scale factor, biased towards +1 on axes with little
        # motion); the previous interval's mean is independent of it (lag error: rate change over one interval)
        d = d_here if self._sf_d_prev is None or self.gc.sf_regressor == "interval" else self._sf_d_prev
        self._sf_d_prev = d_here
        # axes whose mean is within graph.sf_regressor_min_snr noise sigmas of zero carry no scale-factor
        # information, only the noise (and the attitude errors it caused, which the aiding pulls back: also a
        # bias towards +1): their regressor is zeroed. Noise sigma of an interval mean: N / √Δt
        kappa = self.gc.sf_regressor_min_snr
        if kappa > 0:
            sig_mean = np.r_[np.full(3, n.acc_wn_mps2_rthz), np.full(3, n.gyro_wn_radps_rthz)] / np.sqrt(dt)
            d = np.where(np.abs(d) > kappa * sig_mean, d, 0.0)
        q_b = np.r_[np.full(3, n.acc_bias_q), np.full(3, n.gyro_bias_q)]
        q_s = np.r_[np.full(3, n.acc_sf_q), np.full(3, n.gyro_sf_q)]
        graph.add(gtsam.ImuFactor(X(k - 1), V(k - 1), X(k), V(k), E(k), pim))
        link = gtsam.JacobianFactor(E(k), np.diag(1.0 + sf_hat), B(k - 1), -np.eye(6), SF(k - 1), -np.diag(d),
                                    -d * sf_hat, gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(q_b * dt / 3.0)))
        lin = gtsam.Values()
        lin.insert(E(k), gtsam.imuBias.ConstantBias())
        lin.insert(B(k - 1), gtsam.imuBias.ConstantBias())
        lin.insert(SF(k - 1), np.zeros(6))
        graph.add(gtsam.LinearContainerFactor(link, lin))
        graph.add(gtsam.BetweenFactorConstantBias(B(k - 1), B(k), gtsam.imuBias.ConstantBias(),
                                                  gtsam.noiseModel.Diagonal.Sigmas(np.sqrt(q_b * dt))))
        graph.add(gtsam.BetweenFactorVector(SF(k - 1), SF(k), np.zeros(6), gtsam.noiseModel.Diagonal.Sigmas(
            np.maximum(np.sqrt(q_s * dt), SF_SIGMA_MIN))))
        values.insert(E(k), bias_lin)
        values.insert(SF(k), np.asarray(sf_hat, float))
        stamps[E(k)] = t_s
        stamps[SF(k)] = t_s

    def _estimate(self, solver, k: int) -> _State:
        sf = solver.calculateEstimateVector(SF(k)) if self.sf_on else None
        return _State(solver.calculateEstimatePose3(X(k)), solver.calculateEstimateVector(V(k)),
                      solver.calculateEstimateConstantBias(B(k)), sf)

    def _store_output(self, k: int, solver) -> None:
        res = self.res
        st = self._estimate(solver, k)
        res.filt_pose.append(st.pose)
        res.filt_R.append(st.pose.rotation().matrix())
        res.filt_p.append(st.pose.translation())
        res.filt_v.append(st.vel)
        res.filt_bias.append(st.bias.vector())
        res.filt_P_pose.append(solver.marginalCovariance(X(k)))
        res.filt_P_vel.append(solver.marginalCovariance(V(k)))
        if st.sf is not None:
            res.filt_sf.append(np.asarray(st.sf, float))
        if res.imu_out is not None:
            self._imu_keyframe(k, solver, st)

    # --- IMU-rate output (module docstring, *IMU-rate output*) ----------------------------------------------
    def _imu_keyframe(self, k: int, solver, st: _State) -> None:
        """Joint marginal of keyframe ``k`` (the start of the next interval's propagation) and its sigma node."""
        io = self.res.imu_out
        src = _isam2_of(solver)
        # the next interval's rows are divided by (1 + ŝ): its (effective) bias is b / (1 + ŝ)
        P = joint_tangent_cov(src, k, st.pose.rotation().matrix(),
                              bias_scale=None if st.sf is None else 1.0 / (1.0 + np.asarray(st.sf, float)))
        io.P_start = P
        io.node_t.append(self.res.t_key[k])
        io.node_R.append(st.pose.rotation().matrix())
        io.node_p.append(np.asarray(st.pose.translation(), float))
        io.node_P9.append(P[:9, :9])

    def _imu_rows(self, k: int, params, pim, nav0, bias_lin, f_c, w, dts, t_ends, node_every: int) -> None:
        """Integrate the interval (k, k+1] into ``pim`` (from keyframe ``k``'s estimate ``nav0``) and record its
        output rows and sigma nodes: keyframe k's joint marginal propagated (:func:`integrate_interval`)."""
        io = self.res.imu_out
        rows, nodes = integrate_interval(pim, nav0, bias_lin, f_c, w, dts, t_ends, node_every)
        io.at_key.append(io.n + len(rows[0]) - 1)
        io.extend(*rows)
        Phi, Q = nodes[4], nodes[5]
        P9 = Phi @ io.P_start @ np.transpose(Phi, (0, 2, 1)) + Q[:, :9, :9]
        io.node_t.extend(nodes[0])
        io.node_R.extend(nodes[1])
        io.node_p.extend(nodes[2])
        io.node_P9.extend(P9)
        if self.gc.smoothed_output or self.cfg.backend == "batch":
            io.intervals.append((k, params, f_c, w, dts, t_ends))

    def _save_one(self, solver, k: int) -> None:
        d = self.res.departed
        if d.exists(X(k)):
            return
        st = self._estimate(solver, k)
        d.insert(X(k), st.pose)
        d.insert(V(k), st.vel)
        d.insert(B(k), st.bias)
        if k in self._gm_keys:
            d.insert(G(k), solver.calculateEstimatePoint3(G(k)))
        if st.sf is not None:
            d.insert(SF(k), st.sf)
            if k not in self._chain_starts:
                d.insert(E(k), solver.calculateEstimateConstantBias(E(k)))

    def _save_departing(self, solver, window: list, cutoff_s: float) -> None:
        t_key = self.res.t_key
        while window and t_key[window[0]] < cutoff_s + 1e-6:
            self._save_one(solver, window.pop(0))


# ---------------------------------------------------------------------------------------------------------------
# smoothing over the whole graph


def _weak_prior(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, key: int) -> None:
    sym = chr(gtsam.Symbol(key).chr())
    if sym == "x":
        graph.add(gtsam.PriorFactorPose3(key, values.atPose3(key), gtsam.noiseModel.Isotropic.Sigma(6, 1e3)))
    elif sym == "v":
        graph.add(gtsam.PriorFactorVector(key, values.atVector(key), gtsam.noiseModel.Isotropic.Sigma(3, 1e3)))
    elif sym in "be":
        graph.add(gtsam.PriorFactorConstantBias(key, values.atConstantBias(key), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    elif sym == "s":
        graph.add(gtsam.PriorFactorVector(key, values.atVector(key), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    elif sym == "l":
        graph.add(gtsam.PriorFactorPoint3(key, values.atPoint3(key), gtsam.noiseModel.Isotropic.Sigma(3, 1e2)))


def _with_recovery(nav: GraphNavigator, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, solve, during: str,
                   info: dict):
    """Run ``solve(graph)``; on an indeterminate system add one weak prior at the named variable and retry once."""
    try:
        return solve(graph)
    except RuntimeError as e:
        key = nav.key_in_error(e)
        if key is None or not values.exists(key):
            raise nav.solver_error(e, during) from None
        info.setdefault("recovered", []).append(f"{during}: weak prior added at {nav.describe_key(key)}")
        log.warning("%s: indeterminate near %s; added a weak prior and retried", during, nav.describe_key(key))
        g2 = gtsam.NonlinearFactorGraph(graph)
        _weak_prior(g2, values, key)
        try:
            return solve(g2)
        except RuntimeError as e2:
            raise nav.solver_error(e2, during) from None


def _solve_isam2(nav: GraphNavigator, graph, init, info: dict):
    """A fresh iSAM2 with tight relinearization over ``graph``, iterated to convergence."""
    gg = nav.gc

    def solve(g):
        tight = gtsam.ISAM2(nav._isam2_params(tight=True))
        tight.update(g, init)
        err_prev = np.inf
        for it in range(gg.max_iterations):
            est = tight.calculateEstimate()
            err = g.error(est)
            if abs(err_prev - err) <= gg.relative_error_tol * max(err, 1.0):
                break
            err_prev = err
            tight.update(gtsam.NonlinearFactorGraph(), gtsam.Values(), force_relinearize=True)
        info["smoother_iterations"] = it + 1
        info["smoother_final_error"] = float(err)
        return tight

    tight = _with_recovery(nav, graph, init, solve, "final iSAM2 smoothing", info)
    return tight.calculateEstimate(), tight


def _solve_lm(nav: GraphNavigator, graph, init, info: dict):
    """Levenberg–Marquardt over ``graph`` from ``init``, with ``Marginals``."""
    gg = nav.gc

    def solve(g):
        p = gtsam.LevenbergMarquardtParams()
        p.setMaxIterations(gg.max_iterations)
        p.setRelativeErrorTol(gg.relative_error_tol)
        p.setAbsoluteErrorTol(0.0)
        if gg.factorization == "qr":
            p.setLinearSolverType("MULTIFRONTAL_QR")
        opt = gtsam.LevenbergMarquardtOptimizer(g, init, p)
        out = opt.optimize()
        info["batch_iterations"] = int(opt.iterations())
        info["batch_final_error"] = float(g.error(out))
        try:
            return out, gtsam.Marginals(g, out)
        except RuntimeError as e:
            # Cholesky marginals fail on badly scaled graphs (bias random walks of good IMUs, scale factors):
            # the caller computes them by QR elimination at the optimum instead
            info["batch_marginals_error"] = str(nav.solver_error(e, "Cholesky marginals"))
            return out, None

    return _with_recovery(nav, graph, init, solve, "batch Levenberg-Marquardt", info)


def _cov_or_weak(P: np.ndarray, weak_sigma: float) -> np.ndarray:
    """``P`` if it is a finite positive-definite covariance, else an isotropic one of ``weak_sigma``."""
    P = np.asarray(P, float)
    if np.all(np.isfinite(P)):
        try:
            np.linalg.cholesky(P)
            return P
        except np.linalg.LinAlgError:
            pass
    return np.eye(P.shape[0]) * weak_sigma**2


def _cut_diverged(nav: GraphNavigator, graph: gtsam.NonlinearFactorGraph, vals: gtsam.Values):
    """The whole graph without the diverged keyframes' factors (module docstring, *Divergence*).

    Keyframes inside a divergence's invalid interval (from the last gated fix to the detection) were built from the
    corrupted data; in a whole-graph solve their IMU factors and the fixes accepted by gate resets would pull the
    good states before the fault off. Their factors are dropped and each gets priors at its causal estimate with
    its filtered marginals (bias, scale factor: weak), so the smoothed rows there equal the filtered ones (marked
    invalid) and the chain before them ends at the last good keyframe.
    """
    res = nav.res
    t_key = np.asarray(res.t_key)
    bad = np.zeros(t_key.size, bool)
    for d in nav.divergences:
        bad |= (t_key > d["invalid_from_s"] + T_EPS_S) & (t_key <= d["t_detected_s"] + T_EPS_S)
    bad[sorted(nav._chain_starts)] = False
    if not bad.any():
        return graph
    ks = np.flatnonzero(bad)
    drop = {sym(int(k)) for k in ks for sym in (X, V, B, E, SF)}
    g = gtsam.NonlinearFactorGraph()
    for i in range(graph.size()):
        f = graph.at(i)
        if f is None or any(key in drop for key in f.keys()):
            continue
        g.add(f)
    for k in ks:
        k = int(k)
        g.add(gtsam.PriorFactorPose3(X(k), vals.atPose3(X(k)), gtsam.noiseModel.Gaussian.Covariance(
            _cov_or_weak(res.filt_P_pose[k], 1e3))))
        g.add(gtsam.PriorFactorVector(V(k), vals.atVector(V(k)), gtsam.noiseModel.Gaussian.Covariance(
            _cov_or_weak(res.filt_P_vel[k], 1e3))))
        for key in (B(k), E(k)):
            if vals.exists(key):
                g.add(gtsam.PriorFactorConstantBias(key, vals.atConstantBias(key),
                                                    gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
        if vals.exists(SF(k)):
            g.add(gtsam.PriorFactorVector(SF(k), vals.atVector(SF(k)), gtsam.noiseModel.Isotropic.Sigma(6, 1.0)))
    return g


def _smooth(nav: GraphNavigator, res: _Causal, info: dict, method: str):
    """Solve the whole graph (``isam2``: converged iSAM2, ``lm``: Levenberg–Marquardt); with installation
    estimation, alternate solve → refit mounting/NHC point → rebuild NHC factors (``graph.installation_iterations``).

    Returns (values, pose covariances, velocity covariances, the marginals' source: an object with
    ``marginalCovariance`` / ``jointMarginalCovariance``).
    """
    gg = nav.gc
    n = len(res.t_key)
    tic = time.perf_counter()
    init = res.departed if gg.smoother == "fixed_lag" else res.solver.calculateEstimate()
    if res.install_key is not None and init.exists(res.install_key):
        init = gtsam.Values(init)
        init.erase(res.install_key)           # the whole-graph solves carry the installation in the NHC factors
    calibrating = (nav.nhc_calib.active and bool(res.nhc_meta)) or bool(res.vel_meta)
    rounds = 1 + (gg.installation_iterations if calibrating else 0)
    # all-C++ factors with the causal installation / lever-arm estimates (no Python callback over the whole graph)
    graph = _cut_diverged(nav, nav.graph_for_smoothing(init) if calibrating else res.graph, init)
    for r in range(rounds):
        if r > 0:
            nav.refit_installation(est)
            graph = _cut_diverged(nav, nav.graph_for_smoothing(est), est)
            init = est
        if method == "isam2":
            est, solver = _solve_isam2(nav, graph, init, info)
        else:
            est, solver = _solve_lm(nav, graph, init, info)
    try:
        if solver is None:
            raise RuntimeError(info.get("batch_marginals_error", "no marginals"))
        Pp = [solver.marginalCovariance(X(k)) for k in range(n)]
        Pv = [solver.marginalCovariance(V(k)) for k in range(n)]
        marg = solver
        info["marginals" if method == "isam2" else "batch_marginals"] = (
            "iSAM2 Bayes tree" if method == "isam2" else "gtsam.Marginals (Cholesky)")
    except RuntimeError as e:
        # Cholesky marginals fail on the badly scaled bias random walks of good IMUs: QR elimination at the optimum
        try:
            qr = gtsam.ISAM2(nav._isam2_params(tight=True, factorization="qr"))
            qr.update(graph, est)
            Pp = [qr.marginalCovariance(X(k)) for k in range(n)]
            Pv = [qr.marginalCovariance(V(k)) for k in range(n)]
            marg = qr
        except RuntimeError as e2:
            raise nav.solver_error(e2, "marginal covariances") from None
        info["marginals" if method == "isam2" else "batch_marginals"] = (
            f"QR elimination at the optimum ({nav.solver_error(e, 'Cholesky marginals')})")
    info["smoothing_wall_time_s" if method == "isam2" else "batch_wall_time_s"] = time.perf_counter() - tic
    if nav.nhc_calib.active:
        info["installation_smoothed" if method == "isam2" else "installation_batch"] = nav.nhc_calib.info()
    return est, Pp, Pv, marg


# ---------------------------------------------------------------------------------------------------------------
# output


def _euler_sigma(R_ned_b: np.ndarray, P_att_ned: np.ndarray) -> np.ndarray:
    """Standard deviations of roll, pitch, heading [rad] from the NED small-angle covariance, (n, 3).

    δn = Rz(ψ)Ry(θ) e1 δφ + Rz(ψ) e2 δθ + e3 δψ (left perturbation of the z-y-x Euler angles).
    """
    e = R_to_euler(R_ned_b)
    th, ps = e[:, 1], e[:, 2]
    M = np.zeros((e.shape[0], 3, 3))
    M[:, 0, 0] = np.cos(th) * np.cos(ps)
    M[:, 1, 0] = np.cos(th) * np.sin(ps)
    M[:, 2, 0] = -np.sin(th)
    M[:, 0, 1] = -np.sin(ps)
    M[:, 1, 1] = np.cos(ps)
    M[:, 2, 2] = 1.0
    Mi = np.linalg.inv(M)
    P = Mi @ P_att_ned @ np.transpose(Mi, (0, 2, 1))
    return np.sqrt(np.maximum(np.diagonal(P, axis1=1, axis2=2), 0.0))


def trajectory_frame(frame: LocalFrame, t_s, R_t_b, p_t, v_t, P_pose=None, P_vel=None, bias=None,
                     sf=None) -> pd.DataFrame:
    """Solution DataFrame (:data:`fgnav.schema.SOLUTION_COLUMNS`) from graph states in ``t``.

    R_t_b (n, 3, 3); p_t, v_t (n, 3); P_pose (n, 6, 6) Pose3 covariances [rot_b, trans_b]; P_vel (n, 3, 3) in ``t``;
    bias (n, 6) [accel, gyro]; sf (n, 6) scale factors [accel, gyro] [-] (columns ``acc_sf_x_ppm`` ...).
    """
    R_t_b, p_t, v_t = np.asarray(R_t_b), np.asarray(p_t), np.asarray(v_t)
    pos_e = frame.world.pos_to_ecef(p_t)
    lat, lon, h = ecef_to_lla(pos_e)
    R_t_n = frame.R_t_ned(lat, lon)
    R_n_t = np.transpose(R_t_n, (0, 2, 1))
    R_n_b = R_n_t @ R_t_b
    v_n = np.einsum("nij,nj->ni", R_n_t, v_t)
    e = R_to_euler(R_n_b)
    out = {S.T: np.asarray(t_s, float), S.LAT: lat / DEG, S.LON: lon / DEG, S.H: h,
           S.VEL[0]: v_n[:, 0], S.VEL[1]: v_n[:, 1], S.VEL[2]: -v_n[:, 2],
           S.ATT[0]: e[:, 0] / DEG, S.ATT[1]: e[:, 1] / DEG, S.ATT[2]: np.mod(e[:, 2] / DEG, 360.0)}
    if P_pose is not None:
        P_pose = np.asarray(P_pose)
        P_rot_b, P_tr_b = P_pose[:, :3, :3], P_pose[:, 3:, 3:]
        Rt = np.transpose(R_n_b, (0, 2, 1))
        P_pos_n = R_n_b @ P_tr_b @ Rt
        P_att_n = R_n_b @ P_rot_b @ Rt
        sp = np.sqrt(np.diagonal(P_pos_n, axis1=1, axis2=2))
        sa = _euler_sigma(R_n_b, P_att_n)
        out.update({S.POS_SIGMA[0]: sp[:, 0], S.POS_SIGMA[1]: sp[:, 1], S.POS_SIGMA[2]: sp[:, 2],
                    S.ATT_SIGMA[0]: sa[:, 0] / DEG, S.ATT_SIGMA[1]: sa[:, 1] / DEG, S.ATT_SIGMA[2]: sa[:, 2] / DEG})
    if P_vel is not None:
        P_v_n = R_n_t @ np.asarray(P_vel) @ R_t_n
        sv = np.sqrt(np.diagonal(P_v_n, axis1=1, axis2=2))
        out.update({S.VEL_SIGMA[0]: sv[:, 0], S.VEL_SIGMA[1]: sv[:, 1], S.VEL_SIGMA[2]: sv[:, 2]})
    if bias is not None:
        bias = np.asarray(bias)
        for i, ax in enumerate("xyz"):
            out[f"acc_bias_{ax}_mps2"] = bias[:, i]
            out[f"gyro_bias_{ax}_radps"] = bias[:, 3 + i]
    if sf is not None and len(sf):
        sf = np.asarray(sf)
        for i, ax in enumerate("xyz"):
            out[f"acc_sf_{ax}_ppm"] = sf[:, i] * 1e6
            out[f"gyro_sf_{ax}_ppm"] = sf[:, 3 + i] * 1e6
    return pd.DataFrame(out)


def _values_to_frame(nav: GraphNavigator, vals: gtsam.Values, Pp, Pv) -> pd.DataFrame:
    n = len(nav.res.t_key)
    R = np.empty((n, 3, 3))
    p = np.empty((n, 3))
    v = np.empty((n, 3))
    b = np.empty((n, 6))
    sf = np.empty((n, 6)) if nav.sf_on else None
    for k in range(n):
        pose = vals.atPose3(X(k))
        R[k] = pose.rotation().matrix()
        p[k] = pose.translation()
        v[k] = vals.atVector(V(k))
        b[k] = vals.atConstantBias(B(k)).vector()
        if sf is not None:
            sf[k] = vals.atVector(SF(k))
    return trajectory_frame(nav.frame, nav.res.t_key, R, p, v, Pp, Pv, b, sf)


def _latency_info(res: _Causal, t_key: np.ndarray, block_s: float = 600.0) -> dict:
    lat = np.asarray(res.latency_s[1:]) * 1e3
    ep = np.asarray(res.epoch_time_s) * 1e3
    if lat.size == 0:
        return {}
    cpu = np.asarray(res.latency_cpu_s[1:]) * 1e3
    tk = t_key[1:1 + lat.size]
    blocks = []
    b = np.floor((tk - tk[0]) / block_s).astype(int)
    sf = np.asarray(res.solver_factors, float).reshape(-1, 3)
    b_sf = np.floor((sf[:, 0] - tk[0]) / block_s).astype(int)
    for i in np.unique(b):
        x = lat[b == i]
        c = cpu[b == i]
        last = sf[b_sf == i][-1] if np.any(b_sf == i) else None
        blocks.append({"block": int(i), "n": int(x.size), "p50_ms": float(np.percentile(x, 50)),
                       "p95_ms": float(np.percentile(x, 95)), "max_ms": float(x.max()),
                       "cpu_p50_ms": float(np.percentile(c, 50)), "cpu_p95_ms": float(np.percentile(c, 95)),
                       "cpu_max_ms": float(c.max()),
                       # the solver's factor slots and live factors at the block's last sample
                       "solver_factor_slots": None if last is None else int(last[1]),
                       "solver_factors_live": None if last is None else int(last[2])})
    return {"latency_solver_ms": {"p50": float(np.percentile(lat, 50)), "p95": float(np.percentile(lat, 95)),
                                  "max": float(lat.max())},
            "latency_solver_cpu_ms": {"p50": float(np.percentile(cpu, 50)), "p95": float(np.percentile(cpu, 95)),
                                      "max": float(cpu.max())},
            "latency_epoch_ms": {"p50": float(np.percentile(ep, 50)), "p95": float(np.percentile(ep, 95)),
                                 "max": float(ep.max())} if ep.size else {},
            "latency_blocks": blocks}


def joint_tangent_cov(src, k: int, R_t_b: np.ndarray, bias_key: int | None = None,
                      bias_scale: np.ndarray | None = None) -> np.ndarray:
    """(15, 15) joint marginal covariance of (x_k, v_k, bias) in the preintegration's coordinates.

    ``src``: anything with ``jointMarginalCovariance`` (ISAM2, ``gtsam.Marginals``). Order: NavState tangent
    [rot_b, pos_b, vel_b] (body-frame perturbations of keyframe k; the velocity variable lives in ``t``, its
    covariance is rotated into the body with ``R_t_b`` (3, 3)), then the bias [acc, gyro] of ``bias_key``
    (default b_k), scaled per component by ``bias_scale`` (6,) where the rows were divided by (1 + ŝ).
    """
    bias_key = B(k) if bias_key is None else bias_key
    P = np.asarray(src.jointMarginalCovariance(gtsam.KeyVector([X(k), V(k), bias_key])).fullMatrix(), float)
    return _to_tangent(P, R_t_b, bias_scale)


def _to_tangent(P: np.ndarray, R_t_b: np.ndarray, bias_scale: np.ndarray | None = None) -> np.ndarray:
    """(15, 15) covariance of (x, v in ``t``, bias) -> (NavState tangent [rot_b, pos_b, vel_b], scaled bias)."""
    T = np.eye(15)
    T[6:9, 6:9] = np.asarray(R_t_b, float).T
    if bias_scale is not None:
        T[9:, 9:] = np.diag(bias_scale)
    return T @ P @ T.T


def integrate_interval(pim, nav0, bias, f_c: np.ndarray, w: np.ndarray, dts: np.ndarray, t_ends: np.ndarray,
                       node_every: int):
    """Integrate one keyframe interval's sub-steps into ``pim`` and predict the state at every sub-step.

    Parameters
    ----------
    pim : the interval's (fresh) ``PreintegratedCombinedMeasurements`` / ``PreintegratedImuMeasurements``
    nav0 : ``gtsam.NavState`` at the interval's start keyframe; bias : ``imuBias.ConstantBias`` of the interval
    f_c, w : (m, 3) specific force (rotation-compensated) [m/s²] and angular rate [rad/s], body; dts (m,) [s];
    t_ends (m,) sub-step end times [s] (the last one is the next keyframe's time)
    node_every : a sigma node every this many sub-steps (and at the last one)

    Returns
    -------
    rows : (t, R_t_b, p_t, v_t) lists, one per sub-step (the last one at the next keyframe's time)
    nodes : (t, R_t_b, p_t, v_t, Phi (n, 9, 15), Q (n, 15, 15)) at the node sub-steps: the prediction's Jacobian
        [∂nav/∂nav0, ∂nav/∂bias] (NavState tangent [rot_b, pos_b, vel_b]) and ``preintMeasCov`` (GTSAM's
        covariance of the IMU factor's error, bias block zero without the combined bias random walk), so that
        the state at a node has the covariance Phi P0 Phiᵀ + Q[:9, :9] for a joint covariance P0 (15, 15) of
        (nav0, bias) in these coordinates (:func:`joint_tangent_cov`).
    """
    m = dts.size
    R_r, p_r, v_r = [], [], []
    nodes: tuple = ([], [], [], [], [], [])
    H1 = np.zeros((9, 9), order="F")
    H2 = np.zeros((9, 6), order="F")
    integrate, predict = pim.integrateMeasurement, pim.predict
    for i in range(m):
        integrate(f_c[i], w[i], float(dts[i]))
        is_node = i == m - 1 or (i + 1) % node_every == 0
        nav = predict(nav0, bias, H1, H2) if is_node else predict(nav0, bias)
        Mx = nav.matrix()                      # [[R, p, v], [0, 1, 0], [0, 0, 1]]: one call instead of three
        R, p, v = Mx[:3, :3], Mx[:3, 3], Mx[:3, 4]
        R_r.append(R)
        p_r.append(p)
        v_r.append(v)
        if is_node:
            C = pim.preintMeasCov()
            Q = np.zeros((15, 15))
            Q[:C.shape[0], :C.shape[0]] = C
            for lst, x in zip(nodes, (float(t_ends[i]), R, p, v, np.hstack([H1, H2]), Q)):
                lst.append(x)
    rows = (np.asarray(t_ends, float).tolist(), R_r, p_r, v_r)
    return rows, nodes[:4] + (np.asarray(nodes[4]).reshape(-1, 9, 15), np.asarray(nodes[5]).reshape(-1, 15, 15))


#: sigma columns in the order of :func:`_node_sigmas`
SIGMA_COLUMNS = S.POS_SIGMA + S.VEL_SIGMA + S.ATT_SIGMA


def _node_sigmas(frame: LocalFrame, R_t_b, p_t, P9) -> np.ndarray:
    """(n, 9) sigmas (:data:`SIGMA_COLUMNS`: NED position [m], NED velocity [m/s], roll/pitch/heading [deg]) of
    states with NavState-tangent covariances P9 (n, 9, 9), converted exactly as the keyframe rows
    (:func:`trajectory_frame`)."""
    R_t_b, P9 = np.asarray(R_t_b, float).reshape(-1, 3, 3), np.asarray(P9, float).reshape(-1, 9, 9)
    n = R_t_b.shape[0]
    P_vel_t = R_t_b @ P9[:, 6:, 6:] @ np.transpose(R_t_b, (0, 2, 1))
    df = trajectory_frame(frame, np.zeros(n), R_t_b, np.asarray(p_t, float).reshape(-1, 3), np.zeros((n, 3)),
                          P9[:, :6, :6], P_vel_t)
    return df[SIGMA_COLUMNS].to_numpy()


def _interp_sigmas(t_rows: np.ndarray, t_nodes: np.ndarray, sig_nodes: np.ndarray) -> np.ndarray:
    """Sigmas (n_rows, 9) linearly interpolated between the surrounding nodes.

    Nodes are in time order; at a keyframe the interval's last node (before the keyframe's update) precedes the
    keyframe's own node, so that a row strictly between two keyframes uses nodes of its own interval only.
    """
    t_nodes = np.asarray(t_nodes, float)
    j = np.clip(np.searchsorted(t_nodes, t_rows, side="right") - 1, 0, t_nodes.size - 2)
    dt = t_nodes[j + 1] - t_nodes[j]
    a = np.where(dt > 0, (t_rows - t_nodes[j]) / np.where(dt > 0, dt, 1.0), 0.0)
    a = np.clip(a, 0.0, 1.0)[:, None]
    return (1.0 - a) * sig_nodes[j] + a * sig_nodes[j + 1]


#: IMU rows converted at a time by :func:`_rows_frame` (bounds the temporaries, as the EKF's ``TRAJ_CHUNK``)
ROWS_CHUNK = 50_000


def _rows_frame(frame: LocalFrame, t_s, R_t_b, p_t, v_t) -> pd.DataFrame:
    """:func:`trajectory_frame` without covariances, in chunks of :data:`ROWS_CHUNK` rows."""
    parts = [trajectory_frame(frame, t_s[i:i + ROWS_CHUNK], R_t_b[i:i + ROWS_CHUNK], p_t[i:i + ROWS_CHUNK],
                              v_t[i:i + ROWS_CHUNK]) for i in range(0, len(t_s), ROWS_CHUNK)]
    return parts[0] if len(parts) == 1 else pd.concat(parts, ignore_index=True)


def _merge_rows(kf: pd.DataFrame, rows: pd.DataFrame) -> pd.DataFrame:
    """Keyframe rows and the IMU rows between them in time order, column ``keyframe`` (True on keyframe rows);
    the keyframe-only columns (bias, scale factors) carried forward from the keyframe the rows were integrated
    from."""
    extra = [c for c in kf.columns if c not in S.SOLUTION_COLUMNS]
    kf = kf.assign(keyframe=True)
    rows = rows.assign(keyframe=False)
    out = pd.concat([kf, rows], ignore_index=True).sort_values(S.T, kind="mergesort").reset_index(drop=True)
    if extra:
        out[extra] = out[extra].ffill()
    return out


def filtered_rows(nav: GraphNavigator, res: _Causal, keys: slice = slice(None), imu_rows: slice = slice(None)
                  ) -> pd.DataFrame:
    """Filtered rows: the keyframes ``keys`` with their marginals and, with ``graph.output = "imu"``, the IMU rows
    ``imu_rows`` of ``res.imu_out`` between them with the propagated sigmas (module docstring, *IMU-rate output*).

    The whole run by default; :mod:`fgnav.replay` asks for the rows completed since its last call, so that an online
    replay emits exactly the rows of :func:`run_isam2`.
    """
    k0, k1, _ = keys.indices(len(res.t_key))
    kf = trajectory_frame(nav.frame, np.asarray(res.t_key[k0:k1], float), res.filt_R[k0:k1], res.filt_p[k0:k1],
                          res.filt_v[k0:k1], res.filt_P_pose[k0:k1], res.filt_P_vel[k0:k1], res.filt_bias[k0:k1],
                          res.filt_sf[k0:k1] if nav.sf_on else None)
    io = res.imu_out
    if io is None or io.n == 0:
        return kf
    i0, i1, _ = imu_rows.indices(io.n)
    keep = np.ones(max(i1 - i0, 0), bool)
    at_key = np.asarray(io.at_key, int)
    keep[at_key[(at_key >= i0) & (at_key < i1)] - i0] = False   # predictions at keyframe times: keyframe rows instead
    if not keep.any():
        return kf
    idx = i0 + np.flatnonzero(keep)
    t = io.t[idx]
    rows = _rows_frame(nav.frame, t, io.R[idx], io.p[idx], io.v[idx])
    # the nodes that bracket these rows (the interpolation of a row uses the nodes of its own interval only)
    j0 = max(bisect.bisect_right(io.node_t, t[0]) - 1, 0)
    j1 = min(bisect.bisect_right(io.node_t, t[-1]) + 1, len(io.node_t))
    sig = _node_sigmas(nav.frame, io.node_R[j0:j1], io.node_p[j0:j1], io.node_P9[j0:j1])
    rows[SIGMA_COLUMNS] = _interp_sigmas(t, np.asarray(io.node_t[j0:j1], float), sig)
    return _merge_rows(kf, rows)


def _smoothed_frame(nav: GraphNavigator, est: gtsam.Values, Pp, Pv, marg) -> pd.DataFrame:
    """Smoothed rows: the keyframes with their marginals and, with ``graph.output = "imu"``, the IMU rows between
    them (:func:`_imu_rate_smoothed`)."""
    kf = _values_to_frame(nav, est, Pp, Pv)
    rows = _imu_rate_smoothed(nav, est, marg)
    return kf if rows is None else _merge_rows(kf, rows)


def _so3_right_jacobian(theta: np.ndarray) -> np.ndarray:
    """J_r(θ) (3, 3): Exp(θ + δ) = Exp(θ) Exp(J_r(θ) δ) to first order."""
    a = float(np.linalg.norm(theta))
    K = skew(theta)
    if a < 1e-8:
        return np.eye(3) - 0.5 * K
    return np.eye(3) - (1.0 - np.cos(a)) / a**2 * K + (a - np.sin(a)) / a**3 * K @ K


def preint_cov_to_tangent(Q: np.ndarray, R_k: np.ndarray, R_t: np.ndarray) -> np.ndarray:
    """``preintMeasCov`` Q (n, 15, 15) mapped into the NavState tangent at the predicted states (n, 9, 9).

    GTSAM's tangent preintegration ζ = [θ, Δp, Δv] lives in the frame of keyframe k (θ in log coordinates); the
    prediction is R_t = R_k Exp(θ), p_t = p_k + R_k Δp, v_t likewise (corrections for gravity and the Earth rate do
    not depend on ζ), so the tangent error at t is M δζ with M = diag(J_r(θ), ΔRᵀ, ΔRᵀ), ΔR = R_kᵀ R_t, θ = Log ΔR.
    ``R_k`` (3, 3), ``R_t`` (n, 3, 3): attitudes R_t_b of the keyframe and of the predicted states.
    """
    R_t = np.asarray(R_t, float).reshape(-1, 3, 3)
    dR = np.asarray(R_k, float).T @ R_t
    M = np.zeros((R_t.shape[0], 9, 9))
    for i in range(R_t.shape[0]):
        M[i, :3, :3] = _so3_right_jacobian(log_so3(dR[i]))
        M[i, 3:6, 3:6] = M[i, 6:9, 6:9] = dR[i].T
    return M @ np.asarray(Q, float)[:, :9, :9] @ np.transpose(M, (0, 2, 1))


def bridge_cov(Phi: np.ndarray, Q: np.ndarray, P_kj: np.ndarray, return_gain: bool = False):
    """Smoothed covariances (n - 1, 9, 9) at the nodes inside a measurement-free keyframe interval k → j.

    Linearised model (NavState tangent, bias b constant over the interval): nav(t) = A_t nav_k + G_t b + u_t,
    nav_j = A_j nav_k + G_j b + u_j with u_j = A_{j,t} u_t + r_t, A_{j,t} = A_j A_t⁻¹, Cov u_t = Q_t, r_t ⟂ u_t.
    No measurement acts between the keyframes, so given (nav_k, b, nav_j) the state at t is independent of all
    data: the fixed-interval (Brownian-bridge) conditional E = A_t nav_k + G_t b + K (nav_j − A_j nav_k − G_j b),
    K = Q_t A_{j,t}ᵀ Q_j⁻¹, covariance Q_t − K A_{j,t} Q_t; averaged over the smoothed joint marginal P_kj of
    (nav_k, b, nav_j): P(t) = L P_kj Lᵀ + Q_t − K A_{j,t} Q_t with L = [A_t − K A_j, G_t − K G_j, K]. It equals
    P_k at t_k and P_j at t_j.

    Coordinates: Φ = ∂nav_t/∂(nav_k, b) from ``predict`` is in the NavState tangent at t, so Q_t must be too:
    ``preintMeasCov`` is in the preintegration frame of keyframe k (:func:`preint_cov_to_tangent` maps it). Only
    then is u_j = A_{j,t} u_t + r_t consistent, i.e. Q_j − A_{j,t} Q_t A_{j,t}ᵀ ⪰ 0 (the noise added between t
    and t_j); with Q_t in the frame of keyframe k it is indefinite on a turn (tests/test_graph_bridge.py).

    Phi (n, 9, 15): :func:`integrate_interval`'s nodes (the last at t_j); Q (n, 9, 9) or (n, 15, 15) (upper-left
    9 x 9 used): the nodes' preintegration covariance in the NavState tangent at each node; P_kj (24, 24) in the
    order [nav_k, b, nav_j]. With ``return_gain`` also K (n - 1, 9, 9): the conditional mean's correction at the
    inner nodes is K times the end mismatch nav_j ⊖ (A_j nav_k + G_j b) (NavState tangents at t and at t_j).
    """
    A, G, Qn = Phi[:-1, :, :9], Phi[:-1, :, 9:], Q[:-1, :9, :9]
    A_j, G_j, Q_j = Phi[-1, :, :9], Phi[-1, :, 9:], Q[-1, :9, :9]
    A_jt = A_j @ np.linalg.inv(A)
    K = np.transpose(np.linalg.solve(Q_j, A_jt @ Qn), (0, 2, 1))          # Q_t A_jtᵀ Q_j⁻¹ (Q symmetric)
    L = np.concatenate([A - K @ A_j, G - K @ G_j, K], axis=2)
    P = L @ P_kj @ np.transpose(L, (0, 2, 1)) + Qn - K @ A_jt @ Qn
    P = 0.5 * (P + np.transpose(P, (0, 2, 1)))
    return (P, K) if return_gain else P


def _imu_rate_smoothed(nav: GraphNavigator, est: gtsam.Values, marg) -> pd.DataFrame | None:
    """IMU rows between smoothed keyframes k and j = k + 1, with sigmas (module docstring, *IMU-rate output*).

    State: the IMU integrated from the smoothed x_k, v_k with the interval's smoothed bias (b_k; with scale
    factors e_j), corrected by the fixed-interval conditional mean: at a sigma node K δ_j, with δ_j the prediction's
    mismatch with the smoothed x_j, v_j (NavState tangent at the prediction's end) and K the bridge gain of
    :func:`bridge_cov` (the mean whose covariance is reported), expressed in the world frame (rotation, position,
    velocity) and interpolated linearly in time between the nodes (zero at t_k, δ_j at t_j), so that the rows end
    on the smoothed keyframe.
    Covariance at a sigma node: the fixed-interval combination of the two smoothed keyframes (:func:`bridge_cov`,
    from one joint marginal of (x_k, v_k, bias, x_j, v_j) per interval); at the keyframes exactly their smoothed
    marginals.
    """
    res = nav.res
    io = res.imu_out
    if io is None or not io.intervals:
        return None
    t_key = res.t_key
    node_every = io.node_every
    t_r, R_r, p_r, v_r = [], [], [], []
    # sigma nodes of every interval (time, state, covariance), converted to sigmas together at the end
    n_t, n_R, n_p, n_P = [], [], [], []
    for k, params, f_c, w, dts, t_ends in io.intervals:
        j = k + 1
        if not (est.exists(X(k)) and est.exists(X(j))):
            continue
        bkey = E(j) if nav.sf_on else B(k)
        bias = est.atConstantBias(bkey)
        pose_k, pose_j = est.atPose3(X(k)), est.atPose3(X(j))
        pim = (gtsam.PreintegratedImuMeasurements(params, bias) if nav.sf_on
               else gtsam.PreintegratedCombinedMeasurements(params, bias))
        rows, nodes = integrate_interval(pim, gtsam.NavState(pose_k, est.atVector(V(k))), bias, f_c, w, dts,
                                         t_ends, node_every)
        tk, tj = t_key[k], t_key[j]
        R_k, R_j = pose_k.rotation().matrix(), pose_j.rotation().matrix()
        # the forward prediction's mismatch at t_j in its NavState tangent [rot_b, pos_b, vel_b]
        R_fj, p_fj, v_fj = nodes[1][-1], nodes[2][-1], nodes[3][-1]
        delta_j = np.r_[log_so3(R_fj.T @ R_j), R_fj.T @ (np.asarray(pose_j.translation(), float) - p_fj),
                        R_fj.T @ (np.asarray(est.atVector(V(j)), float) - v_fj)]
        Q_tan = preint_cov_to_tangent(nodes[5], R_k, np.asarray(nodes[1]))
        P_kj = np.asarray(marg.jointMarginalCovariance(gtsam.KeyVector([X(k), V(k), bkey, X(j), V(j)]))
                          .fullMatrix(), float)
        T = np.eye(24)
        T[6:9, 6:9] = R_k.T
        T[21:24, 21:24] = R_j.T
        P_kj = T @ P_kj @ T.T                     # NavState tangents of both ends, [nav_k, b, nav_j]
        P_in, K = bridge_cov(nodes[4], Q_tan, P_kj, return_gain=True)
        if len(rows[0]) > 1:                       # all but the last (the keyframe j's row)
            # conditional-mean correction at the nodes (tangent at each node -> world frame: R δ), with zero at
            # t_k and the full mismatch at t_j, interpolated linearly in time between nodes
            R_n = np.asarray(nodes[1], float).reshape(-1, 3, 3)
            d_n = np.concatenate([K @ delta_j, delta_j[None]])                # (n, 9) at the nodes
            c_n = np.concatenate([np.einsum("nij,nj->ni", R_n, d_n[:, 3 * b:3 * b + 3]) for b in range(3)], 1)
            t_n = np.r_[tk, np.asarray(nodes[0], float)]
            c_n = np.vstack([np.zeros(9), c_n])
            t_rows = np.asarray(rows[0][:-1], float)
            c = np.column_stack([np.interp(t_rows, t_n, c_n[:, i]) for i in range(9)])
            t_r.append(t_rows)
            R_r.append(exp_so3(c[:, :3]) @ np.asarray(rows[1][:-1]))
            p_r.append(np.asarray(rows[2][:-1]) + c[:, 3:6])
            v_r.append(np.asarray(rows[3][:-1]) + c[:, 6:])
        n_t.append(np.r_[tk, np.asarray(nodes[0], float)])
        n_R.append(np.concatenate([R_k[None], np.asarray(nodes[1][:-1]).reshape(-1, 3, 3), R_j[None]]))
        n_p.append(np.vstack([np.asarray(pose_k.translation(), float), np.asarray(nodes[2][:-1]).reshape(-1, 3),
                              np.asarray(pose_j.translation(), float)]))
        n_P.append(np.concatenate([P_kj[None, :9, :9], P_in,
                                   P_kj[None, 15:, 15:]]))
    if not t_r:
        return None
    t_all = np.concatenate(t_r)
    out = _rows_frame(nav.frame, t_all, np.concatenate(R_r), np.concatenate(p_r), np.concatenate(v_r))
    sig = _node_sigmas(nav.frame, np.concatenate(n_R), np.concatenate(n_p), np.concatenate(n_P))
    out[SIGMA_COLUMNS] = _interp_sigmas(t_all, np.concatenate(n_t), sig)
    return out


def _innovations(res: _Causal) -> pd.DataFrame:
    return pd.DataFrame(res.innov, columns=INNOVATION_COLUMNS)


def _base_info(nav: GraphNavigator, res: _Causal) -> dict:
    info = dict(nav.info)
    info["alignment"] = nav.init.info
    info["n_keyframes"] = len(res.t_key)
    # rows: "keyframes", or "imu" (every IMU sample, sigmas propagated / bridged between keyframes)
    info["output"] = "imu" if res.imu_out is not None else "keyframes"
    info["n_factors"] = int(res.graph.size())
    info["factor_counts"] = dict(res.counts)
    info.update(_latency_info(res, np.asarray(res.t_key)))
    if res.lever_key is not None:
        info["lever_arm_estimated_b_m"] = np.asarray(res.departed.atPoint3(res.lever_key)).tolist()
    if res.filt_sf:
        info["final_acc_sf_ppm"] = (res.filt_sf[-1][:3] * 1e6).tolist()
        info["final_gyro_sf_ppm"] = (res.filt_sf[-1][3:] * 1e6).tolist()
    return info


def _sf_info(info: dict, est: gtsam.Values, n: int, what: str) -> None:
    sf = np.asarray(est.atVector(SF(n - 1)), float)
    info[f"{what}_acc_sf_ppm"] = (sf[:3] * 1e6).tolist()
    info[f"{what}_gyro_sf_ppm"] = (sf[3:] * 1e6).tolist()


def _mark_invalid(traj: pd.DataFrame, nav: GraphNavigator, info: dict | None = None) -> pd.DataFrame:
    """Column ``valid``: False inside the invalid intervals (t_from, t_to] of the causal pass (module docstring,
    *Divergence*); with ``info`` also the divergence record."""
    t = traj[S.T].to_numpy()
    valid = np.ones(t.size, bool)
    for a, b in nav.invalid:
        valid &= ~((t > a + T_EPS_S) & (t <= b + T_EPS_S))
    traj["valid"] = valid
    if info is not None:
        info["reinitialisations"] = sum("t_realigned_s" in d for d in nav.divergences)
        info["divergences"] = list(nav.divergences)
        info["invalid_intervals_s"] = [tuple(iv) for iv in nav.invalid]
        info["invalid_rows"] = int((~valid).sum())
    return traj


def _mark_partial(info: dict, output: str) -> None:
    """A run ended by :func:`fgnav.runctl.stop_requested` (module docstring, *Graceful stop*)."""
    info["partial"] = True
    info["partial_output"] = output


def run_isam2(dataset: Dataset, cfg: Config, progress: bool = True, initial: InitialState | None = None) -> Solution:
    """The ``isam2`` backend: filtered output per keyframe (``traj``) and, at the end, the smoothed trajectory."""
    tic = time.perf_counter()
    cpu0 = time.process_time()
    nav = GraphNavigator(dataset, cfg, initial)
    res = nav.run(progress)
    t_causal = time.perf_counter() - tic
    info = _base_info(nav, res)
    info["causal_wall_time_s"] = t_causal
    info["causal_cpu_time_s"] = time.process_time() - cpu0
    traj = _mark_invalid(filtered_rows(nav, res), nav, info)
    smoothed = None
    if res.stopped:
        _mark_partial(info, "filtered trajectory to the stop; final smoothing skipped")
    elif cfg.graph.smoothed_output:
        cpu1 = time.process_time()
        est, Pp, Pv, marg = _smooth(nav, res, info, "isam2")
        info["smoothing_cpu_time_s"] = time.process_time() - cpu1
        smoothed = Solution("isam2-smoothed", _mark_invalid(_smoothed_frame(nav, est, Pp, Pv, marg), nav),
                            alignment_time_s=nav.init.t_s,
                            innovations=_innovations(res), wall_time_s=info["smoothing_wall_time_s"],
                            info={"source": "final iSAM2 over all factors"})
        if res.lever_key is not None:
            info["lever_arm_smoothed_b_m"] = np.asarray(est.atPoint3(res.lever_key)).tolist()
        if nav.sf_on:
            _sf_info(info, est, len(res.t_key), "smoothed")
    return Solution("isam2", traj, alignment_time_s=nav.init.t_s, innovations=_innovations(res),
                    wall_time_s=time.perf_counter() - tic, info=info, smoothed=smoothed)


def run_batch(dataset: Dataset, cfg: Config, progress: bool = True, initial: InitialState | None = None) -> Solution:
    """The ``batch`` backend: Levenberg–Marquardt over the whole graph, initialised from the causal iSAM2 run."""
    tic = time.perf_counter()
    cpu0 = time.process_time()
    nav = GraphNavigator(dataset, cfg, initial)
    res = nav.run(progress)
    info = _base_info(nav, res)
    info["causal_wall_time_s"] = time.perf_counter() - tic
    info["causal_cpu_time_s"] = time.process_time() - cpu0
    if res.stopped:
        _mark_partial(info, "causal filtered trajectory to the stop; batch solve skipped")
        return Solution("batch", _mark_invalid(filtered_rows(nav, res), nav, info),
                        alignment_time_s=nav.init.t_s,
                        innovations=_innovations(res), wall_time_s=time.perf_counter() - tic, info=info)
    cpu1 = time.process_time()
    est, Pp, Pv, marg = _smooth(nav, res, info, "lm")
    info["batch_cpu_time_s"] = time.process_time() - cpu1
    if res.lever_key is not None:
        info["lever_arm_smoothed_b_m"] = np.asarray(est.atPoint3(res.lever_key)).tolist()
    if nav.sf_on:
        _sf_info(info, est, len(res.t_key), "smoothed")
    return Solution("batch", _mark_invalid(_smoothed_frame(nav, est, Pp, Pv, marg), nav, info), alignment_time_s=nav.init.t_s,
                    innovations=_innovations(res), wall_time_s=time.perf_counter() - tic, info=info)


__all__ = ["run_isam2", "run_batch", "GraphNavigator", "GraphSolverError", "LocalFrame", "nhc_sqrt_information",
           "trajectory_frame", "INNOVATION_COLUMNS"]
