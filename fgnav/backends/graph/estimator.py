"""The graph backends behind the step API (:mod:`fgnav.backends.api`): :class:`GraphEstimator` runs the causal pass
one epoch at a time and, at :meth:`GraphEstimator.finish`, the whole-graph solve; :func:`run_isam2` and
:func:`run_batch` drive it to the end (:mod:`fgnav.backends.graph`)."""

from __future__ import annotations

import time
import warnings

import numpy as np
import pandas as pd

from ... import schema as S
from ...config import Config
from ...models.stream import T_EPS_S, Epoch
from ...types import Dataset, InitialState, Solution
from ..api import drive
from .. import smoother_config
from ..second_pass import with_second_pass
from .navigator import GraphNavigator
from .output import (_base_info, _innovations, _mark_invalid, _mark_partial, _sf_info, _smoothed_frame,
                     filtered_rows)
from .smoothing import _smooth
from .state import GraphSolverError

#: the two whole-graph methods: the final iSAM2 smoothing (``isam2``) and Levenberg-Marquardt (``batch``)
METHODS = ("isam2", "batch")


class GraphEstimator:
    """:class:`GraphNavigator`'s causal pass as an :class:`fgnav.backends.api.Estimator`.

    ``method = "isam2"``: :meth:`finish` returns ``{"isam2": Solution}`` (the filtered keyframes, ``.smoothed`` the
    final iSAM2 smoothing when ``graph.smoothed_output``); ``"batch"``: ``{"batch": Solution}`` (Levenberg-Marquardt
    over the whole graph, initialised from the causal pass). :meth:`estimates` returns the filtered rows completed
    since the previous call (:func:`filtered_rows`: the keyframes and, with ``graph.output = "imu"``, the IMU rows
    up to the newest keyframe), so that the concatenated rows equal the filtered ``traj`` of :func:`run_isam2`.
    ``initial`` defaults to :func:`fgnav.ins.alignment.align` (``self.initial``); :meth:`start` with another state
    rebuilds the navigator from it.
    """

    def __init__(self, dataset: Dataset, cfg: Config, method: str = "isam2", initial: InitialState | None = None):
        if method not in METHODS:
            raise ValueError(f"graph estimator: method {method!r} is not one of {list(METHODS)}")
        self.dataset, self.cfg, self.method = dataset, cfg, method
        self.name = method
        self._tic, self._cpu0 = time.perf_counter(), time.process_time()
        self.nav = GraphNavigator(dataset, cfg, initial)
        self._done = (0, 0)      # keyframes and IMU rows returned by estimates() so far

    @property
    def initial(self) -> InitialState:
        return self.nav.init

    @property
    def stream_info(self) -> dict:
        """The info dict of the epoch stream (:func:`fgnav.models.stream.iter_epochs`)."""
        return self.nav.stream_info

    def start(self, initial: InitialState) -> None:
        if initial is not self.nav.init:
            self.nav = GraphNavigator(self.dataset, self.cfg, initial)
        self._done = (0, 0)
        self.nav.begin()

    def next_epoch(self) -> Epoch | None:
        return self.nav.next_epoch()

    def push(self, epoch: Epoch) -> None:
        self.nav.push(epoch)

    def estimates(self) -> pd.DataFrame:
        res, (k0, i0) = self.nav.res, self._done
        k1 = len(res.filt_P_vel)   # the last list _store_output fills: keyframes [0, k1) are complete
        if k1 == k0:
            return pd.DataFrame(columns=S.SOLUTION_COLUMNS)
        i1 = 0
        if res.imu_out is not None:   # IMU rows up to the newest complete keyframe (its prediction included)
            i1 = int(np.searchsorted(res.imu_out.t, res.t_key[k1 - 1] + T_EPS_S, side="right"))
        self._done = (k1, max(i1, i0))
        return filtered_rows(self.nav, res, slice(k0, k1), slice(i0, max(i1, i0)))

    def finish(self, partial: bool = False) -> dict[str, Solution]:
        nav = self.nav
        res = nav.end()
        res.stopped = partial
        info = _base_info(nav, res)
        info["causal_wall_time_s"] = time.perf_counter() - self._tic
        info["causal_cpu_time_s"] = time.process_time() - self._cpu0
        sol = self._isam2(info) if self.method == "isam2" else self._batch(info)
        return {self.method: sol}

    def _isam2(self, info: dict) -> Solution:
        """The filtered keyframes and, unless stopped, the final iSAM2 smoothing (module docstring)."""
        nav, res, cfg = self.nav, self.nav.res, self.cfg
        traj = _mark_invalid(filtered_rows(nav, res), nav, info)
        smoothed = None
        if res.stopped:
            _mark_partial(info, "filtered trajectory to the stop; final smoothing skipped")
        elif cfg.graph.smoothed_output:
            cpu1 = time.process_time()
            try:
                est, Pp, Pv, marg = _smooth(nav, res, info, "isam2")
            except GraphSolverError as e:
                # the causal rows are the backend's product and stay valid: no smoothing rather than no run
                info["smoothing_failed"] = str(e).splitlines()[0]
                warnings.warn(f"isam2: {info['smoothing_failed']}; the filtered trajectory is kept without its "
                              f"end-of-run smoothing", RuntimeWarning, stacklevel=2)
                return Solution("isam2", traj, alignment_time_s=nav.init.t_s, innovations=_innovations(res),
                                wall_time_s=time.perf_counter() - self._tic, info=info, smoothed=None)
            info["smoothing_cpu_time_s"] = time.process_time() - cpu1
            smoothed = Solution("isam2-smoothed", _mark_invalid(_smoothed_frame(nav, est, Pp, Pv, marg), nav),
                                alignment_time_s=nav.init.t_s,
                                innovations=_innovations(res), wall_time_s=info["smoothing_wall_time_s"],
                                info={"source": "final iSAM2 over all factors"})
            self._calibration_info(info, est)
        return Solution("isam2", traj, alignment_time_s=nav.init.t_s, innovations=_innovations(res),
                        wall_time_s=time.perf_counter() - self._tic, info=info, smoothed=smoothed)

    def _batch(self, info: dict) -> Solution:
        """Levenberg-Marquardt over the whole graph; a stopped run returns the causal filtered trajectory."""
        nav, res = self.nav, self.nav.res
        if res.stopped:
            _mark_partial(info, "causal filtered trajectory to the stop; batch solve skipped")
            return Solution("batch", _mark_invalid(filtered_rows(nav, res), nav, info),
                            alignment_time_s=nav.init.t_s,
                            innovations=_innovations(res), wall_time_s=time.perf_counter() - self._tic, info=info)
        cpu1 = time.process_time()
        est, Pp, Pv, marg = _smooth(nav, res, info, "lm")
        info["batch_cpu_time_s"] = time.process_time() - cpu1
        self._calibration_info(info, est)
        return Solution("batch", _mark_invalid(_smoothed_frame(nav, est, Pp, Pv, marg), nav, info),
                        alignment_time_s=nav.init.t_s, innovations=_innovations(res),
                        wall_time_s=time.perf_counter() - self._tic, info=info)

    def _calibration_info(self, info: dict, est) -> None:
        """The smoothed lever arm and scale factors of the whole-graph solution ``est``."""
        nav, res = self.nav, self.nav.res
        if res.lever_key is not None:
            info["lever_arm_smoothed_b_m"] = np.asarray(est.atPoint3(res.lever_key)).tolist()
        if nav.sf_on:
            _sf_info(info, est, len(res.t_key), "smoothed")


def _run(dataset: Dataset, cfg: Config, method: str, progress: bool, initial: InitialState | None) -> Solution:
    est = GraphEstimator(dataset, cfg, method, initial)
    total_s = float(dataset.imu[S.T].iloc[-1]) - est.initial.t_s
    return drive(est, est.initial, progress=progress, total_s=total_s)[method]


def online_estimator(dataset: Dataset, cfg: Config, initial: InitialState) -> GraphEstimator:
    """The ``isam2`` causal pass as a step-API estimator (the catalogue's online entry; ``fgnav replay``)."""
    return GraphEstimator(dataset, cfg, "isam2", initial)


def _own_model_smoothing(dataset: Dataset, sm_cfg: Config, progress: bool,
                         initial: InitialState | None) -> Solution | None:
    """isam2's final smoothing under the smoothers' fix-error model ``sm_cfg``; None (with a warning) where that
    solve fails, so that the first pass's smoothing is kept."""
    try:
        return _run(dataset, sm_cfg, "isam2", progress, initial).smoothed
    except (RuntimeError, np.linalg.LinAlgError) as e:    # GraphSolverError is a RuntimeError
        warnings.warn(f"isam2: the smoothing with aiding.gnss.correlated_error = "
                      f"{sm_cfg.aiding.gnss.correlated_error!r} failed ({str(e).splitlines()[0][:200]}); keeping "
                      f"the first pass's", RuntimeWarning, stacklevel=3)
        return None


def run_isam2(dataset: Dataset, cfg: Config, progress: bool = True, initial: InitialState | None = None) -> Solution:
    """The ``isam2`` backend: filtered output per keyframe (``traj``) and, at the end, the smoothed trajectory
    (``smoothed``; with the smoothers' fix-error model, :func:`fgnav.backends.smoother_config`, from a solve of
    its own when that differs from the filter's; after a first pass that learnt a larger IMU noise or re-admitted
    GNSS, from a second solve, :mod:`fgnav.backends.second_pass`; the filtered output is always the causal first
    pass's)."""
    first = _run(dataset, cfg, "isam2", progress, initial)
    if first.smoothed is not None:
        sm_cfg = smoother_config(cfg)
        smoothed = first.smoothed
        if sm_cfg is not cfg:       # the smoothers' fix-error model: the drive solved once more with it
            smoothed = _own_model_smoothing(dataset, sm_cfg, progress, initial) or smoothed
        first.smoothed = with_second_pass(lambda d, c: _run(d, c, "isam2", progress, initial).smoothed,
                                          dataset, sm_cfg, first, smoothed)
    return first


def run_batch(dataset: Dataset, cfg: Config, progress: bool = True, initial: InitialState | None = None) -> Solution:
    """The ``batch`` backend: Levenberg–Marquardt over the whole graph, initialised from the causal iSAM2 run;
    a first pass that learnt a larger IMU noise or re-admitted GNSS is followed by a second one
    (:mod:`fgnav.backends.second_pass`)."""
    first = _run(dataset, cfg, "batch", progress, initial)
    return with_second_pass(lambda d, c: _run(d, c, "batch", progress, initial), dataset, cfg, first)
