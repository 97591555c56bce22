"""Measurement and constraint models shared by every backend (EKF rows, factor-graph factors).

Interface
---------
A measurement is a small frozen dataclass holding its time ``t_s``, the measured value and its uncertainty. Its
``linearize(nav, calib, world) -> Linearized`` gives, at the navigation state ``nav`` (a :class:`NavPoint` in the
Earth-fixed world frame ``world``, see :mod:`fgnav.models.world`):

- ``residual`` ``r = z - h(x̂)``, shape (m,), the measured minus the predicted measurement;
- ``jac``: dict of Jacobians ``∂h/∂δ`` of the PREDICTED measurement, shape (m, 3) each, with respect to the error
  blocks named below (only the blocks the model depends on are present);
- ``cov``: (m, m) measurement covariance in the units of ``r``.

Error (perturbation) conventions, identical for every model:

``pos``        δp_w, world frame:          p_true = p̂ + δp_w                                  [m]
``vel``        δv_w, world frame:          v_true = v̂ + δv_w                                  [m/s]
``att``        δθ_w, world frame (left):   R_w_b,true = Exp(δθ_w) R̂_w_b                       [rad]
               (for a body-frame right perturbation R̂ Exp(δθ_b) use ``J_att_b = J_att @ R_w_b``,
               see :func:`att_jacobian_body`)
``bg``         gyro bias error δb_g:       b_g,true = b̂_g + δb_g, so ω_true = ω̂ − δb_g         [rad/s]
``lever``      antenna lever arm error δl_b, body frame                                        [m]
``mount``      mounting error δm_v, vehicle frame (left): R_v_b,true = Exp(δm_v) R̂_v_b        [rad]
``nhc_point``  NHC point error δc_b, body frame                                               [m]
``gnss_err``   time-correlated GNSS position error δg_w, world frame: g_true = ĝ + δg_w          [m]

With these, a filter row is ``H = [jac[k] placed in its state columns]``, ``y = residual``, ``R = cov``; a factor's
error is ``h - z = -residual`` with the same Jacobians.

The models implement the thesis's loosely-coupled update (thesis, "Error-state EKF"):
antenna position ``p + R_w_b l_b``, antenna velocity ``v + R_w_b (ω_eb^b × l_b)``, ZUPT ``v = 0``, NHC
(lateral and vertical velocity of the NHC point in the vehicle frame = 0), odometer speed (its forward velocity),
a walker's step speed (its horizontal speed), height and external heading. :mod:`fgnav.models.registry` lists every kind.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from ..constants import OMEGA_IE_ECEF
from ..frames import lla_to_ecef
from ..rotations import cross3, skew, wrap_pi
from .gnss_error import split_reported
from .world import World

#: below this horizontal speed the step-speed direction is the body's forward axis [m/s]
STEP_SPEED_MIN_DIRECTION_MPS = 0.2


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@dataclass
class NavPoint:
    """The navigation state a model is evaluated at (IMU point).

    Attributes
    ----------
    pos_w : (3,) IMU position in the world frame [m]
    vel_w : (3,) IMU velocity relative to the Earth, world frame [m/s]
    R_w_b : (3, 3) attitude, body FRD -> world
    omega_eb_b : (3,) bias-corrected angular rate of the body relative to the Earth, body frame [rad/s]
    """

    pos_w: np.ndarray
    vel_w: np.ndarray
    R_w_b: np.ndarray
    omega_eb_b: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class Calib:
    """Installation parameters the models need (current estimates when a backend estimates them).

    Attributes
    ----------
    lever_arm_b_m : (3,) GNSS antenna relative to the IMU, body FRD [m]
    R_v_b : (3, 3) IMU body -> vehicle frame (mounting angles)
    nhc_point_b_m : (3,) point where the non-holonomic constraint holds (e.g. rear axle), relative to the IMU [m]
    gnss_err_w_m : (3,) current estimate of the time-correlated GNSS position error (fix − antenna), world
        frame [m]; zero when it is not modelled (``aiding.gnss.correlated_error``)
    """

    lever_arm_b_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    R_v_b: np.ndarray = field(default_factory=lambda: np.eye(3))
    nhc_point_b_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    gnss_err_w_m: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class Linearized:
    """A linearised measurement: ``residual = z - h``, ``jac[block] = ∂h/∂δblock``, ``cov`` (see module doc)."""

    kind: str
    t_s: float
    residual: np.ndarray
    jac: dict
    cov: np.ndarray

    @property
    def dim(self) -> int:
        return int(self.residual.size)


def _ned_cov_in_world(R_w_ned: np.ndarray, sigma_ned: np.ndarray, cov_ned: np.ndarray | None) -> np.ndarray:
    """(3, 3) world-frame covariance from NED sigmas (diagonal) or a full NED covariance when given."""
    if cov_ned is None:
        return (R_w_ned * np.asarray(sigma_ned, float) ** 2) @ R_w_ned.T
    return R_w_ned @ np.asarray(cov_ned, float) @ R_w_ned.T


def att_jacobian_body(J_att_w: np.ndarray, R_w_b: np.ndarray) -> np.ndarray:
    """Jacobian w.r.t. a body-frame right perturbation ``R̂ Exp(δθ_b)`` from the world-frame one (δθ_w = R δθ_b)."""
    return J_att_w @ R_w_b


@dataclass(frozen=True)
class GnssPosMeas:
    """GNSS antenna position fix (thesis: loosely-coupled position update with lever arm Δr^e = R_b^e l^b).

    h = p + R_w_b l_b + g_w, with g_w the time-correlated (Gauss-Markov) fix error when a backend models it
    (``calib.gnss_err_w_m``, Jacobian block ``gnss_err`` = I; Groves 2013 §14.1.4 / §3.4.3: a correlated
    measurement error estimated as augmented states); the covariance is the white part.

    Attributes
    ----------
    t_s : fix time
    lat_rad, lon_rad, h_m : antenna position
    sigma_ned_m : (3,) standard deviations north, east, down [m] (floors/scales already applied)
    cov_ned_m2 : optional (3, 3) full NED covariance [m²] (``aiding.gnss.full_covariance``: the receiver's
        correlations with the standard deviations ``sigma_ned_m``); replaces diag(sigma_ned_m²) when given
    gm_fraction : share f of the reported covariance that is the Gauss-Markov part (``aiding.gnss.correlated_error
        = "reported"``, :func:`fgnav.models.gnss_error.split_reported`): ``linearize``'s covariance is the white
        rest (1 − f) R; 0 = all of it white
    """

    t_s: float
    lat_rad: float
    lon_rad: float
    h_m: float
    sigma_ned_m: np.ndarray
    kind: str = "gnss_pos"
    cov_ned_m2: np.ndarray | None = None
    gm_fraction: float = 0.0

    @property
    def pos_ecef(self) -> np.ndarray:
        return lla_to_ecef(self.lat_rad, self.lon_rad, self.h_m)

    def total_cov_w(self, world: World) -> np.ndarray:
        """(3, 3) reported (floored, scaled) covariance of the fix in the world frame [m²]: white and
        Gauss-Markov parts together."""
        return _ned_cov_in_world(world.R_w_ned(self.lat_rad, self.lon_rad), self.sigma_ned_m, self.cov_ned_m2)

    def gm_cov_w(self, world: World) -> np.ndarray:
        """(3, 3) Gauss-Markov part Σ_k = f R_k of the reported covariance in the world frame [m²] (zero when
        ``gm_fraction`` is 0)."""
        return split_reported(self.total_cov_w(world), self.gm_fraction)[1]

    def linearize(self, nav: NavPoint, calib: Calib, world: World) -> Linearized:
        z_w = world.pos_from_ecef(self.pos_ecef)
        l_w = nav.R_w_b @ calib.lever_arm_b_m
        h = nav.pos_w + l_w + np.asarray(calib.gnss_err_w_m, float)
        cov = split_reported(self.total_cov_w(world), self.gm_fraction)[0]
        jac = {"pos": np.eye(3), "att": -_skew(l_w), "lever": nav.R_w_b.copy(), "gnss_err": np.eye(3)}
        return Linearized(self.kind, self.t_s, z_w - h, jac, cov)


@dataclass(frozen=True)
class GnssVelMeas:
    """GNSS antenna velocity (thesis: Δv^e = R_b^e (ω_eb^b × l^b)).

    Attributes
    ----------
    t_s : fix time
    lat_rad, lon_rad : where the NED axes of the measurement are defined
    vel_ned_mps : (3,) antenna velocity north, east, down [m/s]
    sigma_ned_mps : (3,) standard deviations [m/s]
    cov_ned_mps2 : optional (3, 3) full NED covariance [(m/s)²]; replaces diag(sigma_ned_mps²) when given
    """

    t_s: float
    lat_rad: float
    lon_rad: float
    vel_ned_mps: np.ndarray
    sigma_ned_mps: np.ndarray
    kind: str = "gnss_vel"
    cov_ned_mps2: np.ndarray | None = None

    def linearize(self, nav: NavPoint, calib: Calib, world: World) -> Linearized:
        R_w_ned = world.R_w_ned(self.lat_rad, self.lon_rad)
        z_w = R_w_ned @ self.vel_ned_mps
        l = calib.lever_arm_b_m
        u_w = nav.R_w_b @ cross3(nav.omega_eb_b, l)
        h = nav.vel_w + u_w
        cov = _ned_cov_in_world(R_w_ned, self.sigma_ned_mps, self.cov_ned_mps2)
        jac = {"vel": np.eye(3), "att": -_skew(u_w), "bg": nav.R_w_b @ _skew(l),
               "lever": nav.R_w_b @ _skew(nav.omega_eb_b)}
        return Linearized(self.kind, self.t_s, z_w - h, jac, cov)


@dataclass(frozen=True)
class ZuptMeas:
    """Zero-velocity update at the IMU: v = 0 with a small sigma (thesis: from GNSS speed < 5 cm/s).

    ``source`` is ``gnss_speed`` or ``imu_still``.
    """

    t_s: float
    sigma_mps: float
    source: str = "imu_still"
    kind: str = "zupt"

    def linearize(self, nav: NavPoint, calib: Calib, world: World) -> Linearized:
        return Linearized(self.kind, self.t_s, -nav.vel_w.copy(), {"vel": np.eye(3)},
                          np.eye(3) * self.sigma_mps**2)


@dataclass(frozen=True)
class ZaruMeas:
    """Zero angular-rate update at a standstill (Groves 2013 §15.3.3): the body does not turn relative to the
    Earth, so the gyros measure the Earth rate only, ω_ib^b − b_g = R_b_w ω_ie^w.

    h = ω̄_ib^b − δb_g − R_b_w ω_ie^w (the predicted Earth-relative turn rate), z = 0.

    Attributes
    ----------
    t_s : epoch time
    omega_ib_b_radps : (3,) gyro rate averaged over the still window, corrected by the backend's bias (and scale
        factor) estimates [rad/s]
    sigma_radps : standard deviation per axis [rad/s] (true turn rate at the stop plus the gyro noise of the mean)
    """

    t_s: float
    omega_ib_b_radps: np.ndarray
    sigma_radps: float
    kind: str = "zaru"
    #: the gyro bias enters through the measured value (corrected by the estimate when the measurement was made),
    #: not through ``nav.omega_eb_b``: a factor must add J_bg (b_g − b̂_g) itself
    BIAS_IN_VALUE: ClassVar[bool] = True

    def linearize(self, nav: NavPoint, calib: Calib, world: World) -> Linearized:
        omega_ie_w = world.R_w_ecef @ OMEGA_IE_ECEF
        R_b_w = nav.R_w_b.T
        h = np.asarray(self.omega_ib_b_radps, float) - R_b_w @ omega_ie_w
        # R_b_w,true ω = R̂ᵀ (I − [δθ×]) ω = R̂ᵀ ω + R̂ᵀ [ω×] δθ
        jac = {"att": -R_b_w @ _skew(omega_ie_w), "bg": -np.eye(3)}
        return Linearized(self.kind, self.t_s, -h, jac, np.eye(3) * self.sigma_radps**2)


@dataclass(frozen=True)
class NhcMeas:
    """Non-holonomic constraint: the NHC point moves along the vehicle's x axis only.

    h = rows (y, z) of ``R_v_b (R_w_bᵀ v_w + ω_eb^b × c_b)``, z = 0 (thesis: v^b = R_e^b v^e, lateral and
    vertical components zero; here with the mounting rotation R_v_b and the NHC point c_b).
    """

    t_s: float
    sigma_lateral_mps: float
    sigma_vertical_mps: float
    kind: str = "nhc"

    def linearize(self, nav: NavPoint, calib: Calib, world: World) -> Linearized:
        R_b_w = nav.R_w_b.T
        v_b = R_b_w @ nav.vel_w
        u_b = v_b + cross3(nav.omega_eb_b, calib.nhc_point_b_m)
        u_v = calib.R_v_b @ u_b
        S = calib.R_v_b[1:3]
        jac = {"vel": S @ R_b_w,
               "att": S @ R_b_w @ _skew(nav.vel_w),
               "bg": S @ _skew(calib.nhc_point_b_m),
               "nhc_point": S @ _skew(nav.omega_eb_b),
               "mount": -_skew(u_v)[1:3]}
        cov = np.diag([self.sigma_lateral_mps**2, self.sigma_vertical_mps**2])
        return Linearized(self.kind, self.t_s, -u_v[1:3].copy(), jac, cov)


@dataclass(frozen=True)
class OdometerMeas:
    """Odometer / wheel speed: the forward speed of the odometer point (e.g. the rear axle, the NHC point ``c_b``).

    h = row x of ``R_v_b (R_w_bᵀ v_w + ω_eb^b × c_b)`` (the NHC's point velocity, forward component; Groves 2013
    §16.3.2 odometry with the lever arm and the mounting), z = the measured speed [m/s] (signed: negative when
    reversing).

    Attributes
    ----------
    t_s : epoch time
    speed_mps : measured forward speed [m/s]
    sigma_mps : its standard deviation [m/s] (noise, quantisation and the scale-factor error of the wheel radius)
    """

    t_s: float
    speed_mps: float
    sigma_mps: float
    kind: str = "odometer"

    def linearize(self, nav: NavPoint, calib: Calib, world: World) -> Linearized:
        R_b_w = nav.R_w_b.T
        # ω × c as [ω×] c: np.cross costs ~25 µs per call, and the graph's generic factor calls this per relinearisation
        u_b = R_b_w @ nav.vel_w + _skew(nav.omega_eb_b) @ np.asarray(calib.nhc_point_b_m, float)
        u_v = calib.R_v_b @ u_b
        S = calib.R_v_b[0:1]
        jac = {"vel": S @ R_b_w,
               "att": S @ R_b_w @ _skew(nav.vel_w),
               "bg": S @ _skew(calib.nhc_point_b_m),
               "nhc_point": S @ _skew(nav.omega_eb_b),
               "mount": -_skew(u_v)[0:1]}
        return Linearized(self.kind, self.t_s, np.array([self.speed_mps - u_v[0]]), jac,
                          np.array([[self.sigma_mps**2]]))


@dataclass(frozen=True)
class StepSpeedMeas:
    """A walker's horizontal speed from the step cycle (cadence × stride, :mod:`fgnav.models.steps`).

    h = ‖v_h‖, the horizontal part of the IMU velocity (v_h = v − (v·u) u, u the local up axis); below
    :data:`STEP_SPEED_MIN_DIRECTION_MPS` the direction is the horizontal projection of the body's forward axis
    instead (‖v_h‖ has no derivative at rest). z = the step speed [m/s].

    Attributes
    ----------
    t_s : epoch time
    speed_mps : step speed [m/s]
    sigma_mps : its standard deviation [m/s] (stride reference, within-step speed fluctuation)
    """

    t_s: float
    speed_mps: float
    sigma_mps: float
    kind: str = "step_speed"

    def linearize(self, nav: NavPoint, calib: Calib, world: World) -> Linearized:
        lat, lon, _ = world.lla(nav.pos_w)
        up_w = -world.R_w_ned(lat, lon)[:, 2]
        v = np.asarray(nav.vel_w, float)
        v_h = v - (v @ up_w) * up_w
        n_h = float(np.linalg.norm(v_h))
        if n_h >= STEP_SPEED_MIN_DIRECTION_MPS:
            u = v_h / n_h
        else:
            fwd = nav.R_w_b[:, 0] - (nav.R_w_b[:, 0] @ up_w) * up_w
            u = fwd / max(float(np.linalg.norm(fwd)), 1e-9)
        return Linearized(self.kind, self.t_s, np.array([self.speed_mps - float(u @ v_h)]), {"vel": u[None, :]},
                          np.array([[self.sigma_mps**2]]))


@dataclass(frozen=True)
class HeightMeas:
    """Height constraint on the IMU's ellipsoidal height (thesis: h = height at the last updated epoch).

    ``h_m``/``sigma_m`` may be None in the stream: the backend fills them with :meth:`with_value` from its state
    at the last GNSS-updated epoch (the thesis's rule), since only the backend knows it.
    """

    t_s: float
    h_m: float | None = None
    sigma_m: float | None = None
    kind: str = "height"

    def with_value(self, h_m: float, sigma_m: float) -> "HeightMeas":
        return HeightMeas(self.t_s, float(h_m), float(sigma_m))

    def linearize(self, nav: NavPoint, calib: Calib, world: World) -> Linearized:
        if self.h_m is None or self.sigma_m is None:
            raise ValueError("HeightMeas needs h_m and sigma_m (use with_value) before linearize")
        lat, lon, h = world.lla(nav.pos_w)
        up_w = -world.R_w_ned(lat, lon)[:, 2]
        return Linearized(self.kind, self.t_s, np.array([self.h_m - h]), {"pos": up_w[None, :]},
                          np.array([[self.sigma_m**2]]))


@dataclass(frozen=True)
class HeadingMeas:
    """External heading of the body x axis (magnetometer, dual antenna): ψ = atan2(R_ned_b[1,0], R_ned_b[0,0]).

    ``heading_rad`` clockwise from north; the residual is wrapped to (-π, π]. The dependence of the NED axes on
    position (≈ 1.6e-7 rad per metre) is neglected.
    """

    t_s: float
    heading_rad: float
    sigma_rad: float
    kind: str = "heading"

    def linearize(self, nav: NavPoint, calib: Calib, world: World) -> Linearized:
        lat, lon, _ = world.lla(nav.pos_w)
        R_w_ned = world.R_w_ned(lat, lon)
        C = R_w_ned.T @ nav.R_w_b
        c0 = C[:, 0]
        psi = np.arctan2(c0[1], c0[0])
        d = c0[0] ** 2 + c0[1] ** 2
        # dC = [δn×] C  ->  dc0 = δn × c0; dψ = (c00 dc10 - c10 dc00) / (c00² + c10²)
        dc10 = np.array([-c0[2], 0.0, c0[0]])   # ∂(δn × c0)_1 / ∂δn
        dc00 = np.array([0.0, c0[2], -c0[1]])   # ∂(δn × c0)_0 / ∂δn
        J_n = (c0[0] * dc10 - c0[1] * dc00) / d
        J_w = J_n @ R_w_ned.T
        r = float(wrap_pi(self.heading_rad - psi))
        return Linearized(self.kind, self.t_s, np.array([r]), {"att": J_w[None, :]}, np.array([[self.sigma_rad**2]]))


__all__ = ["NavPoint", "Calib", "Linearized", "GnssPosMeas", "GnssVelMeas", "ZuptMeas", "NhcMeas", "OdometerMeas",
           "HeightMeas", "HeadingMeas", "att_jacobian_body", "skew"]
