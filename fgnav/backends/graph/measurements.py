"""Measurement factors of the causal pass: gating, innovations, GNSS / ZUPT / NHC / height / heading factors and the
Gauss-Markov GNSS error variables (:mod:`fgnav.backends.graph`, *Factors*, *Innovations*).

Every measurement's factor comes from its entry in :data:`fgnav.models.registry.REGISTRY`: the C++ gtsam factor of
:data:`_FACTOR_BUILDERS` where the kind has one (fast, no Python callback), otherwise the generic
:func:`fgnav.backends.graph.factors.model_factor` made from the model's ``linearize`` (e.g. ``odometer``). A kind
that is not registered raises :class:`fgnav.models.registry.UnregisteredMeasurementError`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, G, V, X

from ...aiding.noise_scale import interval_nis, scaled_process_noise
from ...aiding.policy import READMIT_KINDS, constraint_skip, counter_key, nis_matching_scale
from ...models.gnss_error import gm_mode, gm_phi, gnss_gm_cov, split_reported
from ...models.measurements import Calib, HeightMeas, NavPoint
from ...models.registry import check_registered
from ...models.world import ECEF
from ...rotations import R_to_euler, exp_so3, skew
from .factors import (ModelKeys, ModelPoint, _isam2_of, _nhc_custom_factor, _partial_sqrt_info, _robust,
                      gnss_velocity_lever_factor, model_factor, nhc_installation_factor)
from .frame import _ned_cov_t, _pose_cov_to_tangent
from .state import _State


@dataclass
class _Prediction:
    """The new keyframe ``k`` at ``t_s``: its predicted state ``pred`` (bias as seen by the corrected rows), the
    last angular rate of the interval ``omega_ib_b`` (3,) [rad/s], the interval ``dt_prev_s`` [s] and its
    preintegration ``pim``."""

    k: int
    t_s: float
    pred: _State
    omega_ib_b: np.ndarray
    dt_prev_s: float
    pim: object = None


@dataclass
class _Context:
    """What every measurement factor of one keyframe needs: the prediction, its attitude R_t_b ``R_hat``, the
    Earth-relative rate ``omega_eb_b`` [rad/s], the lever arm [m] and, after the first keyframe, the predicted
    position / velocity covariances in t, the ECEF covariances ``P_e``, state ``nav_e`` and calibration ``calib``
    of the shared measurement models."""

    p: _Prediction
    R_hat: np.ndarray
    omega_eb_b: np.ndarray
    lever: np.ndarray
    P_pos: np.ndarray | None = None
    P_vel: np.ndarray | None = None
    P_e: dict | None = None
    P_att: np.ndarray | None = None
    nav_e: NavPoint | None = None
    calib: Calib | None = None


@dataclass
class _Gated:
    """The first innovation row of a measurement (None: not recorded) and its predicted correlated GNSS error."""

    first: int | None
    gm: tuple | None


class MeasurementFactors:
    """The measurement half of :class:`fgnav.backends.graph.navigator.GraphNavigator` (a mixin: it reads and writes
    the navigator's state)."""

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
        y, S_cov = self._innovation_cov(m, nav_e, calib, P_e)
        try:
            nis = float(y @ np.linalg.solve(S_cov, y))
        except np.linalg.LinAlgError:
            nis = float("inf")
        sig = np.sqrt(np.diag(S_cov))
        for i in range(y.size):
            self.res.innov.append([t_s, m.kind, i, float(y[i]), float(sig[i]), float(y[i] / sig[i]), True, nis])
        return first

    @staticmethod
    def _innovation_cov(m, nav_e: NavPoint, calib: Calib, P_e: dict) -> tuple[np.ndarray, np.ndarray]:
        """The residual ``z − h`` (m,) of ``m`` at the predicted state (ECEF) and S = Σ J P Jᵀ + R (m, m)
        (:meth:`_record_innovation`)."""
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
        return lin.residual, S_cov

    def _mark_rejected(self, first: int) -> None:
        for row in self.res.innov[first:]:
            row[6] = False

    def _gate(self, kind: str, r: np.ndarray, S_cov: np.ndarray, key: str | None = None,
              c: _Context | None = None, R_cov: np.ndarray | None = None, interval: float | None = None) -> bool:
        """True if the innovation ``r`` (covariance ``S_cov``) is accepted by the aiding policy
        (:class:`fgnav.aiding.AidingPolicy`: χ² gate, re-admission after a run of GNSS rejections, booked as a
        gate-run reset). The graph's robust weights are its noise models' kernels, not the policy's weight.

        Re-admission with the context ``c`` and the measurement covariance ``R_cov`` (GNSS position / velocity):
        the analogue of the EKF's covariance scaling — λ ≥ 1 with rᵀ (λ (S − R) + R)⁻¹ r = dim
        (:func:`nis_matching_scale`) is kept for :meth:`_weaken_link`, which replaces the keyframe's IMU link by
        priors on the predicted state with λ × its predicted covariance; such a re-admission is explained (no
        lock-out). ``interval``: a position fix's interval-test NIS for the adaptive IMU noise scale
        (:func:`fgnav.aiding.noise_scale.interval_nis`)."""
        try:
            nis = float(r @ np.linalg.solve(S_cov, r))
        except np.linalg.LinAlgError:      # a singular predicted covariance: nothing is consistent with it
            nis = np.inf
        if kind in READMIT_KINDS and self.noise_scale.observe(self._t_now, kind, r / np.sqrt(np.diag(S_cov)), nis,
                                                               r.size, interval):
            self.noise_q = scaled_process_noise(self.noise, self.noise_scale.scale)
        if not self.policy.chi2:
            return True
        d = self.policy.decide(kind, nis, r.size, self._t_now, key,
                               innovation=None if R_cov is None else (r, R_cov))
        if d.readmitted:       # a long run of rejections: the state, not the measurements, is wrong
            explained = None
            # (the lever-arm velocity factors keep their graph slot: no re-ordering of the new factors then)
            if c is not None and R_cov is not None and c.P_att is not None and self.res.lever_key is None:
                lam = nis_matching_scale(r, S_cov - R_cov, R_cov)
                explained = lam is not None
                if explained:
                    self._readmit_scale = max(self._readmit_scale or 1.0, lam)
                    self.res.counts[f"{kind}_inflated"] = self.res.counts.get(f"{kind}_inflated", 0) + 1
            self.policy.book_reset(self._t_now, self.invalid, explained)
        return d.accepted

    def _weaken_link(self, c: _Context, graph: gtsam.NonlinearFactorGraph, lam: float) -> gtsam.NonlinearFactorGraph:
        """The new factors ``graph`` of keyframe k with its IMU link to k − 1 (every factor on both X(k−1) and
        X(k)) replaced by priors on the predicted pose and velocity with λ × the predicted covariances (the graph's
        form of the EKF's P ← λ P on position/velocity/attitude, :meth:`_gate`); a CombinedImuFactor's bias link
        is kept as a bias random-walk between-factor (q Δt, q = 2σ²/τ)."""
        k, pred, n = c.p.k, c.p.pred, self.noise_q
        out = gtsam.NonlinearFactorGraph()
        bias_link = False
        for i in range(graph.size()):
            f = graph.at(i)
            keys = set(f.keys())
            if X(k - 1) in keys and X(k) in keys:
                bias_link |= B(k - 1) in keys and B(k) in keys
                continue
            out.add(f)
        P0 = _pose_cov_to_tangent(c.R_hat, lam * c.P_att, lam * c.P_pos)
        out.add(gtsam.PriorFactorPose3(X(k), pred.pose, gtsam.noiseModel.Gaussian.Covariance(P0)))
        out.add(gtsam.PriorFactorVector(V(k), pred.vel, gtsam.noiseModel.Gaussian.Covariance(lam * c.P_vel)))
        if bias_link:
            dt = max(c.p.dt_prev_s, 1e-3)
            q_a = 2.0 * n.acc_bias_sigma_mps2**2 / n.bias_tau_s
            q_g = 2.0 * n.gyro_bias_sigma_radps**2 / n.bias_tau_s
            sig = np.sqrt(np.r_[np.full(3, q_a * dt), np.full(3, q_g * dt)])
            out.add(gtsam.BetweenFactorConstantBias(B(k - 1), B(k), gtsam.imuBias.ConstantBias(),
                                                    gtsam.noiseModel.Diagonal.Sigmas(np.maximum(sig, 1e-9))))
        self.res.counts["readmission_links_weakened"] = self.res.counts.get("readmission_links_weakened", 0) + 1
        return out

    # --- divergence (module docstring) -----------------------------------------------------------------


    def _measurement_factors(self, p: _Prediction, graph: gtsam.NonlinearFactorGraph, meas: list) -> None:
        """The factors of the epoch's measurements ``meas`` at the new keyframe ``p.k`` (gated on the prediction,
        their innovations recorded), added to ``graph``."""
        c = self._context(p)
        counts = self.res.counts
        zupt_here = False
        for m in meas:
            check_registered(m)      # UnregisteredMeasurementError: never silently ignored
            kind = m.kind
            counts[kind] = counts.get(kind, 0) + 1
            # the predicted Gauss-Markov GNSS error (φ ĝ, its covariance P_g in t) before the innovation, so that
            # the recorded z − h and S are the ones the gate uses: h = p + R l + φ ĝ, S += R_e_t P_g R_e_tᵀ
            gm = None
            if kind == "gnss_pos" and gm_mode(self.cfg.aiding.gnss) != "off":
                self._gm_track_fix(p.t_s, m)
                gm = self._gm_predict(p.t_s, self._R_t_ned0(), p.k - 1 if p.k > 0 else None, p.dt_prev_s)
            build = _FACTOR_BUILDERS.get(kind, MeasurementFactors._model_factor)
            first = None
            if kind not in ("nhc", "height") or (kind == "nhc" and p.k > 0):
                first = self._innovation(c, m, gm)
            zupt_here |= bool(build(self, c, m, _Gated(first, gm), graph))
        if zupt_here:
            self._last_zupt_k = p.k

    def _context(self, p: _Prediction) -> _Context:
        """The prediction's attitude, rate, lever arm, covariances (t and ECEF) and calibration for the factors."""
        fr = self.frame
        pred = p.pred
        R_hat = pred.pose.rotation().matrix()
        omega_eb_b = (p.omega_ib_b - pred.bias.gyroscope()
                      - (R_hat.T @ fr.omega_ie_t if self.gc.use_earth_rate else 0.0))
        c = _Context(p, R_hat, omega_eb_b, self._lever_hat)
        if p.pim is not None and self.res.filt_P_pose:
            c.P_pos, c.P_vel, P_att_pred = self._predicted_cov(p.pim, p.dt_prev_s)
            c.P_att = P_att_pred
            R_e_t = fr.world.R_ecef_w
            c.P_e = {"pos": R_e_t @ c.P_pos @ R_e_t.T, "vel": R_e_t @ c.P_vel @ R_e_t.T,
                     "att": R_e_t @ P_att_pred @ R_e_t.T}
            c.nav_e = NavPoint(fr.world.pos_to_ecef(pred.pose.translation()), R_e_t @ pred.vel, R_e_t @ R_hat,
                               omega_eb_b)
            R_v_b_hat, c_hat = self._install_hat or (self.nhc_calib.R_v_b, self.nhc_calib.c)
            c.calib = Calib(np.asarray(c.lever, float), R_v_b_hat, c_hat)
        return c

    def _innovation(self, c: _Context, m, gm) -> int:
        """:meth:`_record_innovation` of ``m`` (with the predicted correlated GNSS error ``gm``, if any)."""
        if gm is not None and c.P_e is not None:
            R_e_t = self.frame.world.R_ecef_w
            return self._record_innovation(
                c.p.t_s, m, c.nav_e, replace(c.calib, gnss_err_w_m=R_e_t @ gm[0]),
                {**c.P_e, "gnss_err": R_e_t @ gm[1] @ R_e_t.T, "pos_gnss_err": R_e_t @ gm[2] @ R_e_t.T})
        return self._record_innovation(c.p.t_s, m, c.nav_e, c.calib, c.P_e)

    def _gnss_pos_factor(self, c: _Context, m, g: _Gated, graph) -> None:
        """GNSS position with the lever arm (``GPSFactorArm``; with the lever-arm or correlated-error variable
        ``GPSFactorArmCalib``), gated on p + R l (+ φ ĝ) − z."""
        fr, gc, gg = self.frame, self.cfg.aiding.gnss, self.gc
        k, gm, pred = c.p.k, g.gm, c.p.pred
        z_t = fr.world.pos_from_ecef(m.pos_ecef)
        R_t_ned = fr.R_t_ned(m.lat_rad, m.lon_rad)
        # the white part: all of the reported covariance, or (1 − f) of it (correlated_error = "reported")
        cov = split_reported(_ned_cov_t(R_t_ned, m.sigma_ned_m, m.cov_ned_m2), m.gm_fraction)[0]
        if c.P_pos is not None:
            r = z_t - (pred.pose.translation() + c.R_hat @ c.lever)
            S_gate = c.P_pos + cov
            self._fix_pending = (c.p.t_s, z_t, cov)
            interval = interval_nis(self._fix_prev, c.p.t_s, r, cov)
            if gm is not None:
                r = r - gm[0]
                S_gate = S_gate + gm[1] + gm[2] + gm[2].T
            if not self._gate(m.kind, r, S_gate, c=c, R_cov=S_gate - c.P_pos, interval=interval):
                self._mark_rejected(g.first)
                return
        model = _robust(*self.cfg.aiding.policy.kernel_of(m.kind), gtsam.noiseModel.Gaussian.Covariance(cov))
        if gm is not None:
            self._gm_factors(k, c.p.t_s, c.R_hat, c.lever, gm[0], graph)
            graph.add(gtsam.GPSFactorArmCalib(X(k), G(k), z_t, model))
        elif self.res.lever_key is not None:
            graph.add(gtsam.GPSFactorArmCalib(X(k), self.res.lever_key, z_t, model))
        else:
            graph.add(gtsam.GPSFactorArm(X(k), z_t, c.lever, model))

    def _gnss_vel_factor(self, c: _Context, m, g: _Gated, graph) -> None:
        """GNSS velocity: a velocity prior at the IMU after removing the lever-arm velocity R (ω_eb × l), or with
        the lever-arm variable :func:`gnss_velocity_lever_factor`."""
        fr, gc, gg = self.frame, self.cfg.aiding.gnss, self.gc
        k, res = c.p.k, self.res
        R_t_ned = fr.R_t_ned(m.lat_rad, m.lon_rad)
        v_t = R_t_ned @ np.asarray(m.vel_ned_mps, float) - c.R_hat @ np.cross(c.omega_eb_b, c.lever)
        cov = _ned_cov_t(R_t_ned, m.sigma_ned_mps, m.cov_ned_mps2)
        if c.P_vel is not None and not self._gate(m.kind, v_t - c.p.pred.vel, c.P_vel + cov, c=c, R_cov=cov):
            self._mark_rejected(g.first)
            return
        model = _robust(*self.cfg.aiding.policy.kernel_of(m.kind), gtsam.noiseModel.Gaussian.Covariance(cov))
        if res.lever_key is not None:
            z_ant_t = R_t_ned @ np.asarray(m.vel_ned_mps, float)
            res.vel_meta.append((res.graph.size() + graph.size(), k, z_ant_t, c.omega_eb_b.copy(), model, cov))
            graph.add(gnss_velocity_lever_factor(X(k), V(k), res.lever_key, z_ant_t, c.omega_eb_b, model))
        else:
            graph.add(gtsam.PriorFactorVector(V(k), v_t, model))

    def _zupt_factors(self, c: _Context, m, g: _Gated, graph) -> bool:
        """ZUPT: a zero-velocity prior and, after a standstill keyframe, an identity between-factor; True if
        accepted."""
        cc, gg, counts = self.cfg.aiding.constraints, self.gc, self.res.counts
        k, pred, dt_prev_s = c.p.k, c.p.pred, c.p.dt_prev_s
        # the shared rule: an IMU-stillness ZUPT only while our own speed is low (a vibration-free steady
        # drive looks still to an IMU)
        skip = constraint_skip(m, float(np.linalg.norm(pred.vel)), False, cc)
        if skip is not None:
            self.policy.count(f"{counter_key(m.kind, m.source)}_{skip}")
            del self.res.innov[g.first:]          # as the EKF: not a measurement at speed
            return False
        # the EKF's chi-square gate on every measurement: a stillness detection while the vehicle creeps
        # (e.g. reversing at 0.4 m/s into a parking space) contradicts the predicted velocity; no gate-run
        # reset for constraints (as the EKF)
        if c.P_vel is not None and not self._gate(m.kind, -pred.vel, c.P_vel + np.eye(3) * m.sigma_mps**2,
                                                  counter_key(m.kind, m.source)):
            self._mark_rejected(g.first)
            return False
        kern_zupt = self.cfg.aiding.policy.kernel_of("zupt")
        model = _robust(*kern_zupt, gtsam.noiseModel.Isotropic.Sigma(3, m.sigma_mps))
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
            graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), gtsam.Pose3(), _robust(*kern_zupt, base)))
        return True

    def _nhc_factor(self, c: _Context, m, g: _Gated, graph) -> None:
        """NHC between keyframes k - 1 and k (module docstring), or the Python factor of ``nhc_factor = "custom"``."""
        gg, res = self.gc, self.res
        k, dt_prev_s = c.p.k, c.p.dt_prev_s
        if k == 0:
            return
        if gg.nhc_factor == "between":
            res.nhc_meta.append((res.graph.size() + graph.size(), k, dt_prev_s, m.sigma_lateral_mps,
                                 m.sigma_vertical_mps))
            if res.install_key is not None:
                graph.add(nhc_installation_factor(X(k - 1), X(k), res.install_key, m.sigma_lateral_mps,
                                                  m.sigma_vertical_mps, dt_prev_s,
                                                  *self.cfg.aiding.policy.kernel_of("nhc")))
            else:
                graph.add(self.nhc_between(k, dt_prev_s, m.sigma_lateral_mps, m.sigma_vertical_mps))
        else:
            model = _robust(*self.cfg.aiding.policy.kernel_of("nhc"), gtsam.noiseModel.Diagonal.Sigmas(
                np.array([m.sigma_lateral_mps, m.sigma_vertical_mps])))
            graph.add(_nhc_custom_factor(X(k), V(k), self.calib.R_v_b, self.calib.nhc_point_b_m, c.omega_eb_b,
                                         model))

    def _height_factor(self, c: _Context, m, g: _Gated, graph) -> None:
        """Height: the last GNSS fix's height as a translation prior acting along the local up axis only."""
        if self._last_gnss_height is None:
            return
        gg, fr = self.gc, self.frame
        _, h_ref, sig_ref = self._last_gnss_height
        sig = max(sig_ref, gg.height_sigma_floor_m)
        if c.P_e is not None:
            self._record_innovation(c.p.t_s, HeightMeas(m.t_s, h_ref, sig), c.nav_e, c.calib, c.P_e)
        p_hat = c.p.pred.pose.translation()
        lat, lon, h_hat = fr.world.lla(p_hat)
        up_t = -fr.R_t_ned(lat, lon)[:, 2]
        z = p_hat + up_t * (h_ref - h_hat)
        Rsi = _partial_sqrt_info((up_t / sig)[None, :], 3)
        graph.add(gtsam.PoseTranslationPrior3D(X(c.p.k), z, _robust(
            *self.cfg.aiding.policy.kernel_of("height"), gtsam.noiseModel.Gaussian.SqrtInformation(Rsi, False))))

    def _heading_factor(self, c: _Context, m, g: _Gated, graph) -> None:
        """External heading: a rotation prior acting about the local down axis only."""
        gg, fr, R_hat = self.gc, self.frame, c.R_hat
        p_hat = c.p.pred.pose.translation()
        lat, lon, _ = fr.world.lla(p_hat)
        R_t_ned = fr.R_t_ned(lat, lon)
        psi_hat = R_to_euler(R_t_ned.T @ R_hat)[2]
        d_psi = float(np.angle(np.exp(1j * (m.heading_rad - psi_hat))))
        d_t = R_t_ned[:, 2]
        R_meas = exp_so3(d_psi * d_t) @ R_hat
        Rsi = _partial_sqrt_info(((R_hat.T @ d_t) / m.sigma_rad)[None, :], 3)
        graph.add(gtsam.PoseRotationPrior3D(X(c.p.k), gtsam.Rot3(R_meas), _robust(
            *self.cfg.aiding.policy.kernel_of("heading"),
            gtsam.noiseModel.Gaussian.SqrtInformation(Rsi, False))))

    def _model_factor(self, c: _Context, m, g: _Gated, graph) -> None:
        """A registered kind without a C++ factor: :func:`model_factor` on (x_k, v_k[, b_k][, l][, T_b_v]), gated
        by the aiding policy (:meth:`_gate`; a constraint-like kind is never re-admitted) on the innovation
        :meth:`_record_innovation` recorded; Gaussian noise with the model's covariance."""
        k, fr, res = c.p.k, self.frame, self.res
        if c.P_e is not None:
            y, S_cov = self._innovation_cov(m, c.nav_e, c.calib, c.P_e)
            if not self._gate(m.kind, y, S_cov):
                self._mark_rejected(g.first)
                return
        pred = c.p.pred
        R_v_b_hat, c_hat = self._install_hat or (self.nhc_calib.R_v_b, self.nhc_calib.c)
        calib = Calib(np.asarray(c.lever, float), R_v_b_hat, c_hat)
        nav = NavPoint(np.asarray(pred.pose.translation(), float), np.asarray(pred.vel, float), c.R_hat, c.omega_eb_b)
        lin = m.linearize(nav, calib, fr.world)
        bias_g = np.asarray(pred.bias.gyroscope(), float)
        keys = ModelKeys(X(k), V(k), B(k) if "bg" in lin.jac and not self.sf_on else None,
                         res.lever_key if "lever" in lin.jac else None,
                         res.install_key if ("mount" in lin.jac or "nhc_point" in lin.jac) else None)
        fixed = ModelPoint(fr.world, c.omega_eb_b + bias_g, bias_g, calib)
        graph.add(model_factor(m, keys, fixed, gtsam.noiseModel.Gaussian.Covariance(np.asarray(lin.cov, float))))

    def _R_t_ned0(self) -> np.ndarray:
        """NED axes at the anchor in t (the Gauss-Markov Σ is defined there; over a city they turn by < 1e-3)."""
        return self.frame.R_t_ned(self.frame.lat0_rad, self.frame.lon0_rad)

    def _gm_track_fix(self, t_s: float, m) -> None:
        """Mode "reported": advance the Gauss-Markov prior-variance track (t frame) to the fix at ``t_s`` and
        raise it by the fix's Σ_k = f R_k (:class:`fgnav.models.gnss_error.GmVarianceTrack`; every fix, gated or
        not, as the EKF)."""
        if gm_mode(self.cfg.aiding.gnss) != "reported":
            return
        tr = self._gm_track
        if tr.started:
            tr.relax(t_s - self._gm_track_t)
        tr.at_fix(m.gm_cov_w(self.frame.world))
        self._gm_track_t = float(t_s)

    def _gm_sigma(self, R_t_ned: np.ndarray) -> np.ndarray:
        """The marginal covariance of a chain's first error variable in t: Σ (mode "fixed") or the track's
        current prior variance M (mode "reported")."""
        if gm_mode(self.cfg.aiding.gnss) == "reported":
            return self._gm_track.M.copy()
        return gnss_gm_cov(self.cfg.aiding.gnss, R_t_ned)

    def _gm_drive(self, phi: float, Sig: np.ndarray, take: bool = False) -> np.ndarray:
        """Driving covariance since the chain's last error variable: (1 − φ²) Σ (mode "fixed") or the track's
        accumulated Q (mode "reported"; ``take``: and restart its accumulation)."""
        if gm_mode(self.cfg.aiding.gnss) != "reported":
            return (1.0 - phi**2) * Sig
        return self._gm_track.take() if take else self._gm_track.Q_acc.copy()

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
        Sig = self._gm_sigma(R_t_ned)
        C = np.zeros((3, 3))
        if self._gm_last is None:
            return np.zeros(3), Sig, C
        k_j, t_j, R_j, g_j = self._gm_last
        phi = gm_phi(t_s - t_j, self.cfg.aiding.gnss.correlated_tau_s)
        Q = self._gm_drive(phi, gnss_gm_cov(self.cfg.aiding.gnss, R_t_ned))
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
        return phi * g_j, phi**2 * P_j + Q, C

    def _gm_factors(self, k: int, t_s: float, R_hat: np.ndarray, lever: np.ndarray, g_pred: np.ndarray,
                    graph: gtsam.NonlinearFactorGraph) -> None:
        """Variable g_k (apparent lever arm a = l + R̂ᵀ g, module docstring) with its Gauss-Markov prior or the
        transition factor from the previous fix's variable."""
        gc = self.cfg.aiding.gnss
        lever = np.asarray(lever, float)
        Sig = self._gm_sigma(self._R_t_ned0())
        lin = gtsam.Values()
        lin.insert(G(k), np.zeros(3))
        # Jacobian factors take diagonal noise only: whiten by the Cholesky factor, Σ = C Cᵀ
        unit = gtsam.noiseModel.Unit.Create(3)
        if self._gm_last is None:
            # g_k = R̂ (a_k − l) ~ N(0, Σ)
            Ci = np.linalg.inv(np.linalg.cholesky(Sig))
            jf = gtsam.JacobianFactor(G(k), Ci @ R_hat, Ci @ R_hat @ lever, unit)
            self._gm_drive(0.0, Sig, take=True)          # the track's accumulation restarts with the chain
        else:
            k_j, t_j, R_j, _ = self._gm_last
            phi = gm_phi(t_s - t_j, gc.correlated_tau_s)
            lin.insert(G(k_j), np.zeros(3))
            # g_k − φ g_j = R̂_k a_k − φ R̂_j a_j − (R̂_k − φ R̂_j) l ~ N(0, Q), Q = (1 − φ²) Σ for a constant Σ
            Ci = np.linalg.inv(np.linalg.cholesky(self._gm_drive(phi, Sig, take=True)))
            jf = gtsam.JacobianFactor(G(k_j), -phi * Ci @ R_j, G(k), Ci @ R_hat, Ci @ (R_hat - phi * R_j) @ lever,
                                      unit)
        graph.add(gtsam.LinearContainerFactor(jf, lin))
        self._extra_values.insert(G(k), lever + R_hat.T @ g_pred)
        self._extra_stamps[G(k)] = float(t_s)
        self._gm_keys.add(k)
        self._gm_last = (k, float(t_s), R_hat.copy(), np.asarray(g_pred, float).copy())


#: the C++ factor builder of the registered kinds that have one (the other registered kinds get
#: :meth:`MeasurementFactors._model_factor`; an unregistered kind raises before it gets here)
_FACTOR_BUILDERS = {
    "gnss_pos": MeasurementFactors._gnss_pos_factor,
    "gnss_vel": MeasurementFactors._gnss_vel_factor,
    "zupt": MeasurementFactors._zupt_factors,
    "nhc": MeasurementFactors._nhc_factor,
    "height": MeasurementFactors._height_factor,
    "heading": MeasurementFactors._heading_factor,
}
