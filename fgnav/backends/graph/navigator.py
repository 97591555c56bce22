"""The causal pass of the graph: :class:`GraphNavigator` builds the factor graph epoch by epoch and runs the
incremental solver, one epoch per :meth:`GraphNavigator.push` (:mod:`fgnav.backends.graph`)."""

from __future__ import annotations

import re
import time
import warnings

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, E, G, L, M, V, X
from gtsam.symbol_shorthand import S as SF

from ... import schema as S
from ...aiding.fix_screen import screen_dataset
from ...aiding.policy import REINIT_GAP_S, AidingPolicy, bridge_growth, divergence_reason
from ...aiding.recovery import record_divergence
from ...config import Config, ConfigError
from ...constants import DEG
from ..initial_heading import aligned
from ...ins.noise import to_si
from ...models.gnss_error import GmVarianceTrack, gm_mode
from ...models.installation import initial_calib
from ...models.stream import T_EPS_S, Epoch, imu_arrays, imu_segment, iter_epochs
from ...rotations import R_to_euler
from ...types import Dataset, InitialState
from .covariance import integrate_interval, joint_tangent_cov
from .factors import _isam2_of, joint_prior_factor
from .frame import LocalFrame, _pose_cov_to_tangent
from .installation import NhcCalibration
from .measurements import MeasurementFactors, _Prediction
from .smoothing import SmoothingGraph
from .state import (GRAVITY_UPDATE_M, MIN_DT_S, SF_SIGMA_MIN, SIGMA_NODE_S, SOLVER_COUNT_KEYFRAMES,
                    GraphSolverError, _Causal, _ImuOut, _Interval, _NewFactors, _State, _SubSteps)


class GraphNavigator(MeasurementFactors, SmoothingGraph):
    """Builds the factor graph epoch by epoch and runs the incremental solver (the causal pass).

    One epoch at a time: :meth:`begin` (keyframe 0), then :meth:`push` for every :meth:`next_epoch` (the epoch stream
    of :func:`fgnav.models.stream.iter_epochs`, continued after a re-initialisation), then :meth:`end`; :meth:`run`
    does all three. ``self.res`` (:class:`_Causal`) holds the filtered output and the full graph. The measurement
    factors come from :class:`MeasurementFactors`, the whole-graph factors from :class:`SmoothingGraph`;
    :class:`fgnav.backends.graph.GraphEstimator` puts the pass behind the step API.

    Parameters
    ----------
    dataset, cfg : inputs and configuration (``[imu]``, ``[aiding]``, ``[alignment]``, ``[graph]``)
    initial : initial state (default: :func:`fgnav.ins.alignment.align`)
    """

    def __init__(self, dataset: Dataset, cfg: Config, initial: InitialState | None = None):
        # non-finite IMU values: InputError naming column and row; gaps over schema.IMU_BRIDGE_MAX_S: InputWarning
        #: per IMU row, the gap bridged up to it (a long row interval or a filled dropout, schema.bridge_lengths_s)
        self._bridge_s = S.imu_bridges_for_run(dataset.imu, source=f"{dataset.name}: IMU")
        screen_info: dict = {}          # implausible fixes rejected before fusion (fgnav.aiding.fix_screen)
        dataset = screen_dataset(dataset, cfg.aiding.policy, screen_info)
        self.data = dataset
        self.cfg = cfg
        self.gc = cfg.graph
        self.noise = to_si(cfg.imu)
        self.init = initial if initial is not None else aligned(dataset, cfg)
        self.calib, self.calib_info = initial_calib(dataset, cfg, self.init)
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
                           **self.calib_info, **screen_info}
        cc = cfg.aiding.constraints
        self.nhc_calib = NhcCalibration(self.calib.R_v_b, self.calib.nhc_point_b_m, cc, cc.estimate_mounting,
                                        getattr(cc, "estimate_nhc_point", False))
        # a mounting from the alignment's course offset: its own (pitch, yaw) sigma, never below the configured one
        sig0 = self.calib_info.get("mounting_initial_sigma_rpy_deg")
        if sig0 is not None:
            self.nhc_calib.sig_m = max(self.nhc_calib.sig_m, max(sig0[1:]) * DEG)
        if self.nhc_calib.active and self.gc.nhc_factor != "between":
            warnings.warn("graph.nhc_factor = 'custom' does not estimate the mounting/NHC point; using the "
                          "initial values", stacklevel=2)
            self.nhc_calib.est_m = self.nhc_calib.est_c = False
        self._gravity_pos = None
        self._params = None
        # adaptive IMU process-noise scale (fgnav.aiding.noise_scale): noise_q is the scaled noise of the factors
        self.noise_q = self.noise
        # the interval test of the noise scale: (t, z_t, cov) of this keyframe's position fix, and (t, post-fit
        # residual, cov) of the previous one (fgnav.aiding.noise_scale.interval_nis)
        self._fix_pending = None
        self._fix_prev = None
        self._params_scale = 1.0
        self._last_zupt_k = -10
        self._last_gnss_height = None
        # the one aiding policy (gate, re-admission, gate-run resets, lock-out; fgnav.aiding.policy)
        self.policy = AidingPolicy(cfg.aiding.policy, self.init.t_s)
        self.noise_scale = self.policy.noise_scale
        self._lever_hat = np.asarray(self.calib.lever_arm_b_m, float)
        self._sf_d_prev = None
        self._install_hat = None          # causal estimate of (R_v_b, c_b) when the installation is a variable
        self.info["gnss_covariance"] = "full" if cfg.aiding.gnss.full_covariance else "diagonal"
        gnss_cfg = cfg.aiding.gnss
        if gm_mode(gnss_cfg) != "off" and gnss_cfg.estimate_lever_arm:
            raise ConfigError("aiding.gnss.correlated_error with estimate_lever_arm is not supported by the graph "
                              "backends (both use the GNSS factor's lever-arm slot)")
        #: Gauss-Markov GNSS error chain: (k, t_s, R̂_t_b, ĝ_t) of the last fix with a g variable, and the new
        #: variables' initial values / stamps for the next solver update
        self._gm_last: tuple | None = None
        self._gm_keys: set[int] = set()
        #: mode "reported": the error's prior-variance track in t and the time it is at (GmVarianceTrack)
        self._gm_track = GmVarianceTrack(gnss_cfg.correlated_tau_s)
        self._gm_track_t = float("nan")
        self._extra_values = gtsam.Values()
        self._extra_stamps: dict = {}
        # divergence handling (module docstring)
        self._t_now = self.init.t_s
        self._pending: InitialState | None = None
        self._chain_starts = {0}
        self._readmit_scale: float | None = None    # covariance scale of this keyframe's re-admission (_gate)
        self.invalid: list[tuple[float, float]] = []
        self.divergences: list[dict] = []
        # the causal pass (begin / next_epoch / push / end)
        self._t_imu = dataset.imu[S.T].to_numpy(float)
        self.stream_info: dict = {}
        self._ended = False

    # --- parameters ------------------------------------------------------------------------------------
    def _imu_params(self, pos_t: np.ndarray, bridge_s: float = 0.0, interval_s: float = 1.0):
        """Preintegration parameters at ``pos_t`` (cached while gravity and the noise scale hold). An interval of
        ``interval_s`` [s] that bridges a gap or an interpolated stretch of ``bridge_s`` [s] gets its own: the
        gap's velocity and attitude variances (:func:`fgnav.aiding.policy.bridge_growth`, the EKF's P growth) as
        extra white-noise density spread over the interval (variance / interval)."""
        if bridge_s > S.IMU_BRIDGE_MAX_S:
            self._imu_params(pos_t)             # the cached ones stay current (the measurements read their gravity)
            _, var_vel, var_att = bridge_growth(bridge_s)
            T = max(float(interval_s), MIN_DT_S)
            return self._make_params(pos_t, var_att / T, var_vel / T)
        if (self._params is not None and np.linalg.norm(pos_t - self._gravity_pos) < GRAVITY_UPDATE_M
                and self._params_scale == self.noise_scale.scale):
            return self._params
        self._params_scale = self.noise_scale.scale
        self._params, self._gravity_pos = self._make_params(pos_t), np.asarray(pos_t, float).copy()
        return self._params

    def _make_params(self, pos_t: np.ndarray, extra_gyro_q: float = 0.0, extra_acc_q: float = 0.0):
        """``PreintegrationCombinedParams`` of the current (scaled) noise, densities + the extra ones [SI²/Hz]."""
        n = self.noise_q
        p = gtsam.PreintegrationCombinedParams(self.frame.gravity_t(pos_t))
        p.setGyroscopeCovariance(np.eye(3) * (n.gyro_wn_radps_rthz**2 + extra_gyro_q))
        p.setAccelerometerCovariance(np.eye(3) * (n.acc_wn_mps2_rthz**2 + extra_acc_q))
        p.setIntegrationCovariance(np.eye(3) * self.gc.integration_sigma**2)
        # Gauss-Markov bias approximated by a random walk of the same driving density q = 2σ²/τ
        p.setBiasOmegaCovariance(np.eye(3) * n.gyro_bias_q)
        p.setBiasAccCovariance(np.eye(3) * n.acc_bias_q)
        if self.gc.use_earth_rate:
            p.setOmegaCoriolis(self.frame.omega_ie_t)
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
        cov_ba = np.diag(np.asarray(ini.sigma_acc_bias_mps2, float) ** 2)
        P_att_ned, C_att_ba = ini.att_acc_bias_cov(cov_ba)  # the tilt's share of a static start's bias
        cov_pos = R_t_ned @ np.diag(ini.sigma_pos_ned_m**2) @ R_t_ned.T
        P0 = _pose_cov_to_tangent(R_t_b, R_t_ned @ P_att_ned @ R_t_ned.T, cov_pos)
        bias = gtsam.imuBias.ConstantBias(np.asarray(ini.acc_bias_mps2, float), np.asarray(ini.gyro_bias_radps, float))
        cov_b = np.diag(np.concatenate([ini.sigma_acc_bias_mps2, ini.sigma_gyro_bias_radps]) ** 2)
        if ini.att_per_acc_bias is None:
            graph.add(gtsam.PriorFactorPose3(X(k), pose, gtsam.noiseModel.Gaussian.Covariance(P0)))
            graph.add(gtsam.PriorFactorConstantBias(B(k), bias, gtsam.noiseModel.Gaussian.Covariance(cov_b)))
        else:
            cov12 = np.block([[P0, np.zeros((6, 6))], [np.zeros((6, 6)), cov_b]])
            cov12[:3, 6:9] = R_t_b.T @ R_t_ned @ C_att_ba  # body-frame rotation tangent ξ = R_b_t δθ^t
            cov12[6:9, :3] = cov12[:3, 6:9].T
            graph.add(joint_prior_factor(X(k), pose, B(k), bias, cov12))
        graph.add(gtsam.PriorFactorVector(V(k), v_t, gtsam.noiseModel.Gaussian.Covariance(
            R_t_ned @ np.diag(ini.sigma_vel_ned_mps**2) @ R_t_ned.T)))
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


    def divergence(self) -> str | None:
        """Why the newest state must be re-initialised, or None (the EKF's tests on the marginals)."""
        res = self.res
        Pp, Pv = res.filt_P_pose[-1], res.filt_P_vel[-1]
        if not all(np.all(np.isfinite(a)) for a in (Pp, Pv, res.filt_p[-1], res.filt_v[-1], res.filt_R[-1])):
            return "NaN/inf in the state or its marginal covariance"
        d_pos, d_vel = np.diag(Pp)[3:], np.diag(Pv)
        if min(d_pos.min(), d_vel.min()) < 0:
            return "negative variance in the marginal covariance"
        return divergence_reason(True, d_pos, d_vel, self.policy.lockout_cause())

    def diverged(self, reason: str, t_detected: float, t_from: float) -> bool:
        """Record, warn, and schedule a re-alignment from the data after ``t_from``; True if impossible."""
        self._pending = record_divergence(f"{self.cfg.backend}: graph", reason, t_detected, t_from,
                                          self.policy.t_gnss_ok_s, self.invalid, self.divergences, self.data, self.cfg,
                                          " (new chain)")
        return self._pending is None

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
        self.policy.restart(float(ini.t_s))
        self._t_now = float(ini.t_s)
        res.counts["reinitialisations"] = res.counts.get("reinitialisations", 0) + 1
        return self._estimate(solver, k)

    # --- the causal pass, one epoch at a time (the step API of fgnav.backends.api; module docstring) ---------
    def begin(self) -> None:
        """Keyframe 0 at the alignment (its priors, the first solver update and output row) and the epoch stream
        (:func:`fgnav.models.stream.iter_epochs`; its info dict is :attr:`stream_info`)."""
        gg = self.gc
        res = self.res
        self._fixed_lag = gg.smoother == "fixed_lag"
        solver = (gtsam.IncrementalFixedLagSmoother(gg.lag_s, self._isam2_params(reuse_factor_slots=True))
                  if self._fixed_lag else gtsam.ISAM2(self._isam2_params()))
        res.solver = solver
        graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        self._initial(graph, values, stamps)
        res.t_key.append(self.init.t_s)
        if gg.output == "imu":
            res.imu_out = _ImuOut()
            # a sigma node every SIGMA_NODE_S; the smoothed rows re-integrate with the same nodes
            res.imu_out.node_every = max(1, int(round(SIGMA_NODE_S / float(np.median(np.diff(self._t_imu))))))
        self._update(solver, graph, values, stamps, self._fixed_lag, 0)
        self._store_output(0, solver)
        self._state = self._estimate(solver, 0)
        self._window = [0]
        self._k = 0
        self.stream_info = {}
        self._epochs = iter_epochs(self.data, self.cfg, self.init.t_s, info=self.stream_info,
                                   force_nhc=self.nhc_calib.active)
        self._ended = False

    def next_epoch(self) -> Epoch | None:
        """The next epoch of the stream, or None when the data are over or the pass ended (re-alignment
        impossible)."""
        if self._ended:
            return None
        return next(self._epochs, None)

    def push(self, ep: Epoch) -> None:
        """Process epoch ``ep``: its keyframe(s) (at most ``1 / graph.keyframe_rate_hz`` apart, only the last with
        the measurements), the solver update and the filtered output; a divergence schedules a re-alignment (the
        epochs before it make no keyframe) or, if impossible, ends the pass."""
        seg = ep.segment
        if self._pending is not None:
            if ep.t_s < self._pending.t_s - T_EPS_S:
                return                               # waiting for the new alignment: no keyframe
            t_new = float(self._pending.t_s)
            self._k += 1
            self._state = self._new_chain(self._k, self.res.solver, self._window, self._fixed_lag)
            seg = imu_segment(*imu_arrays(self.data), t_new, ep.t_s)
        if seg.n == 0:
            self.res.counts["empty_epochs"] = self.res.counts.get("empty_epochs", 0) + 1
            return
        # the longest IMU row interval touching this segment (a long row may be split over several epochs)
        t_imu = self._t_imu
        row_dt = t_imu[seg.rows] - t_imu[np.maximum(seg.rows - 1, 0)]
        gap = float(row_dt.max())
        if gap > REINIT_GAP_S:
            t_gap_end = float(t_imu[seg.rows[int(np.argmax(row_dt))]])
            self._ended = self.diverged(f"IMU gap of {gap:.2f} s: too long to bridge", ep.t_s,
                                        max(t_gap_end, ep.t_s))
            return
        # split a long segment into keyframes at most 1 / keyframe_rate_hz apart (only the last has measurements)
        kf_dt = 1.0 / self.gc.keyframe_rate_hz
        n_sub = int(np.ceil((seg.t_end_s - seg.t_start_s) / kf_dt - 1e-6))
        bounds = [seg.t_start_s]
        for i in range(1, n_sub):
            bounds.append(seg.t_start_s + i * (seg.t_end_s - seg.t_start_s) / n_sub)
        bounds.append(seg.t_end_s)
        for j in range(1, len(bounds)):
            reason = self._keyframe(ep, seg, bounds[j - 1], bounds[j], j == len(bounds) - 1)
            if reason is not None:
                self._ended = self.diverged(reason, float(bounds[j]), float(bounds[j]))
                return

    def end(self) -> _Causal:
        """Close the pass: the window's estimates saved, the causal installation and lever-arm estimates."""
        res, solver = self.res, self.res.solver
        for key_k in self._window:
            self._save_one(solver, key_k)
        if res.lever_key is not None:
            res.departed.insert(res.lever_key, solver.calculateEstimatePoint3(res.lever_key))
        self.info["stream"] = self.stream_info
        if res.install_key is not None:
            T = solver.calculateEstimatePose3(res.install_key)
            if not res.departed.exists(res.install_key):
                res.departed.insert(res.install_key, T)   # the whole-graph solves need it when no NHC factor ran
            self.nhc_calib.rpy = R_to_euler(T.rotation().matrix().T)
            self.nhc_calib.c = np.asarray(T.translation(), float)
            self.info["installation_causal"] = self.nhc_calib.info()
        return res

    def run(self) -> _Causal:
        """The whole causal pass without a driver: :meth:`begin`, :meth:`push` every epoch, :meth:`end`."""
        self.begin()
        while (ep := self.next_epoch()) is not None:
            self.push(ep)
        return self.end()

    def _keyframe(self, ep: Epoch, seg, ta: float, tb: float, last: bool) -> str | None:
        """One keyframe at ``tb`` from the IMU segment ``seg`` of ``ep`` over (ta, tb] (with the epoch's
        measurements if ``last``); returns :meth:`divergence`'s reason (None: healthy, or no IMU sub-step)."""
        tic = time.perf_counter()
        iv = self._preintegrate(seg, ta, tb)
        if iv is None:
            return None
        self._add_keyframe(ep, iv, last)
        self.res.epoch_time_s.append(time.perf_counter() - tic)
        return self.divergence()

    def _preintegrate(self, seg, ta: float, tb: float) -> _Interval | None:
        """The IMU sub-steps of ``seg`` inside (ta, tb] (rows are mean rates), corrected with the current
        scale-factor estimate and rotation-compensated, integrated from the newest state (None: no sub-step)."""
        t_start_sub = np.concatenate([[seg.t_start_s], seg.t_s[:-1]])
        s0 = np.maximum(t_start_sub, ta)
        s1 = np.minimum(seg.t_s, tb)
        dts = s1 - s0
        use = dts > MIN_DT_S
        if not use.any():
            return None
        w = seg.gyro_radps[use]
        f = seg.acc_mps2[use]
        dts = dts[use]
        t_ends = s1[use]
        state = self._state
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
        bridged = float(self._bridge_s[seg.rows[use]].max()) if seg.n else 0.0
        params = self._imu_params(state.pose.translation(), bridged, tb - ta)
        pim = (gtsam.PreintegratedImuMeasurements(params, bias_lin) if self.sf_on
               else gtsam.PreintegratedCombinedMeasurements(params, bias_lin))
        iv = _Interval(self._k, state, params, pim, gtsam.NavState(state.pose, state.vel), bias_lin,
                       _SubSteps(f_c, w, dts, t_ends), ta, tb)
        if self.res.imu_out is not None:
            self._imu_rows(iv)
        else:
            for i in range(dts.size):
                pim.integrateMeasurement(f_c[i], w[i], float(dts[i]))
        return iv

    def _add_keyframe(self, ep: Epoch, iv: _Interval, last: bool) -> None:
        """Keyframe k + 1 at ``iv.tb``: its IMU factors, the epoch's measurement factors (if ``last``), the solver
        update, the filtered output and the causal calibration estimates."""
        res, gg, solver = self.res, self.gc, self.res.solver
        tb = float(iv.tb)
        self._k += 1
        k = self._k
        res.t_key.append(tb)
        pred_nav = iv.pim.predict(iv.nav0, iv.bias_lin)
        # pred.bias: the bias as seen by the (scale-factor corrected) rows, for the measurement models
        pred = _State(pred_nav.pose(), pred_nav.velocity(), iv.bias_lin)
        graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        values.insert(X(k), pred.pose)
        values.insert(V(k), pred.vel)
        values.insert(B(k), iv.state.bias)
        for key in (X(k), V(k), B(k)):
            stamps[key] = tb
        if self.sf_on:
            self._imu_factors_sf(k, iv, _NewFactors(graph, values, stamps))
        else:
            graph.add(gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), B(k), iv.pim))
        for static_key in (res.lever_key, res.install_key):
            if static_key is not None:
                stamps[static_key] = tb     # never marginalize the static calibration variables
        self._t_now = tb
        if last and ep.measurements:
            self._readmit_scale = None
            p = _Prediction(k, tb, pred, iv.steps.rate_at_end(), iv.tb - iv.ta, iv.pim)
            self._measurement_factors(p, graph, ep.measurements)
            if self._readmit_scale is not None:      # an explained re-admission (MeasurementFactors._gate)
                graph = self._weaken_link(self._context(p), graph, self._readmit_scale)
        if self._fixed_lag:
            self._save_departing(solver, self._window, tb - gg.lag_s)
        self._window.append(k)
        self._update(solver, graph, values, stamps, self._fixed_lag, k)
        self._store_output(k, solver)
        self._state = self._estimate(solver, k)
        if self._fix_pending is not None:
            t_fix, z_t, cov = self._fix_pending
            ant = self._state.pose.translation() + self._state.pose.rotation().matrix() @ np.asarray(self._lever_hat, float)
            self._fix_prev, self._fix_pending = (t_fix, z_t - ant, cov), None
        if res.lever_key is not None and last and ep.gnss:
            self._lever_hat = np.asarray(solver.calculateEstimatePoint3(res.lever_key), float)
        if res.install_key is not None and last:
            T = solver.calculateEstimatePose3(res.install_key)
            self._install_hat = (T.rotation().matrix().T, np.asarray(T.translation(), float))
        if last and ep.gnss:
            self._last_gnss_height = (tb, self.frame.world.lla(res.filt_p[-1])[2],
                                      float(np.sqrt(res.filt_P_pose[-1][5, 5])))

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

    def _imu_factors_sf(self, k: int, iv: _Interval, new: _NewFactors) -> None:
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
        n = self.noise_q
        pim, dts, state = iv.pim, iv.steps.dts, iv.state
        w_radps, f_mps2 = iv.steps.w, iv.steps.f_c
        graph, values, stamps, t_s = new.graph, new.values, new.stamps, float(iv.tb)
        dt = float(dts.sum())
        sf_hat = state.sf
        e_hat = iv.bias_lin.vector()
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
        values.insert(E(k), iv.bias_lin)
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

    def _imu_rows(self, iv: _Interval) -> None:
        """Integrate the interval (k, k+1] into ``iv.pim`` (from keyframe k's estimate ``iv.nav0``) and record its
        output rows and sigma nodes: keyframe k's joint marginal propagated (:func:`integrate_interval`)."""
        io = self.res.imu_out
        st = iv.steps
        rows, nodes = integrate_interval(iv.pim, iv.nav0, iv.bias_lin, st.f_c, st.w, st.dts, st.t_ends, io.node_every)
        io.at_key.append(io.n + len(rows[0]) - 1)
        io.extend(*rows)
        Phi, Q = nodes[4], nodes[5]
        P9 = Phi @ io.P_start @ np.transpose(Phi, (0, 2, 1)) + Q[:, :9, :9]
        io.node_t.extend(nodes[0])
        io.node_R.extend(nodes[1])
        io.node_p.extend(nodes[2])
        io.node_P9.extend(P9)
        if self.gc.smoothed_output or self.cfg.backend == "batch":
            io.intervals.append((iv.k, iv.params, st.f_c, st.w, st.dts, st.t_ends))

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
