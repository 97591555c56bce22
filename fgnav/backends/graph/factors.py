"""Noise models, square-root-information helpers and the custom factors of the graph (NHC, GNSS velocity with
the lever arm as a variable, and the generic factor of any registered measurement model; :mod:`fgnav.backends.graph`,
*Factors*)."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from ...models.measurements import Calib, NavPoint
from ...models.world import World
from ...rotations import skew
from .state import FREE_ROW_WEIGHT


def _robust(kind: str, k: float, base):
    if kind == "none":
        return base
    est = gtsam.noiseModel.mEstimator.Huber.Create(k) if kind == "huber" else gtsam.noiseModel.mEstimator.Cauchy.Create(k)
    return gtsam.noiseModel.Robust.Create(est, base)


def joint_prior_factor(key_pose: int, pose: gtsam.Pose3, key_bias: int, bias: gtsam.imuBias.ConstantBias,
                       cov12: np.ndarray) -> gtsam.CustomFactor:
    """One Gaussian prior on a pose and a bias together (Python CustomFactor), with the (12, 12) covariance
    ``cov12`` of their tangent vectors [rot_b, trans_b | acc, gyro] (GTSAM order): the two prior factors it
    replaces, plus their correlation.

    error = [Log(P⁻¹ X); b − b̄] (P, b̄ the prior means); Jacobians (right perturbations): ∂/∂X = J_r⁻¹(ξ) =
    ``Pose3.LogmapDerivative``, ∂/∂b = I. One factor per run: the deep copy of the Values handed to each Python
    callback (``gtsam-4.3`` notes) is paid once per linearisation of the first state only.
    """
    model = gtsam.noiseModel.Gaussian.Covariance(np.asarray(cov12, float))
    p_inv = pose.inverse()
    b_mean = np.asarray(bias.vector(), float).copy()

    def error(this, values, H):
        D = p_inv.compose(values.atPose3(key_pose))
        if H is not None:
            H[0] = np.vstack([gtsam.Pose3.LogmapDerivative(D), np.zeros((6, 6))])
            H[1] = np.vstack([np.zeros((6, 6)), np.eye(6)])
        return np.concatenate([gtsam.Pose3.Logmap(D), values.atConstantBias(key_bias).vector() - b_mean])

    return gtsam.CustomFactor(model, [key_pose, key_bias], error)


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


@dataclass(frozen=True)
class ModelKeys:
    """The graph variables a :func:`model_factor` acts on (None: held at the build-time value).

    x : Pose3 (R_t_b, p_t) of the IMU; v : velocity in ``t``; b : ``imuBias.ConstantBias`` (tangent [acc, gyro]);
    lever : Point3 GNSS lever arm, body [m]; install : Pose3 T_b_v = (R_b_v, c_b) (mounting and NHC point).
    """

    x: int
    v: int
    b: int | None = None
    lever: int | None = None
    install: int | None = None


@dataclass(frozen=True)
class ModelPoint:
    """What a :func:`model_factor` holds fixed: the graph's world frame ``t``, the measured rate minus the Earth rate
    ``omega_ib_b − R̂ᵀ ω_ie`` (bias not removed) [rad/s] (3,), the gyro bias used when there is no bias key [rad/s]
    (3,), and the calibration (lever arm, R_v_b, NHC point, correlated GNSS error) for the blocks without a key."""

    world: World
    omega_nb_b: np.ndarray
    gyro_bias: np.ndarray
    calib: Calib


def model_jacobians(jac: dict, dim: int, R_t_b: np.ndarray, keys: ModelKeys, R_b_v: np.ndarray) -> list:
    """The model's Jacobians ``∂h/∂δ`` (world-frame perturbations, :mod:`fgnav.models.measurements`) in the tangent
    spaces of ``keys``, in the order x, v, [b], [lever], [install].

    Pose3 right perturbation R Exp(δθ_b), p + R δp_b: δθ_w = R δθ_b, δp_w = R δp_b, so H_x = [J_att R, J_pos R]
    (GTSAM order [rotation, translation]); H_v = J_vel; bias tangent [acc, gyro]: H_b = [0, J_bg]; lever Point3:
    H_l = J_lever; T_b_v right perturbation R_b_v Exp(δr), c + R_b_v δt: R_v_b,true = Exp(−δr) R_v_b (δm_v = −δr)
    and δc_b = R_b_v δt, so H_T = [−J_mount, J_nhc_point R_b_v].
    """
    z3 = np.zeros((dim, 3))

    def J(name):
        return np.asarray(jac.get(name, z3), float).reshape(dim, 3)

    H = [np.hstack([J("att") @ R_t_b, J("pos") @ R_t_b]), J("vel")]
    if keys.b is not None:
        H.append(np.hstack([z3, J("bg")]))
    if keys.lever is not None:
        H.append(J("lever"))
    if keys.install is not None:
        H.append(np.hstack([-J("mount"), J("nhc_point") @ R_b_v]))
    return [np.ascontiguousarray(h) for h in H]


def model_factor(meas, keys: ModelKeys, fixed: ModelPoint, noise):
    """The factor of any registered measurement model (a Python ``CustomFactor``; for kinds without a C++ factor).

    error = h(x) − z = −``meas.linearize(nav, calib, t).residual`` at the state the keys hold (``nav.omega_eb_b``
    = ``fixed.omega_nb_b`` − b_g), Jacobians :func:`model_jacobians`. ``noise`` whitens the model's covariance.
    A model whose measured value was bias-corrected when it was made (``BIAS_IN_VALUE``, e.g. ZARU) gets the
    first-order term J_bg (b_g − ``fixed.gyro_bias``) added (exact: such models are linear in the bias).
    """
    key_list = [k for k in (keys.x, keys.v, keys.b, keys.lever, keys.install) if k is not None]
    base = fixed.calib
    bias_in_value = bool(getattr(meas, "BIAS_IN_VALUE", False))

    def error(this, values, H):
        pose = values.atPose3(keys.x)
        R = pose.rotation().matrix()
        b_g = values.atConstantBias(keys.b).gyroscope() if keys.b is not None else fixed.gyro_bias
        nav = NavPoint(np.asarray(pose.translation(), float), np.asarray(values.atVector(keys.v), float), R,
                       fixed.omega_nb_b - b_g)
        lever = values.atPoint3(keys.lever) if keys.lever is not None else base.lever_arm_b_m
        R_v_b, c_b = base.R_v_b, base.nhc_point_b_m
        if keys.install is not None:
            T = values.atPose3(keys.install)
            R_v_b, c_b = T.rotation().matrix().T, np.asarray(T.translation(), float)
        calib = Calib(np.asarray(lever, float), R_v_b, c_b, base.gnss_err_w_m)
        lin = meas.linearize(nav, calib, fixed.world)
        if H is not None:
            for i, h in enumerate(model_jacobians(lin.jac, lin.dim, R, keys, R_v_b.T)):
                H[i] = h
        err = -np.asarray(lin.residual, float)
        if bias_in_value and "bg" in lin.jac:
            err = err + lin.jac["bg"] @ (b_g - fixed.gyro_bias)
        return err

    return gtsam.CustomFactor(noise, key_list, error)


def _isam2_of(solver):
    """The ISAM2 inside ``solver`` (an ``IncrementalFixedLagSmoother``'s, or the solver itself)."""
    return solver.getISAM2() if isinstance(solver, gtsam.IncrementalFixedLagSmoother) else solver


def _partial_sqrt_info(rows: np.ndarray, dim: int = 6) -> np.ndarray:
    """A (dim, dim) square-root information with the given leading rows and negligible weight elsewhere."""
    R = np.eye(dim) * FREE_ROW_WEIGHT
    R[: rows.shape[0]] = rows
    # rotate the free rows away from the informative ones so the matrix has full rank
    q, _ = np.linalg.qr(np.vstack([rows, np.eye(dim)]).T)
    R[rows.shape[0]:] = q[:, rows.shape[0]:dim].T * FREE_ROW_WEIGHT
    return R
