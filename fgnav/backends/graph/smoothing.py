"""The whole-graph solves: the graph with C++ factors only, the final iSAM2 smoothing and the batch
Levenberg-Marquardt, recovery with weak priors, and the cut of diverged keyframes (:mod:`fgnav.backends.graph`,
*isam2 (smoothed output)*, *batch*, *Divergence*)."""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, E, V, X
from gtsam.symbol_shorthand import S as SF

from ...models.stream import T_EPS_S
from ...rotations import skew
from .factors import _robust, nhc_sqrt_information
from .installation import _twists
from .state import _Causal

if TYPE_CHECKING:
    from .navigator import GraphNavigator

log = logging.getLogger(__name__)


class SmoothingGraph:
    """The whole-graph half of :class:`fgnav.backends.graph.navigator.GraphNavigator` (a mixin): the C++ factors
    that replace the causal pass's Python factors, and the installation refit."""

    def nhc_between(self, k: int, dt_s: float, sig_lat: float, sig_vert: float):
        """The NHC between-factor of keyframes (k-1, k) with the current installation estimate."""
        c = self.nhc_calib
        Rsi = nhc_sqrt_information(c.R_v_b, c.c, sig_lat, sig_vert, dt_s)
        model = _robust(*self.cfg.aiding.policy.kernel_of("nhc"),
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
    calibrating = (nav.nhc_calib.active and bool(res.nhc_meta)) or bool(res.vel_meta)
    if calibrating and res.install_key is not None and init.exists(res.install_key):
        init = gtsam.Values(init)
        init.erase(res.install_key)           # the whole-graph solves carry the installation in the NHC factors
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
