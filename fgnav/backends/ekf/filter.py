"""The EKF proper: nominal state, initial covariance and :class:`_Filter` (propagation, update, rest logic,
divergence checks, restart). The thesis's loosely-coupled e-frame error-state EKF with feedback.

Per epoch of :func:`fgnav.models.stream.iter_epochs` (driven by :class:`fgnav.backends.ekf.EkfEstimator`):

1. propagate: e-frame mechanization (:mod:`fgnav.ins.mechanization`) of every IMU sub-step of the segment, and the
   covariance with Φ and Q_k of :mod:`fgnav.ins.error_model` (one numba loop per segment,
   :func:`fgnav.backends.ekf.kernel._propagate`);
2. update: each measurement of the epoch is linearised with the shared models (:mod:`fgnav.models.measurements`,
   world = ECEF), gated by the one aiding policy (:class:`fgnav.aiding.AidingPolicy`, ``[aiding.policy]``) on its
   own normalised innovation squared against the chi-square quantile of ``gate_probability`` (counted per kind in
   ``info["aiding_counts"]``; after ``readmit_after`` consecutive rejections of a GNSS kind the position /
   velocity / attitude covariance is scaled until the innovation is plausible, :meth:`_Filter.inflate_to_match`,
   and the fix is used), and the accepted rows are applied in one
   Joseph-form update (P = (I−KH) P (I−KH)ᵀ + K R Kᵀ, symmetrised). Robust handling inside the gate: with
   ``aiding.policy.robust_kernel`` = ``huber`` or ``cauchy`` (width ``aiding.policy.robust_k``) a GNSS position or
   velocity update that passed the gate has its noise inflated, R̃ = R / w(‖ν‖_S) with ‖ν‖_S = √(νᵀ S⁻¹ ν) and w
   the kernel's weight (:func:`fgnav.aiding.policy.robust_weight`) — one iteratively-reweighted-least-squares step of
   the M-estimator (Huber 1981 ch. 7; the innovation-weighted robust Kalman update of Karlgaard & Schaub 2007,
   J. Guid. Control Dyn. 30(4), with the weight taken once at the predicted state), the same kernel and width as the
   graph's GNSS factors. Down-weighted updates are counted as ``<kind>_downweighted`` in ``info["update_counts"]``
   and in ``info["downweighted_counts"]``; the innovations table keeps the unweighted S. The gate-run reset update
   is not down-weighted;
3. feedback: the error estimate is added to the nominal state (attitude: R ← Exp(δθ) R) and reset to zero.

Rules for the constraint measurements: an ``imu_still`` ZUPT is used only while the filter speed is below
``aiding.constraints.zupt_imu_max_speed_mps``; when a ZUPT is applied, the NHC of the same epoch is dropped; the
height constraint holds the IMU height of the last epoch with an accepted GNSS position, with that epoch's height
sigma (thesis). With ``aiding.constraints.zaru`` every ZUPT at which the IMU stillness detector flags a standstill
also gets a zero angular-rate update (:class:`fgnav.models.measurements.ZaruMeas` on the gyro mean over the
detector's window, sigma² = ``zaru_sigma_radps``² + N_g²/T; :meth:`_Filter.zaru`), under the same speed rule.
With ``ekf.zaru_hold_attitude`` the segment between two such epochs, if the detector flags all its IMU rows, is
propagated with the known body rate ω_ib^b = R_b_e ω_ie^e instead of the gyro (:meth:`_Filter.rest_segment`): F and
Q of that model (attitude error δθ̇ = −Ω_ie δθ, process noise zaru_sigma · Δt) are the ones stored for the RTS.

Installation parameters: ``aiding.gnss.estimate_lever_arm`` adds lever-arm states;
``aiding.constraints.estimate_mounting`` / ``estimate_nhc_point`` add mounting-angle / NHC-point states (the NHC
is then applied at every constraint slot, :mod:`fgnav.backends.ekf.estimator`).

Time-correlated GNSS error (``aiding.gnss.correlated_error``): three more states (``Layout.gnss_err``, world frame),
the first-order Gauss-Markov error of the fixes with correlation time ``correlated_tau_s``; GNSS position
h = p + R l + g. Mode ``"fixed"``: steady-state sigma ``correlated_sigma_h_m`` / ``_v_m``, the reported covariance
is the white part; mode ``"reported"``: per fix Σ_k = f R_k and white (1 − f) R_k
(:mod:`fgnav.models.gnss_error`; the rise [Σ_k − M]₊ is added at the fix's epoch before its update,
:meth:`_Filter.gnss_err_at_fix`). Propagated exactly after every segment (:meth:`_Filter.propagate_gnss_err`),
smoothed by the RTS like every state; the final estimate is ``info["gnss_err_final_ned_m"]``.

Faults (issue 8): an IMU gap longer than ``schema.IMU_BRIDGE_MAX_S`` is bridged with the next row's mean rate and
the covariance grows by the bridge's error bound (:func:`fgnav.aiding.policy.bridge_growth`;
:meth:`_Filter.inflate_for_gap`). Divergence (:meth:`_Filter.divergence`) = NaN/inf in the state or covariance, a
covariance blow-up (position σ > ``DIVERGED_POS_SIGMA_M`` or velocity σ > ``DIVERGED_VEL_SIGMA_MPS``), or a
re-admission whose innovation no covariance scale up to ``INFLATE_MAX`` explains (an explained one is no lock-out,
:meth:`fgnav.aiding.AidingPolicy.book_reset`). After a re-alignment :meth:`_Filter.restart` keeps the filter's own attitude if it agrees with the new
alignment within ``REALIGN_KEEP_ATT_DEG``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from dataclasses import replace as replace_dc

import numpy as np
from scipy.linalg import cho_factor, cho_solve, get_lapack_funcs

from ...aiding.noise_scale import interval_nis
from ...aiding.policy import (INFLATE_MAX, READMIT_KINDS, AidingPolicy, bridge_growth, constraint_skip, counter_key,
                              divergence_reason)
from ...config import Config
from ...constants import DEG, OMEGA_IE_RADPS
from ...frames import R_ecef_ned, ecef_to_lla, lla_to_ecef
from ...ins.error_model import Err, Layout, qc_diagonal
from ...ins.noise import to_si
from ...models.gnss_error import GmVarianceTrack, gm_mode, gnss_gm_cov
from ...models.installation import initial_calib
from ...models.measurements import Calib, HeightMeas, NavPoint, NhcMeas, ZaruMeas, ZuptMeas
from ...models.registry import check_registered
from ...models.stream import T_EPS_S, imu_arrays
from ...models.world import ECEF
from ...rotations import R_to_quat, exp_so3, quat_from_rotvec, quat_mul, quat_to_R
from ...types import Dataset, InitialState
from . import kernel as kern
from .kernel import _propagate

OMEGA_IE_E = np.array([0.0, 0.0, OMEGA_IE_RADPS])
#: at a re-initialisation the filter keeps its own attitude if it is within this of the new alignment's [deg]
REALIGN_KEEP_ATT_DEG = 3.0
#: ekf.zaru_hold_attitude: a segment is a rest segment only if the previous ZARU epoch lies this close [s]: the
#: constraint epochs are 1 s apart (aiding.constraints.rate_hz); a longer gap means an epoch without a stillness
#: decision in between (a dropped constraint epoch or a GNSS-only epoch), over which rest is not known
ZARU_HOLD_GAP_S = 3.0


# --------------------------------------------------------------------------------------------------------------
# nominal state
# --------------------------------------------------------------------------------------------------------------

@dataclass
class Nominal:
    """The filter's nominal (total) state; the error state is kept zero after every feedback.

    r, v : (3,) ECEF position [m], velocity [m/s] of the IMU; q : (4,) q_e_b;
    bg, ba : (3,) Gauss-Markov bias estimates [rad/s], [m/s²]; sg, sa : (3,) scale factors [-];
    bg0, ba0 : (3,) turn-on biases (27 states); calib : lever arm, mounting rotation, NHC point.
    """

    r: np.ndarray
    v: np.ndarray
    q: np.ndarray
    bg: np.ndarray
    ba: np.ndarray
    sg: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sa: np.ndarray = field(default_factory=lambda: np.zeros(3))
    bg0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ba0: np.ndarray = field(default_factory=lambda: np.zeros(3))
    calib: Calib = field(default_factory=Calib)

    def copy(self) -> "Nominal":
        c = self.calib
        return Nominal(self.r.copy(), self.v.copy(), self.q.copy(), self.bg.copy(), self.ba.copy(), self.sg.copy(),
                       self.sa.copy(), self.bg0.copy(), self.ba0.copy(),
                       Calib(c.lever_arm_b_m.copy(), c.R_v_b.copy(), c.nhc_point_b_m.copy(), c.gnss_err_w_m.copy()))

    @property
    def R_e_b(self) -> np.ndarray:
        return quat_to_R(self.q)

    def apply(self, dx: np.ndarray, layout: Layout) -> None:
        """Feedback of an error estimate ``dx`` (n,) (true = nominal ⊕ dx)."""
        self.r += dx[Err.POS]
        self.v += dx[Err.VEL]
        self.q = quat_mul(quat_from_rotvec(dx[Err.ATT]), self.q)
        self.q /= np.linalg.norm(self.q)
        self.ba += dx[Err.BA]
        self.bg += dx[Err.BG]
        if layout.n_core >= 21:
            self.sa += dx[Err.SA]
            self.sg += dx[Err.SG]
        if layout.n_core == 27:
            self.ba0 += dx[Err.BA0]
            self.bg0 += dx[Err.BG0]
        c = self.calib
        if layout.lever is not None:
            c.lever_arm_b_m = c.lever_arm_b_m + dx[layout.lever]
        if layout.mount is not None:
            c.R_v_b = exp_so3(dx[layout.mount]) @ c.R_v_b
        if layout.nhc_point is not None:
            c.nhc_point_b_m = c.nhc_point_b_m + dx[layout.nhc_point]
        if layout.gnss_err is not None:
            c.gnss_err_w_m = c.gnss_err_w_m + dx[layout.gnss_err]


def _initial(init: InitialState, calib: Calib, cfg: Config, layout: Layout, noise) -> tuple[Nominal, np.ndarray]:
    """Nominal state and P0 from the alignment."""
    R_e_n = R_ecef_ned(init.lat_rad, init.lon_rad)
    r = lla_to_ecef(init.lat_rad, init.lon_rad, init.h_m)
    nom = Nominal(r=np.asarray(r, float), v=R_e_n @ init.vel_ned_mps, q=R_to_quat(R_e_n @ init.R_ned_b),
                  bg=np.array(init.gyro_bias_radps, float), ba=np.array(init.acc_bias_mps2, float), calib=calib)
    P = np.zeros((layout.n, layout.n))

    def ned_block(sig):
        return (R_e_n * np.asarray(sig, float) ** 2) @ R_e_n.T

    P[Err.POS, Err.POS] = ned_block(init.sigma_pos_ned_m)
    P[Err.VEL, Err.VEL] = ned_block(init.sigma_vel_ned_mps)
    cov_ba = [(Err.BA, np.diag(np.asarray(init.sigma_acc_bias_mps2, float) ** 2))]
    if layout.n_core == 27:
        # Gauss-Markov part at its steady state, the turn-on part carries the alignment's uncertainty
        cov_ba = [(Err.BA, np.eye(3) * noise.acc_bias_sigma_mps2**2), (Err.BA0, cov_ba[0][1])]
        P[Err.BG, Err.BG] = np.eye(3) * noise.gyro_bias_sigma_radps**2
        P[Err.BG0, Err.BG0] = np.diag(np.asarray(init.sigma_gyro_bias_radps, float) ** 2)
    else:
        P[Err.BG, Err.BG] = np.diag(np.asarray(init.sigma_gyro_bias_radps, float) ** 2)
    # attitude and the accelerometer bias(es) it absorbed at a static start: one joint prior (InitialState)
    P_att, _ = init.att_acc_bias_cov(sum(cov for _, cov in cov_ba))
    P[Err.ATT, Err.ATT] = R_e_n @ P_att @ R_e_n.T
    for blk, cov in cov_ba:
        P[blk, blk] = cov
        C_e = R_e_n @ init.att_acc_bias_cov(cov)[1]
        P[Err.ATT, blk], P[blk, Err.ATT] = C_e, C_e.T
    if layout.n_core >= 21:
        P[Err.SA, Err.SA] = np.eye(3) * noise.acc_sf_sigma**2
        P[Err.SG, Err.SG] = np.eye(3) * noise.gyro_sf_sigma**2
    cc = cfg.aiding.constraints
    if layout.lever is not None:
        P[layout.lever, layout.lever] = np.eye(3) * cfg.aiding.gnss.lever_arm_sigma_m**2
    if layout.mount is not None:
        # the alignment's mounting estimate (course offset) carries its own sigmas, never below the configured one
        sig_m = np.maximum(cc.mounting_sigma_deg, init.info.get("mounting_from_alignment", {}).get(
            "sigma_rpy_deg", [cc.mounting_sigma_deg] * 3))
        P[layout.mount, layout.mount] = np.diag(np.asarray(sig_m, float) * DEG) ** 2
    if layout.nhc_point is not None:
        P[layout.nhc_point, layout.nhc_point] = np.eye(3) * cc.nhc_point_sigma_m**2
    if layout.gnss_err is not None:
        P[layout.gnss_err, layout.gnss_err] = gnss_err_cov_ecef(cfg.aiding.gnss, init.lat_rad, init.lon_rad)
    return nom, P


def gnss_err_cov_ecef(gc, lat_rad: float, lon_rad: float) -> np.ndarray:
    """(3, 3) steady-state covariance Σ of the Gauss-Markov GNSS position error in ECEF [m²] at (lat, lon)
    (:func:`fgnav.models.gnss_error.gnss_gm_cov` with the local NED axes there)."""
    return gnss_gm_cov(gc, R_ecef_ned(lat_rad, lon_rad))


def _H_of(lin, layout: Layout, columns: dict[str, list[slice]] | None = None) -> np.ndarray:
    """H (m, n) of a linearised measurement: each Jacobian block added into its state columns
    (:meth:`fgnav.ins.error_model.Layout.columns`; ``columns``: those of the usual blocks, precomputed)."""
    H = np.zeros((lin.dim, layout.n))
    for block, J in lin.jac.items():
        sls = None if columns is None else columns.get(block)
        for sl in layout.columns(block) if sls is None else sls:
            H[:, sl] += J
    return H


class _HeightRef:
    """The height constraint's reference (module docstring): the IMU height [m] and its sigma [m] at the last epoch
    with an accepted GNSS position, from that epoch's ECEF position ``r`` (3,) [m] and position covariance ``P_pos``
    (3, 3) [m²]; converted when a height constraint first asks for it (:meth:`value`)."""

    def __init__(self, r: np.ndarray, P_pos: np.ndarray):
        self._r, self._P_pos, self._value = r, P_pos, None

    def value(self) -> tuple[float, float]:
        """(h [m], sigma_h [m]): the ellipsoidal height and the standard deviation along the local up axis."""
        if self._value is None:
            lat, lon, h = ecef_to_lla(self._r)
            up = -R_ecef_ned(lat, lon)[:, 2]
            self._value = (float(h), float(np.sqrt(up @ self._P_pos @ up)))
        return self._value


#: LAPACK's Cholesky factorisation and solve, as scipy.linalg.cho_factor / cho_solve call them (float64)
_POTRF, _POTRS = get_lapack_funcs(("potrf", "potrs"), (np.zeros((1, 1)),))


def _cho_solve_t(S_: np.ndarray, PHt: np.ndarray) -> np.ndarray:
    """K = PHt S⁻¹ (n, m) for the innovation covariance ``S_`` (m, m) and ``PHt`` = P Hᵀ (n, m): ``cho_solve(
    cho_factor(S_), PHt.T).T`` with the same LAPACK calls (dpotrf upper, dpotrs) without scipy's per-call checks
    (~60 µs an update); a non-finite input goes through scipy itself (its ValueError)."""
    if not (np.isfinite(S_).all() and np.isfinite(PHt).all()):
        return cho_solve(cho_factor(S_), PHt.T).T
    c, info = _POTRF(S_, lower=False, overwrite_a=False, clean=False)
    if info > 0:
        raise np.linalg.LinAlgError(f"{info}-th leading minor of the array is not positive definite")
    x, info = _POTRS(c, PHt.T, lower=False, overwrite_b=False)
    if info != 0:
        raise ValueError(f"illegal value in {-info}th argument of internal potrs")
    return x.T


def _kernel_par(cfg: Config, layout: Layout, noise) -> np.ndarray:
    """The kernel's scalar settings (:data:`fgnav.backends.ekf.kernel.N_PAR`,); the per-call flags (DO_PHI,
    STORE, REST) are set by :meth:`_Filter.propagate`."""
    ec = cfg.ekf
    par = np.zeros(kern.N_PAR)
    par[kern.PAR_N_CORE] = layout.n_core
    par[kern.PAR_TAU_B_S], par[kern.PAR_TAU_S_S] = noise.bias_tau_s, noise.sf_tau_s
    par[kern.PAR_COV_DT_S] = ec.cov_interval_s
    par[kern.PAR_CONING] = float(ec.coning_sculling)
    par[kern.PAR_SF_MODE] = 1.0 if ec.sf_regressor == "previous" else 0.0
    par[kern.PAR_SF_WINDOW_S], par[kern.PAR_SF_KAPPA] = ec.sf_regressor_window_s, ec.sf_regressor_min_snr
    par[kern.PAR_SF_NOISE:kern.PAR_SF_NOISE + 6] = np.r_[np.full(3, noise.acc_wn_mps2_rthz),
                                                    np.full(3, noise.gyro_wn_radps_rthz)]
    return par


# --------------------------------------------------------------------------------------------------------------
# the filter
# --------------------------------------------------------------------------------------------------------------

@dataclass
class _Record:
    """What the forward pass keeps per epoch."""

    t: list = field(default_factory=list)
    r: list = field(default_factory=list)
    v: list = field(default_factory=list)
    q: list = field(default_factory=list)
    Pb: list = field(default_factory=list)     # (9, 9) pos/vel/att block after the update
    # RTS only
    nom: list = field(default_factory=list)
    P_pred: list = field(default_factory=list)
    P_upd: list = field(default_factory=list)
    Phi: list = field(default_factory=list)
    dx: list = field(default_factory=list)


class _Filter:
    def __init__(self, dataset: Dataset, cfg: Config, init: InitialState, rts: bool, arrays: tuple | None = None):
        """``arrays``: :func:`fgnav.models.stream.imu_arrays` of ``dataset`` if the caller has them already."""
        self.cfg = cfg
        ec, gc, cc = cfg.ekf, cfg.aiding.gnss, cfg.aiding.constraints
        self.noise = to_si(cfg.imu)
        calib, self.calib_info = initial_calib(dataset, cfg, init)
        self.layout = Layout.build(ec.n_states, gc.estimate_lever_arm, cc.estimate_mounting, cc.estimate_nhc_point,
                                   gm_mode(gc) != "off")
        self.nom, self.P = _initial(init, calib, cfg, self.layout, self.noise)
        #: the state columns of every measurement-model Jacobian block (_H_of)
        self._columns = {b: self.layout.columns(b) for b in ("pos", "vel", "att", "bg", "lever", "mount", "nhc_point",
                                                              "gnss_err")}
        self.qc = qc_diagonal(self.layout, self.noise)
        # the IMU part of Q, scaled by the adaptive noise scale (fgnav.aiding.noise_scale)
        self.qc_imu = np.zeros(self.layout.n, bool)
        self.qc_imu[: self.layout.n_core] = self.qc[: self.layout.n_core] > 0
        self._fix_prev = None      # (t, post-fit residual, R) of the last GNSS position epoch
        for sl in (self.layout.lever, self.layout.mount, self.layout.nhc_point):
            if sl is not None:
                self.qc[sl] = ec.calib_random_walk**2
        # at rest (ekf.zaru_hold_attitude) the attitude is propagated with the known Earth rate: no gyro noise
        self.qc_rest = self.qc.copy()
        self.qc_rest[Err.ATT] = 0.0
        # time-correlated GNSS error: Σ (ECEF) and τ, propagated exactly after the INS kernel (propagate_gnss_err)
        # (mode "reported": Σ_k from each fix, fgnav.models.gnss_error.GmVarianceTrack; gm_cov is then the
        # placeholder prior held until the first fix)
        self.gm_cov = (gnss_err_cov_ecef(gc, init.lat_rad, init.lon_rad) if self.layout.gnss_err is not None
                       else None)
        self.gm_track = self._new_gm_track()
        self.rts = rts
        # for the ZARU's window-mean gyro rate
        self.imu_t, self.imu_w, _ = imu_arrays(dataset) if arrays is None else arrays
        self.prev_dth = np.zeros(3)
        self.prev_dv = np.zeros(3)
        self.w_ib_b = np.zeros(3)
        # scale-factor regressor (kernel._sf_regressor_add): [f, ω] of the last completed window, accumulator
        self.sf_reg = np.zeros(6)
        self.sf_acc = np.zeros(7)
        self.hold_t = None        # time of the last ZARU epoch (ekf.zaru_hold_attitude: rest_segment)
        self.kernel_par = _kernel_par(cfg, self.layout, self.noise)
        self.policy = AidingPolicy(cfg.aiding.policy, init.t_s)   # gate, re-admission, robust weights, counters
        self.noise_scale = self.policy.noise_scale                 # the adaptive IMU noise (fgnav.aiding)
        self.counts = self.policy.counts
        self.innov: list = []
        self.rec = _Record()
        self.last_h = None
        self.invalid: list = []            # (t_from, t_to] intervals of output known to be wrong
        self.inflations: list = []         # λ of every re-admission's covariance inflation (inflate_to_match)

    def count(self, key: str) -> None:
        self.policy.count(key)

    def warm_up(self, store=None) -> None:
        """Compile (or load from numba's disk cache) the propagation kernel with the argument types of
        :meth:`propagate` (with and without ``store``), on copies: the filter's state is not touched."""
        nom, cp = self.nom, np.copy
        dummy2 = np.zeros((1, 3))
        stores = [(np.zeros(1), dummy2, dummy2, np.zeros((1, 4)), np.zeros((1, 3, 3, 3), np.float32))]
        if store is not None:
            stores.append(tuple(a[:1].copy() for a in store))
        seg = (np.full(1, 1e-3), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1, np.int64), np.zeros(1))
        for out in stores:
            par = self.kernel_par.copy()
            par[kern.PAR_STORE] = float(out is not stores[0])
            _propagate((cp(nom.r), cp(nom.v), cp(nom.q), nom.bg + nom.bg0, nom.ba + nom.ba0, cp(nom.sg), cp(nom.sa)),
                       self.P.copy(), self.qc.copy(), par, seg,
                       (cp(self.prev_dth), cp(self.prev_dv), cp(self.w_ib_b), cp(self.sf_reg), cp(self.sf_acc)),
                       np.eye(self.layout.n) if self.rts else np.zeros((1, 1)), out)

    def propagate(self, seg, store=None, rest: bool = False) -> np.ndarray | None:
        """Mechanize segment ``seg`` and propagate P (and the segment's Φ for the RTS); ``rest``: the segment is a
        standstill between two ZARU epochs (:meth:`rest_segment`), propagated with the known Earth rate.
        ``store``: the ``ekf.output = "imu"`` arrays (t, r, v, q, P_blocks) the sub-steps are written to, or None."""
        if seg.n == 0:
            return None
        nom = self.nom
        Phi_seg = np.eye(self.layout.n) if self.rts else np.zeros((1, 1))
        par = self.kernel_par
        par[kern.PAR_DO_PHI], par[kern.PAR_REST] = float(self.rts), float(rest)
        par[kern.PAR_STORE] = float(store is not None)
        if store is None:
            dummy2 = np.zeros((1, 3))
            store = (np.zeros(1), dummy2, dummy2, np.zeros((1, 4)), np.zeros((1, 3, 3, 3), np.float32))
        _propagate((nom.r, nom.v, nom.q, nom.bg + nom.bg0, nom.ba + nom.ba0, nom.sg, nom.sa), self.P,
                   self.qc_rest if rest else self.qc, par, (seg.dt_s, seg.gyro_radps, seg.acc_mps2, seg.rows, seg.t_s),
                   (self.prev_dth, self.prev_dv, self.w_ib_b, self.sf_reg, self.sf_acc), Phi_seg, tuple(store))
        if rest:
            # residual turn of the stop: the graph's zero-rotation between-factor sigma, zaru_sigma · Δt per axis
            self.P[Err.ATT, Err.ATT] += np.eye(3) * (self.cfg.aiding.constraints.zaru_sigma_radps
                                                     * float(seg.dt_s.sum())) ** 2
            self.count("zaru_rest_propagated")
        if self.gm_cov is not None:
            self.propagate_gnss_err(float(seg.dt_s.sum()), Phi_seg)
        return Phi_seg if self.rts else None

    def _new_gm_track(self) -> GmVarianceTrack | None:
        """The Gauss-Markov prior-variance track (ECEF): stationary at Σ (mode "fixed"), started by the first fix
        (mode "reported"), or None."""
        if self.gm_cov is None:
            return None
        tau = self.cfg.aiding.gnss.correlated_tau_s
        return GmVarianceTrack(tau, self.gm_cov if gm_mode(self.cfg.aiding.gnss) == "fixed" else None)

    def propagate_gnss_err(self, dt_s: float, Phi_seg: np.ndarray) -> None:
        """Exact first-order Gauss-Markov propagation of the GNSS-error block over ``dt_s`` (Groves 2013 eq. 3.59
        / 3.60): g ← φ g, Φ_g = φ I, Q_g = (1 − φ²) Σ, φ = exp(−Δt/τ), Σ the steady state held since the last
        fix (:meth:`fgnav.models.gnss_error.GmVarianceTrack.relax`; before the first fix of mode "reported" the
        placeholder ``gm_cov``). The INS kernel left the block constant (F and Q zero there, no coupling), so
        scaling its rows and columns of P by φ and adding Q_g completes Φ P Φᵀ + Q exactly; the block of the
        segment's Φ (RTS) is scaled likewise."""
        sl = self.layout.gnss_err
        phi, Q = self.gm_track.relax(dt_s)
        if not self.gm_track.started:
            Q = (1.0 - phi**2) * self.gm_cov
        c = self.nom.calib
        c.gnss_err_w_m = c.gnss_err_w_m * phi
        self.P[sl, :] *= phi
        self.P[:, sl] *= phi
        self.P[sl, sl] += Q
        if self.rts:
            Phi_seg[sl, sl] *= phi

    def gnss_err_at_fix(self, measurements, Phi: np.ndarray | None) -> np.ndarray | None:
        """Mode "reported", at an epoch with a GNSS position fix (before its update): the fix's Σ_k = f R_k
        (:meth:`fgnav.models.measurements.GnssPosMeas.gm_cov_w`) raises the error block by Q⁺ = [Σ_k − M]₊
        (:meth:`fgnav.models.gnss_error.GmVarianceTrack.at_fix`), part of this epoch's process noise (so the RTS's
        P_pred holds it). The first fix of a chain (start, or after a re-alignment that reset the block) starts
        the error at its marginal: ĝ = 0, block = Σ_k, no cross-covariance, and no smoothing back through it
        (its Φ block 0; before it the block was an unobserved placeholder). Returns the epoch's Φ."""
        if self.gm_track is None or gm_mode(self.cfg.aiding.gnss) != "reported":
            return Phi
        fix = next((m for m in measurements if m.kind == "gnss_pos"), None)
        if fix is None:
            return Phi
        sl = self.layout.gnss_err
        first = not self.gm_track.started
        Qp = self.gm_track.at_fix(fix.gm_cov_w(ECEF))
        if not first:
            self.P[sl, sl] += Qp
            return Phi
        self.P[sl, :] = 0.0
        self.P[:, sl] = 0.0
        self.P[sl, sl] = Qp
        self.nom.calib.gnss_err_w_m = np.zeros(3)
        if self.rts:
            Phi = np.eye(self.layout.n) if Phi is None else Phi
            Phi[sl, sl] = 0.0
        return Phi

    def nav_point(self) -> NavPoint:
        R = self.nom.R_e_b
        return NavPoint(self.nom.r, self.nom.v, R, self.w_ib_b - R.T @ OMEGA_IE_E)

    def update(self, t: float, measurements) -> np.ndarray:
        cc = self.cfg.aiding.constraints
        speed = float(np.linalg.norm(self.nom.v))
        hold = self._zaru_epoch(measurements, speed)
        nav = self.nav_point()
        rows_H, rows_y, rows_R = [], [], []
        zupt_used = False
        rest_ok = {"zupt": False, "zaru": False}   # this epoch's IMU-still ZUPT and ZARU passed the gate
        gnss_pos_ok = False
        fix_now = None
        ordered = sorted(measurements, key=lambda m: isinstance(m, NhcMeas))  # ZUPT decisions before NHC
        if cc.zaru and any(self._imu_still_zupt(m) for m in ordered):
            z = self.zaru(t)
            if z is not None:
                ordered.insert(next(i for i, m in enumerate(ordered) if self._imu_still_zupt(m)) + 1, z)
        for m in ordered:
            skip = constraint_skip(m, speed, zupt_used, cc)
            if skip is not None:
                self.count(f"{counter_key(m.kind, getattr(m, 'source', None))}_{skip}")
                continue
            if isinstance(m, HeightMeas):
                if self.last_h is None:
                    self.count("height_no_reference")
                    continue
                m = m.with_value(*self.last_h.value())
            check_registered(m)      # UnregisteredMeasurementError: never silently ignored
            lin = m.linearize(nav, self.nom.calib, ECEF)
            H = _H_of(lin, self.layout, self._columns)
            S_ = H @ self.P @ H.T + lin.cov
            y = lin.residual
            sig = np.sqrt(np.diag(S_))
            z = y / sig
            try:
                nis = float(y @ np.linalg.solve(S_, y))
            except np.linalg.LinAlgError:
                nis = np.inf
            if m.kind in READMIT_KINDS:
                if m.kind == "gnss_pos":
                    fix_now = (t, H, y, lin.cov)
                if self.noise_scale.observe(t, m.kind, z, nis, lin.dim,
                                            interval_nis(self._fix_prev, t, y, lin.cov) if m.kind == "gnss_pos" else None):
                    self._scale_imu_noise()
            d = self.policy.decide(m.kind, nis, lin.dim, t, counter_key(m.kind, getattr(m, "source", None)),
                                   innovation=(y, lin.cov))
            cov = lin.cov
            if d.readmitted:
                # the state, not the fixes, is wrong: inflate the navigation covariance until the innovation is
                # plausible (inflate_to_match), then use the measurement
                explained = self.inflate_to_match(H, y, lin.cov, m.kind, lin.dim)
                self.policy.book_reset(t, self.invalid, explained)
            elif d.weight < 1.0:
                cov = cov / d.weight      # one IRLS step of the M-estimator: R̃ = R / w(‖ν‖_S) (module docstring)
            accepted = d.accepted
            if accepted:
                rows_H.append(H)
                rows_y.append(y)
                rows_R.append(cov)
                if m.kind == "zupt":
                    zupt_used = True
                if self._imu_still_zupt(m) or isinstance(m, ZaruMeas):
                    rest_ok["zaru" if isinstance(m, ZaruMeas) else "zupt"] = True
                if m.kind == "gnss_pos":
                    gnss_pos_ok = True
            for i, (yi, si, zi) in enumerate(zip(y.tolist(), sig.tolist(), z.tolist())):
                self.innov.append((t, m.kind, i, yi, si, zi, accepted, nis))
        dx = self._joseph_update(rows_H, rows_y, rows_R) if rows_H else np.zeros(self.layout.n)
        if fix_now is not None:        # post-fit residual of the fix, for the next fix's interval test
            self._fix_prev = (fix_now[0], fix_now[2] - fix_now[1] @ dx, fix_now[3])
        # a rest segment may follow only an epoch whose standstill the gate confirmed: a detector-flagged "still"
        # window whose ZUPT/ZARU the gate rejected is a vehicle creeping smoothly, not at rest
        self.hold_t = t if hold and rest_ok["zupt"] and rest_ok["zaru"] else None
        if gnss_pos_ok:
            self.last_h = _HeightRef(self.nom.r.copy(), self.P[Err.POS, Err.POS].copy())
        return dx

    def _scale_imu_noise(self) -> None:
        """Q's IMU entries (white noise and bias/scale-factor random walks) × the adaptive scale; the rest
        (installation random walks, the rest-segment attitude) unchanged."""
        f = np.where(self.qc_imu, self.noise_scale.scale, 1.0)
        base = qc_diagonal(self.layout, self.noise)
        self.qc = np.where(self.qc_imu, base * f, self.qc)
        self.qc_rest = np.where(self.qc_imu, base * f, self.qc_rest)
        self.qc_rest[Err.ATT] = 0.0
        self.count("imu_noise_rescaled")

    def inflate_to_match(self, H: np.ndarray, y: np.ndarray, R: np.ndarray, kind: str, dim: int) -> bool:
        """Adaptive covariance inflation at a re-admission (Groves 2013 §17.3.2, covariance scaling on an
        innovation sequence the filter's P cannot explain): the position / velocity / attitude block (9 states)
        and its cross-covariances are scaled, P ← D P D with D = diag(√λ I₉, I), the smallest λ in
        [1, INFLATE_MAX] for which the normalised innovation squared νᵀ (H P Hᵀ + R)⁻¹ ν equals its expectation
        ``dim`` (bisection in log λ; PSD-preserving: the tilt and heading errors that made the position drift are
        opened as well, not only the measured block). If no λ up to INFLATE_MAX explains ν the state is
        inconsistent: P is scaled by INFLATE_MAX and the measured block gets ν² on its diagonal so that the fix
        is followed, and False is returned (a divergence: :meth:`fgnav.aiding.AidingPolicy.book_reset`).
        ``H`` (m, n), ``y`` (m,), ``R`` (m, m); λ is kept in :attr:`inflations` (``<kind>_inflated``)."""
        n9 = 9        # Err.POS, Err.VEL, Err.ATT

        def nis(lam: float) -> float:
            D = H.copy()
            D[:, :n9] *= np.sqrt(lam)
            try:
                return float(y @ np.linalg.solve(D @ self.P @ D.T + R, y))
            except np.linalg.LinAlgError:
                return np.inf

        lo, hi = 1.0, INFLATE_MAX
        explained = nis(hi) <= dim
        if explained:
            for _ in range(40):
                mid = float(np.sqrt(lo * hi))
                lo, hi = (mid, hi) if nis(mid) > dim else (lo, mid)
        d = np.ones(self.layout.n)
        d[:n9] = np.sqrt(hi)
        self.P = self.P * np.outer(d, d)
        if not explained:
            blk = Err.POS if kind == "gnss_pos" else Err.VEL
            self.P[blk, blk] += np.diag(y**2)
            self.count(f"{kind}_inflation_unexplained")
        self.count(f"{kind}_inflated")
        self.inflations.append(hi)
        return explained

    def _joseph_update(self, rows_H: list, rows_y: list, rows_R: list) -> np.ndarray:
        """One Kalman update with the stacked accepted rows (H (m, n), y (m,), R block-diagonal), Joseph form
        P = (I−KH) P (I−KH)ᵀ + K R Kᵀ symmetrised, and the feedback of dx = K y; returns dx (n,)."""
        H = np.concatenate(rows_H, axis=0)
        y = np.concatenate(rows_y)
        Rm = np.zeros((y.size, y.size))
        k = 0
        for Rb in rows_R:
            d = Rb.shape[0]
            Rm[k:k + d, k:k + d] = Rb
            k += d
        P = self.P
        PHt = P @ H.T
        S_ = H @ PHt + Rm
        K = _cho_solve_t(S_, PHt)
        dx = K @ y
        IKH = np.eye(self.layout.n) - K @ H
        P = IKH @ P @ IKH.T + K @ Rm @ K.T      # Joseph form
        self.P = 0.5 * (P + P.T)
        self.nom.apply(dx, self.layout)
        return dx

    def _imu_still_zupt(self, m) -> bool:
        """A ZUPT at which the IMU stillness detector flags a standstill (source ``imu_still``, or ``gnss_speed``
        with ``zupt_gnss_requires_imu_still``)."""
        cc = self.cfg.aiding.constraints
        return isinstance(m, ZuptMeas) and (m.source == "imu_still"
                                            or (m.source == "gnss_speed" and cc.zupt_gnss_requires_imu_still))

    def _zaru_epoch(self, measurements, speed: float) -> bool:
        """``ekf.zaru_hold_attitude``: whether this epoch is a ZARU epoch (an IMU-still ZUPT under the speed rule);
        the segment to the next epoch may then be a rest segment (:meth:`rest_segment`)."""
        cc = self.cfg.aiding.constraints
        return bool(cc.zaru and self.cfg.ekf.zaru_hold_attitude and speed <= cc.zupt_imu_max_speed_mps
                    and any(self._imu_still_zupt(m) for m in measurements))

    def rest_segment(self, t: float, measurements, seg, still: np.ndarray) -> bool:
        """``ekf.zaru_hold_attitude``: the segment (t_prev, t] is a standstill to be propagated with the known body
        rate (:func:`_propagate` ``rest``) — the previous epoch was a ZARU epoch at most ZARU_HOLD_GAP_S ago, this
        one is too (speed rule at the speed of the state before the segment), and the stillness detector flags
        every IMU row of the segment.

        At rest the body does not turn relative to the Earth, ω_ib^b = R_b_e ω_ie^e (Groves 2013 §15.3.3, the
        ZARU's own premise), so the attitude is propagated with that rate instead of the measured one: the gyro
        noise and bias of a stop (a phone gyro's 0.01 rad/s/√Hz turns the heading by 4.4 deg per minute) are not
        integrated, the attitude error obeys δθ̇ = −Ω_ie δθ with no gyro-error coupling, and its process noise is
        the graph's zero-rotation factor's (zaru_sigma · Δt). The stored Φ and P⁻ are those of this model, so the
        RTS pass smooths the trajectory the filter actually propagated."""
        if (self.hold_t is None or t - self.hold_t > ZARU_HOLD_GAP_S or seg.n == 0
                or not bool(still[seg.rows].all())):
            return False
        return self._zaru_epoch(measurements, float(np.linalg.norm(self.nom.v)))

    def zaru(self, t: float) -> ZaruMeas | None:
        """Zero angular-rate update at ``t`` from the still window (t − zupt_window_s, t] the detector flagged.

        Measurement: the window-mean gyro rate corrected by the current bias and scale-factor estimates
        (mechanization step 1); sigma² = zaru_sigma² + m N_g² / T (N_g the gyro white-noise density, T the window
        length, m = max(1, T · aiding.constraints.rate_hz) the number of consecutive windows each sample falls in:
        overlapping windows share their noise, and m keeps the information of a stop the same as non-overlapping
        windows would give). It observes the gyro biases; the correlation of its noise with the attitude error the same
        gyro noise caused is neglected (Groves 2013 §15.3.3), so it does not take back the turn integrated from gyro
        noise during a stop (the graph's zero-rotation between-factor does).
        """
        cc, nom = self.cfg.aiding.constraints, self.nom
        a = max(int(np.searchsorted(self.imu_t, t - cc.zupt_window_s + T_EPS_S, side="left")), 1)
        b = int(np.searchsorted(self.imu_t, t + T_EPS_S, side="right"))
        if b <= a:
            return None
        dt = self.imu_t[a:b] - self.imu_t[a - 1:b - 1]
        T = float(dt.sum())
        # row-major rows (the IMU may be a column-major view of the frame): the sum's order is that of the rows
        w = (np.ascontiguousarray(self.imu_w[a:b]) * dt[:, None]).sum(axis=0) / T
        w = (w - (nom.bg + nom.bg0)) / (1.0 + nom.sg)
        overlap = max(1.0, T * cc.rate_hz)
        return ZaruMeas(t, w, float(np.sqrt(cc.zaru_sigma_radps**2 + overlap * self.noise.gyro_wn_radps_rthz**2 / T)))

    def inflate_for_gap(self, gap_s: float) -> None:
        """Covariance growth for an IMU gap of ``gap_s`` bridged by a held sample or filled by interpolation
        (:func:`fgnav.aiding.policy.bridge_growth`)."""
        eye = np.eye(3)
        var_pos, var_vel, var_att = bridge_growth(gap_s)
        self.P[Err.POS, Err.POS] += eye * var_pos
        self.P[Err.VEL, Err.VEL] += eye * var_vel
        self.P[Err.ATT, Err.ATT] += eye * var_att
        self.count("imu_gap_bridged")

    def divergence(self) -> str | None:
        """Why the filter must be re-initialised (module docstring), or None."""
        nom, P = self.nom, self.P
        if not (np.isfinite(P).all() and np.isfinite(nom.r).all() and np.isfinite(nom.v).all()
                and np.isfinite(nom.q).all()):
            return "NaN/inf in the state or its covariance"
        d = P.diagonal()
        if (d < 0).any():
            return "negative variance in the covariance"
        return divergence_reason(True, d[Err.POS], d[Err.VEL], self.policy.lockout_cause())

    def restart(self, init: InitialState, after_gap: bool = False) -> bool:
        """Re-initialise from a new alignment at the filter's current time (calibration states kept).

        If the filter's attitude agrees with the new alignment within ``REALIGN_KEEP_ATT_DEG`` the attitude, the
        IMU error states and their covariance are kept (a converged attitude is better than a kinematic one).
        After an IMU gap (``after_gap``) the filter's attitude was bridged with a held sample: its error bound is
        ``BRIDGE_RATE_RADPS`` × gap (0.2 rad per second of gap), so its agreement with the alignment is chance and
        its pre-gap covariance is no measure of it (a 10 s gap once kept a heading 25–33° wrong reporting 2.9°):
        the new alignment's attitude and sigmas are taken. Returns True if the attitude was kept.
        """
        nom, P = _initial(init, self.nom.calib, self.cfg, self.layout, self.noise)
        d_att = R_to_quat(nom.R_e_b.T @ self.nom.R_e_b)
        angle = 2.0 * np.arccos(np.clip(abs(d_att[0]), 0.0, 1.0)) if np.all(np.isfinite(d_att)) else np.inf
        keep = bool(angle < REALIGN_KEEP_ATT_DEG * DEG and np.all(np.isfinite(self.P)) and not after_gap)
        if keep:
            nom = replace_dc(self.nom.copy(), r=nom.r, v=nom.v)
            rest = slice(Err.ATT.start, self.layout.n)
            P[rest, rest] = self.P[rest, rest]
        elif self.gm_track is not None:
            self.gm_track = self._new_gm_track()      # the error block is back at its prior
        self.nom, self.P = nom, P
        self.prev_dth = np.zeros(3)
        self.prev_dv = np.zeros(3)
        self.w_ib_b = np.zeros(3)
        self.sf_reg = np.zeros(6)
        self.sf_acc = np.zeros(7)
        self.hold_t = None
        self.last_h = None
        self.policy.restart(init.t_s)
        return keep

    def record(self, t: float, P_pred=None, Phi=None, dx=None) -> None:
        rec = self.rec
        rec.t.append(t)
        rec.r.append(self.nom.r.copy())
        rec.v.append(self.nom.v.copy())
        rec.q.append(self.nom.q.copy())
        rec.Pb.append(self.P[:9, :9].copy())
        if self.rts:
            rec.nom.append(self.nom.copy())
            rec.P_pred.append(P_pred)
            rec.P_upd.append(self.P.copy())
            rec.Phi.append(Phi)
            rec.dx.append(dx)


