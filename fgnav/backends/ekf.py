"""The ``ekf`` backend: the thesis's loosely-coupled e-frame error-state EKF with feedback, and ``ekf-rts``.

Per epoch of :func:`fgnav.models.stream.iter_epochs`:

1. propagate: e-frame mechanization (:mod:`fgnav.ins.mechanization`) of every IMU sub-step of the segment, and the
   covariance with Φ and Q_k of :mod:`fgnav.ins.error_model` (one numba loop per segment);
2. update: each measurement of the epoch is linearised with the shared models (:mod:`fgnav.models.measurements`,
   world = ECEF), gated on its own normalised innovation squared against the chi-square quantile of
   ``aiding.gnss.gate_probability`` (rejections are counted per kind in ``info["rejected_counts"]``; after
   ``ekf.gate_reset_after`` consecutive rejections of a GNSS kind the measured states' covariance is inflated by
   the squared innovation and the fix is used), and the accepted rows are applied in one Joseph-form update
   (P = (I−KH) P (I−KH)ᵀ + K R Kᵀ, symmetrised). Robust GNSS handling inside the gate: with
   ``aiding.gnss.robust_kernel`` = ``huber`` or ``cauchy`` (width ``aiding.gnss.robust_k``) a GNSS position or
   velocity update that passed the gate has its noise inflated, R̃ = R / w(‖ν‖_S) with ‖ν‖_S = √(νᵀ S⁻¹ ν) and w
   the kernel's weight (:func:`robust_weight`) — one iteratively-reweighted-least-squares step of the M-estimator
   (Huber 1981 ch. 7; the innovation-weighted robust Kalman update of Karlgaard & Schaub 2007, J. Guid. Control
   Dyn. 30(4), with the weight taken once at the predicted state), the same kernel and width as the graph's GNSS
   factors. Down-weighted updates are counted as ``<kind>_downweighted`` in ``info["update_counts"]`` and in
   ``info["downweighted_counts"]``; the innovations table keeps the unweighted S. The gate-run reset update is not
   down-weighted;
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
``aiding.constraints.estimate_mounting`` / ``estimate_nhc_point`` add mounting-angle / NHC-point states and, since
these are observable only through the NHC, apply the NHC at every constraint slot (``info["nhc_forced_for_
calibration"]``) whatever the policy; with ``ekf.installation_calibration = "pass"`` a first pass does that over the
whole drive and the second pass keeps the configured policy with the calibrated values fixed
(``info["installation_calibration_pass"]``). What was estimated is listed in ``info["estimated_installation"]``.

Time-correlated GNSS error (``aiding.gnss.correlated_error``): three more states (``Layout.gnss_err``, world frame),
the first-order Gauss-Markov error of the fixes with steady-state sigma ``correlated_sigma_h_m`` / ``_v_m`` and
correlation time ``correlated_tau_s``; GNSS position h = p + R l + g (the reported covariance is the white part).
Propagated exactly after every segment (:meth:`_Filter.propagate_gnss_err`), smoothed by the RTS like every state;
the final estimate is ``info["gnss_err_final_ned_m"]``.

Output: one row per epoch (the GNSS fixes, and the constraint grid where there is no fix, e.g. in outages) or,
with ``ekf.output = "imu"``, one per IMU sample; sigmas from P (attitude sigmas through the Euler-angle Jacobian);
``Solution.innovations`` holds every linearised measurement (innovation, its sigma, normalised value, NIS, accepted).

Faults while running (issue 8). IMU values are checked first (:func:`fgnav.schema.check_imu_for_run`: non-finite
values are an :class:`InputError` naming the column and row, gaps longer than ``schema.IMU_BRIDGE_MAX_S`` an
:class:`InputWarning`). Such a gap is bridged with the next row's mean rate and the covariance grows by the bridge's
error bound (``BRIDGE_ACC_MPS2``, ``BRIDGE_RATE_RADPS``); a bridged step longer than ``REINIT_GAP_S`` is handled
as a divergence. Divergence = NaN/inf in the state or covariance, a covariance blow-up (position σ >
``DIVERGED_POS_SIGMA_M`` or velocity σ > ``DIVERGED_VEL_SIGMA_MPS``), or a second gate-run reset (above) within
``DIVERGENCE_WINDOW_S`` of the first (the reset onto the fixes did not hold: the attitude is wrong too). On a
divergence the filter warns (:class:`DivergenceWarning`), counts it (``info["reinitialisations"]``, details in
``info["divergences"]``) and re-aligns with :func:`fgnav.ins.alignment.align` on the data after the detection only
(the corrupted IMU data never enter the new alignment); epochs before the new alignment time produce no output. If
the filter's own attitude, propagated to that time, agrees with the new alignment within ``REALIGN_KEEP_ATT_DEG``,
only position and velocity are re-initialised. The RTS pass does not smooth across a re-initialisation or a
gate-run reset (Φ = 0 at the boundary). Output rows from the last GNSS fix that passed the gate before a gate-run reset or a divergence up
to that event are marked ``valid = False`` (the state was wrong there and its sigmas did not know it).

``run_rts`` runs the filter storing, per epoch, the predicted and updated covariances, the segment transition
matrix Φ_seg and the applied correction, then a Rauch–Tung–Striebel backward pass in error-state form:
e_k = A_k (c_{k+1} + e_{k+1}), A_k = P⁺_k Φ_segᵀ (P⁻_{k+1})⁻¹, P^s_k = P⁺_k + A_k (P^s_{k+1} − P⁻_{k+1}) A_kᵀ,
smoothed state = filtered nominal ⊕ e_k. Smoothed output is at the epochs.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field
from dataclasses import replace as replace_dc

import numpy as np
import pandas as pd
from numba import njit
from scipy.linalg import cho_factor, cho_solve
from scipy.stats import chi2

from .. import runctl
from .. import schema as S
from ..config import Config, ConfigError
from ..constants import DEG, OMEGA_IE_RADPS
from ..frames import R_ecef_ned, R_ned_ecef, ecef_to_lla, lla_to_ecef
from ..ins.alignment import align, realign_after
from ..ins.error_model import Err, Layout, fill_F, propagate_cov, qc_diagonal
from ..ins.mechanization import correct_increments, mech_step, mech_workspace, quat_to_R_nb
from ..ins.noise import DEG_PER_H, MG, to_si
from ..models.installation import initial_calib
from ..models.gnss_error import gm_phi, gnss_gm_cov
from ..models.measurements import Calib, HeightMeas, NavPoint, NhcMeas, ZaruMeas, ZuptMeas
from ..models.stillness import detect_stillness
from ..models.stream import T_EPS_S, imu_arrays, imu_segment, iter_epochs
from ..models.world import ECEF
from ..rotations import R_to_euler, R_to_quat, exp_so3, quat_from_rotvec, quat_mul, quat_to_R
from ..types import Dataset, InitialState, Solution
from ..aiding.policy import (DIVERGED_POS_SIGMA_M, DIVERGED_VEL_SIGMA_MPS, DIVERGENCE_WINDOW_S,  # noqa: F401
                             MIN_ROBUST_WEIGHT, REINIT_GAP_S, DivergenceWarning, book_gate_reset, robust_weight)

OMEGA_IE_E = np.array([0.0, 0.0, OMEGA_IE_RADPS])
#: the error of bridging an IMU gap with a held sample is bounded by the change of the vehicle's acceleration and
#: turn rate over the gap (car: about 2 m/s² and 0.2 rad/s, a 90 deg turn in 8 s): P grows by (a g)² in velocity,
#: (½ a g²)² in position and (ω g)² in attitude
BRIDGE_ACC_MPS2 = 2.0
BRIDGE_RATE_RADPS = 0.2
#: at a re-initialisation the filter keeps its own attitude if it is within this of the new alignment's [deg]
REALIGN_KEEP_ATT_DEG = 3.0
#: ekf.zaru_hold_attitude: a segment is a rest segment only if the previous ZARU epoch lies this close [s]: the
#: constraint epochs are 1 s apart (aiding.constraints.rate_hz); a longer gap means an epoch without a stillness
#: decision in between (a dropped constraint epoch or a GNSS-only epoch), over which rest is not known
ZARU_HOLD_GAP_S = 3.0


# --------------------------------------------------------------------------------------------------------------
# numba propagation kernel
# --------------------------------------------------------------------------------------------------------------

@njit(cache=True)
def _sf_regressor_add(sf_reg, sf_acc, dv, dth, dt, window_s, noise, kappa):
    """Accumulate one sample's corrected increments ``dv``, ``dth`` (3,) [m/s], [rad] into ``sf_acc`` (7,); when
    the window of ``window_s`` is complete, ``sf_reg`` (6,) ← its mean [f, ω] with every axis whose mean lies within
    ``kappa`` noise sigmas of zero set to 0 (sigma of a window mean = N / √T, ``noise`` (6,) the white-noise
    densities [acc, gyro] in unit/√Hz) and the accumulator is cleared.

    Why (errors in variables): the mechanized rate error is δb + ω δs + w, so the scale-factor column of F must be
    the TRUE rate ω. The measured rate ω + w carries the same noise w that drives the attitude error, and a fit of
    that error on its own noise explains noise by scale factor: the estimate is pulled towards +σ²/(ω² + σ²),
    19-33 % on a phone's x/y gyros (hguide-motox / nagoya-motox seed 1, 21 states, end of drive), whose rates in a car
    are mostly below the per-sample noise (0.05 rad/s); with the previous-window regressor ≤ 2.4 %. A regressor
    from an earlier window is independent of the noise now being integrated; axes without a significant mean
    carry no scale-factor information, only noise, and are zeroed (as the graph's ``sf_regressor_min_snr``).
    """
    for i in range(3):
        sf_acc[i] += dv[i]
        sf_acc[3 + i] += dth[i]
    sf_acc[6] += dt
    if sf_acc[6] >= window_s:
        T = sf_acc[6]
        for i in range(6):
            mean = sf_acc[i] / T
            sf_reg[i] = mean if abs(mean) > kappa * noise[i] / np.sqrt(T) else 0.0
            sf_acc[i] = 0.0
        sf_acc[6] = 0.0


@njit(cache=True)
def _propagate(r, v, q, bg, ba, sg, sa, P, n_core, tau_b, tau_s, qc, dts, gyro, acc, rows, cov_dt, coning,
               prev_dth, prev_dv, w_last, do_phi, Phi_seg, store, out_t, t_sub, out_r, out_v, out_q, out_P,
               sf_reg, sf_acc, sf_mode, sf_window_s, sf_noise, sf_kappa, rest):
    """Mechanize the segment's sub-steps and propagate P (module docstring). Arrays are updated in place.

    ``rest`` (``ekf.zaru_hold_attitude`` at a standstill, :meth:`_Filter.rest_segment`): the body rate is the
    known Earth rate, ω_ib^b = R_b_e ω_ie^e (Groves 2013 §15.3.3), instead of the measured gyro rate, so the
    attitude is constant in the e-frame and its error obeys δθ̇ = −Ω_ie δθ (the gyro-error columns of the
    attitude rows of F are zero; the caller passes ``qc`` without gyro white noise on the attitude).

    w_last receives the corrected angular rate ω_ib^b of the last sub-step; with ``store`` the state after each
    sub-step is written to row ``rows[k]`` of the out arrays (and the pos/vel/att covariance blocks to ``out_P``).
    Scale-factor regressor (columns SA, SG of F; :func:`_sf_regressor_add`): ``sf_mode`` 0 = the covariance step's
    own mean specific force / rate; 1 = ``sf_reg`` (6,) [f (3), ω (3)], the thresholded mean of the last completed
    window of ``sf_window_s``, accumulated in ``sf_acc`` (7,) [Σ Δv, Σ Δθ, Σ Δt] across segments.
    """
    n = P.shape[0]
    R, t4a, t4b, fe, dth, dv = mech_workspace()
    F = np.zeros((n, n))
    Phi = np.empty((n, n))
    s_fe = np.zeros(3)
    s_dv = np.zeros(3)
    s_dth = np.zeros(3)
    acc_dt = 0.0
    n_acc = 0
    m = dts.size
    for k in range(m):
        dt = dts[k]
        correct_increments(gyro[k], acc[k], dt, bg, ba, sg, sa, prev_dth, prev_dv, coning, dth, dv)
        if rest:
            # Δθ_ib^b = R_e_bᵀ ω_ie^e Δt (ω_ie^e = (0, 0, Ω)): zero rotation relative to the Earth
            quat_to_R_nb(q, R)
            for i in range(3):
                dth[i] = R[2, i] * OMEGA_IE_RADPS * dt
        mech_step(r, v, q, dth, dv, dt, R, t4a, t4b, fe)
        for i in range(3):
            s_fe[i] += fe[i] * dt
            s_dv[i] += prev_dv[i]
            s_dth[i] += prev_dth[i]
        acc_dt += dt
        n_acc += 1
        if acc_dt >= cov_dt or k == m - 1:
            quat_to_R_nb(q, R)
            if sf_mode == 0:
                fill_F(F, n_core, R, s_fe / acc_dt, s_dv / acc_dt, s_dth / acc_dt, r, tau_b, tau_s)
            else:
                fill_F(F, n_core, R, s_fe / acc_dt, sf_reg[:3], sf_reg[3:], r, tau_b, tau_s)
            if rest:
                for i in range(6, 9):
                    for j in range(12, min(n_core, 27)):
                        if j < 15 or 18 <= j < 21 or j >= 24:
                            F[i, j] = 0.0
            propagate_cov(P, F, qc, acc_dt, n_acc > 1, Phi)
            if do_phi:
                Phi_seg[:, :] = Phi @ Phi_seg
            s_fe[:] = 0.0
            s_dv[:] = 0.0
            s_dth[:] = 0.0
            acc_dt = 0.0
            n_acc = 0
        if sf_mode == 1:
            _sf_regressor_add(sf_reg, sf_acc, prev_dv, prev_dth, dt, sf_window_s, sf_noise, sf_kappa)
        if store:
            j = rows[k]
            out_t[j] = t_sub[k]
            for i in range(3):
                out_r[j, i] = r[i]
                out_v[j, i] = v[i]
            for i in range(4):
                out_q[j, i] = q[i]
            for b in range(3):
                for i in range(3):
                    for l in range(3):
                        out_P[j, b, i, l] = P[3 * b + i, 3 * b + l]
    for i in range(3):
        w_last[i] = prev_dth[i] / dts[m - 1]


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
    P[Err.ATT, Err.ATT] = ned_block(init.sigma_att_rad)
    if layout.n_core == 27:
        # Gauss-Markov part at its steady state, the turn-on part carries the alignment's uncertainty
        P[Err.BA, Err.BA] = np.eye(3) * noise.acc_bias_sigma_mps2**2
        P[Err.BG, Err.BG] = np.eye(3) * noise.gyro_bias_sigma_radps**2
        P[Err.BA0, Err.BA0] = np.diag(np.asarray(init.sigma_acc_bias_mps2, float) ** 2)
        P[Err.BG0, Err.BG0] = np.diag(np.asarray(init.sigma_gyro_bias_radps, float) ** 2)
    else:
        P[Err.BA, Err.BA] = np.diag(np.asarray(init.sigma_acc_bias_mps2, float) ** 2)
        P[Err.BG, Err.BG] = np.diag(np.asarray(init.sigma_gyro_bias_radps, float) ** 2)
    if layout.n_core >= 21:
        P[Err.SA, Err.SA] = np.eye(3) * noise.acc_sf_sigma**2
        P[Err.SG, Err.SG] = np.eye(3) * noise.gyro_sf_sigma**2
    cc = cfg.aiding.constraints
    if layout.lever is not None:
        P[layout.lever, layout.lever] = np.eye(3) * cfg.aiding.gnss.lever_arm_sigma_m**2
    if layout.mount is not None:
        P[layout.mount, layout.mount] = np.eye(3) * (cc.mounting_sigma_deg * DEG) ** 2
    if layout.nhc_point is not None:
        P[layout.nhc_point, layout.nhc_point] = np.eye(3) * cc.nhc_point_sigma_m**2
    if layout.gnss_err is not None:
        P[layout.gnss_err, layout.gnss_err] = gnss_err_cov_ecef(cfg.aiding.gnss, init.lat_rad, init.lon_rad)
    return nom, P


def gnss_err_cov_ecef(gc, lat_rad: float, lon_rad: float) -> np.ndarray:
    """(3, 3) steady-state covariance Σ of the Gauss-Markov GNSS position error in ECEF [m²] at (lat, lon)
    (:func:`fgnav.models.gnss_error.gnss_gm_cov` with the local NED axes there)."""
    return gnss_gm_cov(gc, R_ecef_ned(lat_rad, lon_rad))


def _H_of(lin, layout: Layout) -> np.ndarray:
    H = np.zeros((lin.dim, layout.n))
    for block, J in lin.jac.items():
        for sl in layout.columns(block):
            H[:, sl] += J
    return H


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
    def __init__(self, dataset: Dataset, cfg: Config, init: InitialState, rts: bool):
        self.cfg = cfg
        ec, gc, cc = cfg.ekf, cfg.aiding.gnss, cfg.aiding.constraints
        self.noise = to_si(cfg.imu)
        calib, self.calib_info = initial_calib(dataset, cfg)
        self.layout = Layout.build(ec.n_states, gc.estimate_lever_arm, cc.estimate_mounting, cc.estimate_nhc_point,
                                   gc.correlated_error)
        self.nom, self.P = _initial(init, calib, cfg, self.layout, self.noise)
        self.qc = qc_diagonal(self.layout, self.noise)
        for sl in (self.layout.lever, self.layout.mount, self.layout.nhc_point):
            if sl is not None:
                self.qc[sl] = ec.calib_random_walk**2
        # at rest (ekf.zaru_hold_attitude) the attitude is propagated with the known Earth rate: no gyro noise
        self.qc_rest = self.qc.copy()
        self.qc_rest[Err.ATT] = 0.0
        # time-correlated GNSS error: Σ (ECEF) and τ, propagated exactly after the INS kernel (propagate_gnss_err)
        self.gm_cov = (gnss_err_cov_ecef(gc, init.lat_rad, init.lon_rad) if self.layout.gnss_err is not None
                       else None)
        self.rts = rts
        self.imu_t, self.imu_w, _ = imu_arrays(dataset)     # for the ZARU's window-mean gyro rate
        self.prev_dth = np.zeros(3)
        self.prev_dv = np.zeros(3)
        self.w_ib_b = np.zeros(3)
        # scale-factor regressor (:func:`_sf_regressor_add`): [f, ω] of the last completed window, accumulator
        self.sf_mode = 1 if ec.sf_regressor == "previous" else 0
        self.sf_reg = np.zeros(6)
        self.sf_acc = np.zeros(7)
        self.hold_t = None        # time of the last ZARU epoch (ekf.zaru_hold_attitude: rest_segment)
        self.sf_noise = np.r_[np.full(3, self.noise.acc_wn_mps2_rthz), np.full(3, self.noise.gyro_wn_radps_rthz)]
        self.gate_p = gc.gate_probability
        self.chi2 = {m: float(chi2.ppf(self.gate_p, m)) for m in (1, 2, 3)} if self.gate_p > 0 else {}
        self.robust, self.robust_k = gc.robust_kernel, gc.robust_k
        self.counts: dict = {}
        self.innov: list = []
        self.rec = _Record()
        self.last_h = None
        self.rejected_run: dict[str, int] = {}
        self.t_gnss_ok = init.t_s          # last GNSS measurement that passed the gate
        self.reset_times: list = []        # epochs with a gate-run reset
        self.invalid: list = []            # (t_from, t_to] intervals of output known to be wrong
        self.lockout = False

    def count(self, key: str) -> None:
        self.counts[key] = self.counts.get(key, 0) + 1

    def propagate(self, seg, store=None, rest: bool = False) -> np.ndarray | None:
        """Mechanize segment ``seg`` and propagate P (and the segment's Φ for the RTS); ``rest``: the segment is a
        standstill between two ZARU epochs (:meth:`rest_segment`), propagated with the known Earth rate."""
        if seg.n == 0:
            return None
        nom, ec = self.nom, self.cfg.ekf
        Phi_seg = np.eye(self.layout.n) if self.rts else np.zeros((1, 1))
        if store is None:
            dummy2 = np.zeros((1, 3))
            store = (np.zeros(1), dummy2, dummy2, np.zeros((1, 4)), np.zeros((1, 3, 3, 3), np.float32))
            do_store = False
        else:
            do_store = True
        _propagate(nom.r, nom.v, nom.q, nom.bg + nom.bg0, nom.ba + nom.ba0, nom.sg, nom.sa, self.P,
                   self.layout.n_core, self.noise.bias_tau_s, self.noise.sf_tau_s, self.qc_rest if rest else self.qc,
                   seg.dt_s, seg.gyro_radps, seg.acc_mps2, seg.rows, ec.cov_interval_s, ec.coning_sculling,
                   self.prev_dth, self.prev_dv, self.w_ib_b, self.rts, Phi_seg, do_store, store[0], seg.t_s,
                   store[1], store[2], store[3], store[4], self.sf_reg, self.sf_acc, self.sf_mode,
                   ec.sf_regressor_window_s, self.sf_noise, ec.sf_regressor_min_snr, rest)
        if rest:
            # residual turn of the stop: the graph's zero-rotation between-factor sigma, zaru_sigma · Δt per axis
            self.P[Err.ATT, Err.ATT] += np.eye(3) * (self.cfg.aiding.constraints.zaru_sigma_radps
                                                     * float(seg.dt_s.sum())) ** 2
            self.count("zaru_rest_propagated")
        if self.gm_cov is not None:
            self.propagate_gnss_err(float(seg.dt_s.sum()), Phi_seg)
        return Phi_seg if self.rts else None

    def propagate_gnss_err(self, dt_s: float, Phi_seg: np.ndarray) -> None:
        """Exact first-order Gauss-Markov propagation of the GNSS-error block over ``dt_s`` (Groves 2013 eq. 3.59
        / 3.60): g ← φ g, Φ_g = φ I, Q_g = (1 − φ²) Σ, φ = exp(−Δt/τ). The INS kernel left the block constant
        (F and Q zero there, no coupling), so scaling its rows and columns of P by φ and adding Q_g completes
        Φ P Φᵀ + Q exactly; the block of the segment's Φ (RTS) is scaled likewise."""
        sl = self.layout.gnss_err
        phi = gm_phi(dt_s, self.cfg.aiding.gnss.correlated_tau_s)
        c = self.nom.calib
        c.gnss_err_w_m = c.gnss_err_w_m * phi
        self.P[sl, :] *= phi
        self.P[:, sl] *= phi
        self.P[sl, sl] += (1.0 - phi**2) * self.gm_cov
        if self.rts:
            Phi_seg[sl, sl] *= phi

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
        ordered = sorted(measurements, key=lambda m: isinstance(m, NhcMeas))  # ZUPT decisions before NHC
        if cc.zaru and any(self._imu_still_zupt(m) for m in ordered):
            z = self.zaru(t)
            if z is not None:
                ordered.insert(next(i for i, m in enumerate(ordered) if self._imu_still_zupt(m)) + 1, z)
        for m in ordered:
            if (isinstance(m, ZaruMeas) or isinstance(m, ZuptMeas) and m.source == "imu_still") \
                    and speed > cc.zupt_imu_max_speed_mps:
                self.count(f"{'zaru' if isinstance(m, ZaruMeas) else 'zupt_imu_still'}_speed_gated")
                continue
            if isinstance(m, NhcMeas) and zupt_used:
                self.count("nhc_dropped_at_zupt")
                continue
            if isinstance(m, HeightMeas):
                if self.last_h is None:
                    self.count("height_no_reference")
                    continue
                m = m.with_value(*self.last_h)
            lin = m.linearize(nav, self.nom.calib, ECEF)
            H = _H_of(lin, self.layout)
            S_ = H @ self.P @ H.T + lin.cov
            y = lin.residual
            try:
                nis = float(y @ np.linalg.solve(S_, y))
            except np.linalg.LinAlgError:
                nis = np.inf
            key = m.kind if m.kind != "zupt" else f"zupt_{m.source}"
            accepted = True
            reset = False
            cov = lin.cov
            if self.chi2 and nis > self.chi2[lin.dim]:
                accepted = False
                if m.kind.startswith("gnss"):
                    run_k = self.rejected_run.get(m.kind, 0) + 1
                    self.rejected_run[m.kind] = run_k
                    if run_k > self.cfg.ekf.gate_reset_after:
                        # recovery from divergence: inflate the covariance of the measured states by the squared
                        # innovation, so that the update moves the state to the measurement
                        blk = Err.POS if m.kind == "gnss_pos" else Err.VEL
                        self.P[blk, blk] += np.diag(y**2)
                        H = _H_of(lin, self.layout)
                        accepted = reset = True
                        self.count(f"{key}_reset_after_gate_run")
                        self._gate_run_reset(t)
            if accepted and not reset and self.robust != "none" and m.kind in ("gnss_pos", "gnss_vel"):
                w = max(robust_weight(self.robust, float(np.sqrt(nis)), self.robust_k), MIN_ROBUST_WEIGHT)
                if w < 1.0:
                    # one IRLS step of the M-estimator: R̃ = R / w(‖ν‖_S) (module docstring)
                    cov = cov / w
                    self.count(f"{key}_downweighted")
            if accepted:
                if self.rejected_run.get(m.kind, 0) == 0 and m.kind.startswith("gnss"):
                    self.t_gnss_ok = t
                self.rejected_run[m.kind] = 0
                rows_H.append(H)
                rows_y.append(y)
                rows_R.append(cov)
                self.count(f"{key}_accepted")
                if m.kind == "zupt":
                    zupt_used = True
                if self._imu_still_zupt(m) or isinstance(m, ZaruMeas):
                    rest_ok["zaru" if isinstance(m, ZaruMeas) else "zupt"] = True
                if m.kind == "gnss_pos":
                    gnss_pos_ok = True
            else:
                self.count(f"{key}_rejected")
            sig = np.sqrt(np.diag(S_))
            for i in range(lin.dim):
                self.innov.append((t, m.kind, i, float(y[i]), float(sig[i]), float(y[i] / sig[i]), accepted, nis))
        dx = np.zeros(self.layout.n)
        if rows_H:
            H = np.vstack(rows_H)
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
            cf = cho_factor(S_)
            K = cho_solve(cf, PHt.T).T
            dx = K @ y
            IKH = np.eye(self.layout.n) - K @ H
            P = IKH @ P @ IKH.T + K @ Rm @ K.T      # Joseph form
            self.P = 0.5 * (P + P.T)
            self.nom.apply(dx, self.layout)
        # a rest segment may follow only an epoch whose standstill the gate confirmed: a detector-flagged "still"
        # window whose ZUPT/ZARU the gate rejected is a vehicle creeping smoothly, not at rest
        self.hold_t = t if hold and rest_ok["zupt"] and rest_ok["zaru"] else None
        if gnss_pos_ok:
            lat, lon, h = ecef_to_lla(self.nom.r)
            up = -R_ecef_ned(lat, lon)[:, 2]
            self.last_h = (float(h), float(np.sqrt(up @ self.P[Err.POS, Err.POS] @ up)))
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
        windows would give). It observes the gyro biases; the correlation of its noise with the attitude error the same gyro
        noise caused is neglected (Groves 2013 §15.3.3), so it does not take back the turn integrated from gyro
        noise during a stop (the graph's zero-rotation between-factor does).
        """
        cc, nom = self.cfg.aiding.constraints, self.nom
        a = max(int(np.searchsorted(self.imu_t, t - cc.zupt_window_s + T_EPS_S, side="left")), 1)
        b = int(np.searchsorted(self.imu_t, t + T_EPS_S, side="right"))
        if b <= a:
            return None
        dt = self.imu_t[a:b] - self.imu_t[a - 1:b - 1]
        T = float(dt.sum())
        w = (self.imu_w[a:b] * dt[:, None]).sum(axis=0) / T
        w = (w - (nom.bg + nom.bg0)) / (1.0 + nom.sg)
        overlap = max(1.0, T * cc.rate_hz)
        return ZaruMeas(t, w, float(np.sqrt(cc.zaru_sigma_radps**2 + overlap * self.noise.gyro_wn_radps_rthz**2 / T)))

    def _gate_run_reset(self, t: float) -> None:
        """Book a gate-run reset at ``t``: the output since the last gated fix was wrong; a second reset within
        DIVERGENCE_WINDOW_S (at an earlier epoch) means the reset did not hold (lockout)."""
        self.lockout |= book_gate_reset(self.reset_times, self.invalid, self.t_gnss_ok, t)

    def inflate_for_gap(self, gap_s: float) -> None:
        """Covariance growth for an IMU gap of ``gap_s`` bridged by a held sample (see BRIDGE_ACC_MPS2)."""
        eye = np.eye(3)
        self.P[Err.POS, Err.POS] += eye * (0.5 * BRIDGE_ACC_MPS2 * gap_s**2) ** 2
        self.P[Err.VEL, Err.VEL] += eye * (BRIDGE_ACC_MPS2 * gap_s) ** 2
        self.P[Err.ATT, Err.ATT] += eye * (BRIDGE_RATE_RADPS * gap_s) ** 2
        self.count("imu_gap_bridged")

    def divergence(self) -> str | None:
        """Why the filter must be re-initialised (module docstring), or None."""
        nom, P = self.nom, self.P
        if not all(np.all(np.isfinite(x)) for x in (nom.r, nom.v, nom.q, P)):
            return "NaN/inf in the state or its covariance"
        d = np.diag(P)
        if np.any(d < 0):
            return "negative variance in the covariance"
        if d[Err.POS].max() > DIVERGED_POS_SIGMA_M**2 or d[Err.VEL].max() > DIVERGED_VEL_SIGMA_MPS**2:
            return (f"covariance blow-up (position sigma {np.sqrt(d[Err.POS].max()):.3g} m, velocity sigma "
                    f"{np.sqrt(d[Err.VEL].max()):.3g} m/s)")
        if self.lockout:
            return f"a second GNSS gate-run reset within {DIVERGENCE_WINDOW_S:g} s: the reset onto the fixes did not hold"
        return None

    def restart(self, init: InitialState, after_gap: bool = False) -> bool:
        """Re-initialise from a new alignment at the filter's current time (calibration states kept).

        If the filter's attitude agrees with the new alignment within ``REALIGN_KEEP_ATT_DEG`` the attitude, the
        IMU error states and their covariance are kept (a converged attitude is better than a kinematic one);
        after an IMU gap (``after_gap``: the attitude was bridged) its variance grows by the squared disagreement.
        Returns True if the attitude was kept.
        """
        nom, P = _initial(init, self.nom.calib, self.cfg, self.layout, self.noise)
        d_att = R_to_quat(nom.R_e_b.T @ self.nom.R_e_b)
        angle = 2.0 * np.arccos(np.clip(abs(d_att[0]), 0.0, 1.0)) if np.all(np.isfinite(d_att)) else np.inf
        keep = bool(angle < REALIGN_KEEP_ATT_DEG * DEG and np.all(np.isfinite(self.P)))
        if keep:
            nom = replace_dc(self.nom.copy(), r=nom.r, v=nom.v)
            rest = slice(Err.ATT.start, self.layout.n)
            P[rest, rest] = self.P[rest, rest]
            if after_gap:
                P[Err.ATT, Err.ATT] += np.eye(3) * angle**2    # the two estimates disagree by this much
        self.nom, self.P = nom, P
        self.prev_dth = np.zeros(3)
        self.prev_dv = np.zeros(3)
        self.w_ib_b = np.zeros(3)
        self.sf_reg = np.zeros(6)
        self.sf_acc = np.zeros(7)
        self.hold_t = None
        self.last_h = None
        self.rejected_run = {}
        self.reset_times = []
        self.lockout = False
        self.t_gnss_ok = init.t_s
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


def _euler_jacobian(R_n_b: np.ndarray) -> np.ndarray:
    """∂(roll, pitch, heading)/∂δn for a left NED perturbation, shape (n, 3, 3): M(φ, θ) R_b_n."""
    eul = R_to_euler(R_n_b)
    sr, cr = np.sin(eul[:, 0]), np.cos(eul[:, 0])
    tp, cp = np.tan(eul[:, 1]), np.cos(eul[:, 1])
    M = np.zeros((eul.shape[0], 3, 3))
    M[:, 0, 0] = 1.0
    M[:, 0, 1] = sr * tp
    M[:, 0, 2] = cr * tp
    M[:, 1, 1] = cr
    M[:, 1, 2] = -sr
    M[:, 2, 1] = sr / cp
    M[:, 2, 2] = cr / cp
    return M @ np.swapaxes(R_n_b, 1, 2)


#: rows converted at a time by :func:`_traj` (bounds the temporaries of IMU-rate output)
TRAJ_CHUNK = 50_000


def _traj(t, r, v, q, Pb) -> pd.DataFrame:
    """Solution DataFrame from ECEF states (n, 3), quaternions (n, 4) and pos/vel/att blocks (n, 3, 3, 3)."""
    if len(t) > TRAJ_CHUNK:
        parts = [_traj_chunk(t[i:i + TRAJ_CHUNK], r[i:i + TRAJ_CHUNK], v[i:i + TRAJ_CHUNK], q[i:i + TRAJ_CHUNK],
                             np.asarray(Pb[i:i + TRAJ_CHUNK], float)) for i in range(0, len(t), TRAJ_CHUNK)]
        return pd.concat(parts, ignore_index=True)
    return _traj_chunk(t, r, v, q, np.asarray(Pb, float))


def _traj_chunk(t, r, v, q, Pb) -> pd.DataFrame:
    lat, lon, h = ecef_to_lla(r)
    R_n_e = R_ned_ecef(lat, lon)
    vel_ned = np.einsum("nij,nj->ni", R_n_e, v)
    R_n_b = R_n_e @ quat_to_R(q)
    eul = R_to_euler(R_n_b)
    R_e_n = np.swapaxes(R_n_e, 1, 2)
    P_pos = R_n_e @ Pb[:, 0] @ R_e_n
    P_vel = R_n_e @ Pb[:, 1] @ R_e_n
    J = _euler_jacobian(R_n_b) @ R_n_e
    P_att = J @ Pb[:, 2] @ np.swapaxes(J, 1, 2)
    df = pd.DataFrame({S.T: t, S.LAT: lat / DEG, S.LON: lon / DEG, S.H: h,
                       S.VEL[0]: vel_ned[:, 0], S.VEL[1]: vel_ned[:, 1], S.VEL[2]: -vel_ned[:, 2],
                       S.ATT[0]: eul[:, 0] / DEG, S.ATT[1]: eul[:, 1] / DEG,
                       S.ATT[2]: np.mod(eul[:, 2] / DEG, 360.0)})
    for i, c in enumerate(S.POS_SIGMA):
        df[c] = np.sqrt(np.maximum(P_pos[:, i, i], 0.0))
    for i, c in enumerate(S.VEL_SIGMA):
        df[c] = np.sqrt(np.maximum(P_vel[:, i, i], 0.0))
    for i, c in enumerate(S.ATT_SIGMA):
        df[c] = np.sqrt(np.maximum(P_att[:, i, i], 0.0)) / DEG
    return df


def _blocks(P9: np.ndarray) -> np.ndarray:
    """(n, 9, 9) -> (n, 3, 3, 3) diagonal pos/vel/att blocks."""
    return np.stack([P9[:, 0:3, 0:3], P9[:, 3:6, 3:6], P9[:, 6:9, 6:9]], axis=1)


def _calibration_pass(dataset: Dataset, cfg: Config, init: InitialState) -> tuple[Config, dict]:
    """``ekf.installation_calibration = 'pass'``: estimate mounting/NHC point over the whole drive, return the
    configuration with those values fixed (and the estimation switched off) and what was found."""
    f, _, info, _, wall = _forward(dataset, cfg, False, rts=False, init=init, allow_pass=False)
    cc = cfg.aiding.constraints
    c = f.nom.calib
    changes = {"estimate_mounting": False, "estimate_nhc_point": False}
    found = {"wall_time_s": wall}
    if cc.estimate_mounting:
        changes["mounting_rpy_deg"] = tuple(float(x) for x in R_to_euler(c.R_v_b) / DEG)
        found["mounting_rpy_deg"] = list(changes["mounting_rpy_deg"])
    if cc.estimate_nhc_point:
        changes["nhc_point_b_m"] = tuple(float(x) for x in c.nhc_point_b_m)
        found["nhc_point_b_m"] = list(changes["nhc_point_b_m"])
    new_cc = replace_dc(cc, **changes)
    return replace_dc(cfg, aiding=replace_dc(cfg.aiding, constraints=new_cc)), found


def _forward(dataset: Dataset, cfg: Config, progress: bool, rts: bool, init: InitialState | None = None,
             allow_pass: bool = True):
    t_wall = time.perf_counter()
    S.check_imu_for_run(dataset.imu, source=f"{dataset.name}: IMU")
    if init is None:
        init = align(dataset, cfg)
    cc = cfg.aiding.constraints
    calib_pass = None
    if (allow_pass and cfg.ekf.installation_calibration == "pass" and cc.nhc
            and (cc.estimate_mounting or cc.estimate_nhc_point)):
        cfg, calib_pass = _calibration_pass(dataset, cfg, init)
    f = _Filter(dataset, cfg, init, rts)
    cc = cfg.aiding.constraints
    force_nhc = cc.nhc and (cc.estimate_mounting or cc.estimate_nhc_point)
    stream_info: dict = {}
    lat0 = init.lat_rad
    still = detect_stillness(dataset.imu, cc, lat0, init.h_m)
    imu_out = None
    if cfg.ekf.output == "imu":
        n_imu = len(dataset.imu)
        imu_out = (np.full(n_imu, np.nan), np.full((n_imu, 3), np.nan), np.full((n_imu, 3), np.nan),
                   np.full((n_imu, 4), np.nan), np.full((n_imu, 3, 3, 3), np.nan, np.float32))
    f.record(init.t_s, f.P.copy() if rts else None, np.eye(f.layout.n) if rts else None,
             np.zeros(f.layout.n) if rts else None)
    bar = runctl.progress(float(dataset.imu[S.T].iloc[-1] - init.t_s), "ekf", enabled=progress)
    partial = False
    divergences: list[dict] = []
    pending: InitialState | None = None

    def diverged(reason: str, t_detected: float, t_from: float) -> bool:
        """Record, warn, and schedule a re-alignment from the data after ``t_from``; True if impossible."""
        nonlocal pending
        t_bad = min([f.t_gnss_ok] + [a for a, b in f.invalid if b > t_detected - DIVERGENCE_WINDOW_S])
        f.invalid.append((t_bad, t_detected))
        event = {"t_detected_s": t_detected, "reason": reason, "invalid_from_s": t_bad}
        divergences.append(event)
        try:
            pending = realign_after(dataset, cfg, t_from)
        except (ValueError, ConfigError) as e:
            event["realigned"] = f"impossible ({e}); output ends here"
            warnings.warn(f"ekf: filter diverged at t = {t_detected:.3f} s ({reason}); re-alignment impossible "
                          f"({e}): the solution ends there", DivergenceWarning, stacklevel=4)
            return True
        event["t_realigned_s"] = pending.t_s
        warnings.warn(f"ekf: filter diverged at t = {t_detected:.3f} s ({reason}); re-initialised from the GNSS "
                      f"fixes at t = {pending.t_s:.3f} s", DivergenceWarning, stacklevel=4)
        return False

    for i_ep, ep in enumerate(iter_epochs(dataset, cfg, init.t_s, still=still, force_nhc=force_nhc,
                                          info=stream_info)):
        if i_ep % 200 == 0 and runctl.stop_requested():
            partial = True
            break
        seg = ep.segment
        boundary = False
        if pending is not None:
            if ep.t_s < pending.t_s - T_EPS_S:      # waiting for the new alignment: propagate only, no output
                f.propagate(seg)
                continue
            arrays = imu_arrays(dataset)
            f.propagate(imu_segment(*arrays, seg.t_start_s, pending.t_s))
            divergences[-1]["attitude_kept"] = f.restart(pending, divergences[-1]["reason"].startswith("IMU gap"))
            seg = imu_segment(*arrays, pending.t_s, ep.t_s)
            pending = None
            boundary = True
        Phi = f.propagate(seg, imu_out, rest=not boundary and f.rest_segment(ep.t_s, ep.measurements, seg, still))
        gap = float(seg.dt_s.max()) if seg.n else 0.0
        if gap > REINIT_GAP_S:
            t_gap_end = float(dataset.imu[S.T].iat[int(seg.rows[int(np.argmax(seg.dt_s))])])
            if diverged(f"IMU gap of {gap:.2f} s: too long to bridge", ep.t_s, max(t_gap_end, ep.t_s)):
                break
            continue
        if gap > S.IMU_BRIDGE_MAX_S:
            f.inflate_for_gap(gap)
        if boundary and rts:
            Phi = np.zeros((f.layout.n, f.layout.n))   # no smoothing across a re-initialisation
        P_pred = f.P.copy() if rts else None
        dx = f.update(ep.t_s, ep.measurements)
        if rts and f.reset_times and f.reset_times[-1] == ep.t_s:
            Phi = np.zeros((f.layout.n, f.layout.n))   # gate-run reset: no smoothing back into the wrong state
        if imu_out is not None and seg.n:
            j = seg.rows[-1]
            imu_out[1][j], imu_out[2][j], imu_out[3][j] = f.nom.r, f.nom.v, f.nom.q
            imu_out[4][j] = _blocks(f.P[None, :9, :9])[0]
        f.record(ep.t_s, P_pred, Phi if Phi is not None else (np.eye(f.layout.n) if rts else None), dx)
        bar.update(float(ep.segment.dt_s.sum()))
        reason = f.divergence()
        if reason is not None and diverged(reason, ep.t_s, ep.t_s):
            break
    bar.close()
    info = _info(f, init, stream_info)
    info["reinitialisations"] = sum("t_realigned_s" in d for d in divergences)
    info["divergences"] = divergences
    info["invalid_intervals_s"] = [tuple(iv) for iv in f.invalid]
    if calib_pass is not None:
        info["installation_calibration_pass"] = calib_pass
        info["estimated_installation"] = info["estimated_installation"] + [
            f"{k} (calibration pass)" for k in ("mounting", "nhc_point") if f"{k}_rpy_deg" in calib_pass
            or f"{k}_b_m" in calib_pass]
    if partial:
        info["partial"] = True
    return f, init, info, imu_out, time.perf_counter() - t_wall


def _mark_invalid(traj: pd.DataFrame, info: dict) -> pd.DataFrame:
    """Column ``valid``: False inside ``info["invalid_intervals_s"]`` (module docstring)."""
    t = traj[S.T].to_numpy()
    valid = np.ones(t.size, bool)
    for a, b in info.get("invalid_intervals_s", []):
        valid &= ~((t > a + T_EPS_S) & (t <= b + T_EPS_S))
    traj["valid"] = valid
    info["invalid_rows"] = int((~valid).sum())
    return traj


def _info(f: _Filter, init: InitialState, stream_info: dict) -> dict:
    nom, lay = f.nom, f.layout
    info = {"n_states": lay.n, "n_core_states": lay.n_core, "alignment": init.info, **f.calib_info,
            "update_counts": dict(sorted(f.counts.items())), **stream_info}
    info["rejected_counts"] = {k[:-9]: v for k, v in f.counts.items() if k.endswith("_rejected")}
    info["downweighted_counts"] = {k[:-13]: v for k, v in f.counts.items() if k.endswith("_downweighted")}
    info["robust_kernel"] = {"kernel": f.robust, "k": f.robust_k}
    info["final_gyro_bias_deg_per_h"] = ((nom.bg + nom.bg0) / DEG_PER_H).tolist()
    info["final_acc_bias_mg"] = ((nom.ba + nom.ba0) / MG).tolist()
    if lay.n_core >= 21:
        info["final_gyro_sf_ppm"] = (nom.sg * 1e6).tolist()
        info["final_acc_sf_ppm"] = (nom.sa * 1e6).tolist()
    estimated = []
    if lay.lever is not None:
        estimated.append("lever_arm")
        info["lever_arm_estimated_b_m"] = nom.calib.lever_arm_b_m.tolist()
        info["lever_arm_sigma_b_m"] = np.sqrt(np.diag(f.P[lay.lever, lay.lever])).tolist()
    if lay.mount is not None:
        estimated.append("mounting")
        info["mounting_estimated_rpy_deg"] = (R_to_euler(nom.calib.R_v_b) / DEG).tolist()
        info["mounting_sigma_deg"] = (np.sqrt(np.diag(f.P[lay.mount, lay.mount])) / DEG).tolist()
    if lay.nhc_point is not None:
        estimated.append("nhc_point")
        info["nhc_point_estimated_b_m"] = nom.calib.nhc_point_b_m.tolist()
        info["nhc_point_sigma_b_m"] = np.sqrt(np.diag(f.P[lay.nhc_point, lay.nhc_point])).tolist()
    info["estimated_installation"] = estimated
    if lay.gnss_err is not None:
        lat, lon, _ = ecef_to_lla(nom.r)
        info["gnss_err_final_ned_m"] = (R_ned_ecef(lat, lon) @ nom.calib.gnss_err_w_m).tolist()
    info["final_P_min_eigenvalue"] = float(np.linalg.eigvalsh(f.P).min())
    return info


def _innovations(f: _Filter) -> pd.DataFrame:
    return pd.DataFrame(f.innov, columns=[S.T, "kind", "component", "innovation", "sigma", "normalized",
                                          "accepted", "nis"])


def run(dataset: Dataset, cfg: Config, progress: bool = True, init: InitialState | None = None) -> Solution:
    """The ``ekf`` backend: causal filter solution (epochs, or every IMU sample with ``ekf.output = 'imu'``)."""
    f, init, info, imu_out, wall = _forward(dataset, cfg, progress, rts=False, init=init)
    rec = f.rec
    if imu_out is not None:
        ok = np.isfinite(imu_out[0])
        traj = _traj(imu_out[0][ok], imu_out[1][ok], imu_out[2][ok], imu_out[3][ok], imu_out[4][ok])
        info["output"] = "imu"
    else:
        traj = _traj(np.array(rec.t), np.array(rec.r), np.array(rec.v), np.array(rec.q), _blocks(np.array(rec.Pb)))
        info["output"] = "epochs"
    _mark_invalid(traj, info)
    return Solution("ekf", traj, alignment_time_s=init.t_s, innovations=_innovations(f), wall_time_s=wall,
                    info=info)


def _smooth(f: _Filter):
    """RTS backward pass in error-state form over the stored epochs (module docstring)."""
    rec, lay = f.rec, f.layout
    n_ep = len(rec.t)
    e = np.zeros(lay.n)
    Ps = rec.P_upd[-1].copy()
    noms = [None] * n_ep
    Pbs = np.empty((n_ep, 9, 9))
    noms[-1] = rec.nom[-1]
    Pbs[-1] = Ps[:9, :9]
    for k in range(n_ep - 2, -1, -1):
        Pf = rec.P_upd[k]
        Pp = rec.P_pred[k + 1]
        Phi = rec.Phi[k + 1]
        # A = Pf Φᵀ Pp⁻¹  (Pp symmetric PD)
        cf = cho_factor(Pp)
        A = cho_solve(cf, Phi @ Pf).T
        e = A @ (rec.dx[k + 1] + e)
        Ps = Pf + A @ (Ps - Pp) @ A.T
        Ps = 0.5 * (Ps + Ps.T)
        nom = rec.nom[k].copy()
        nom.apply(e, lay)
        noms[k] = nom
        Pbs[k] = Ps[:9, :9]
    return noms, Pbs


def filter_and_smoother(dataset: Dataset, cfg: Config, progress: bool = True,
                        init: InitialState | None = None) -> tuple[Solution, Solution]:
    """One forward pass and its RTS backward pass: (causal ``ekf`` Solution, smoothed ``ekf-rts`` Solution)."""
    f, init, info, _, wall_f = _forward(dataset, cfg, progress, rts=True, init=init)
    t0 = time.perf_counter()
    noms, Pbs = _smooth(f)
    wall = wall_f + time.perf_counter() - t0
    rec = f.rec
    innovations = _innovations(f)
    fwd = Solution("ekf", _traj(np.array(rec.t), np.array(rec.r), np.array(rec.v), np.array(rec.q),
                                _blocks(np.array(rec.Pb))), alignment_time_s=init.t_s,
                   innovations=innovations, wall_time_s=wall_f, info={**info, "output": "epochs"})
    traj = _traj(np.array(rec.t), np.array([n.r for n in noms]), np.array([n.v for n in noms]),
                 np.array([n.q for n in noms]), _blocks(Pbs))
    _mark_invalid(fwd.traj, fwd.info)
    _mark_invalid(traj, info)
    sm_info = {**info, "output": "epochs", "smoother": "rts (error-state, at the epochs)",
               "forward_wall_time_s": wall_f}
    return fwd, Solution("ekf-rts", traj, alignment_time_s=init.t_s, innovations=innovations, wall_time_s=wall,
                         info=sm_info)


def run_rts(dataset: Dataset, cfg: Config, progress: bool = True, init: InitialState | None = None) -> Solution:
    """The ``ekf-rts`` backend: the filter plus a Rauch–Tung–Striebel backward pass (output at the epochs).

    The innovations are the forward filter's; :func:`filter_and_smoother` returns both solutions.
    """
    return filter_and_smoother(dataset, cfg, progress, init)[1]
