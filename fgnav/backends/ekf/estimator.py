"""The EKF behind the step API (:mod:`fgnav.backends.api`): :class:`EkfEstimator`, and the backends ``run``
(``ekf``), ``run_rts`` (``ekf-rts``) and :func:`filter_and_smoother` as :func:`fgnav.backends.api.drive` of it.

One :meth:`EkfEstimator.push` per epoch of the estimator's own :func:`fgnav.models.stream.iter_epochs`: propagate
the segment (a rest segment with ``ekf.zaru_hold_attitude``), check the segment for an IMU gap (bridged up to
``REINIT_GAP_S``, :meth:`fgnav.backends.ekf.filter._Filter.inflate_for_gap`), update, record, check for a divergence.

Installation calibration: with ``aiding.constraints.estimate_mounting`` / ``estimate_nhc_point`` the NHC is applied
at every constraint slot (``info["nhc_forced_for_calibration"]``) whatever the policy, since these states are
observable only through it; with ``ekf.installation_calibration = "pass"`` a first pass does that over the whole
drive (:func:`_calibration_pass`, in :meth:`EkfEstimator.start`) and the second pass keeps the configured policy
with the calibrated values fixed (``info["installation_calibration_pass"]``). What was estimated is listed in
``info["estimated_installation"]``.

Divergence (:meth:`fgnav.backends.ekf.filter._Filter.divergence`, or an IMU gap longer than ``REINIT_GAP_S``): the
estimator warns (:class:`fgnav.aiding.policy.DivergenceWarning`), counts it (``info["reinitialisations"]``, details
in ``info["divergences"]``) and re-aligns with :func:`fgnav.ins.alignment.realign_after` on the data after the
detection only (the corrupted IMU data never enter the new alignment); epochs before the new alignment time are
propagated without output, and the filter restarts at that time (:meth:`~fgnav.backends.ekf.filter._Filter.restart`).
If no re-alignment is possible the output ends there.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import replace as replace_dc

import numpy as np
import pandas as pd

from ... import heap, timing
from ... import schema as S
from ...aiding.fix_screen import screen_dataset
from ...aiding.policy import REINIT_GAP_S
from ...aiding.recovery import record_divergence
from ...config import Config
from ...constants import DEG
from ..initial_heading import aligned
from ...models.stillness import detect_stillness
from ...models.stream import T_EPS_S, Epoch, imu_arrays, imu_segment, iter_epochs
from ..second_pass import with_second_pass
from ...rotations import R_to_euler
from ...types import Dataset, InitialState, Solution
from ..api import drive
from .filter import _Filter
from .kernel import kernel_cached
from .imu_output import ImuOutput
from .output import _blocks, _info, _innovations, _mark_invalid, _traj, epoch_rows, warm_up_traj
from .traj_kernel import convert_cached
from .rts import smooth

log = logging.getLogger(__name__)


def _empty_rows() -> pd.DataFrame:
    return pd.DataFrame(columns=S.SOLUTION_COLUMNS)


class EkfEstimator:
    """The ``ekf`` backend as an :class:`fgnav.backends.api.Estimator` (module docstring).

    ``dataset``, ``cfg``: the run's data and configuration (the IMU is checked here,
    :func:`fgnav.schema.check_imu_for_run`); ``rts``: also store what the RTS pass needs, and :meth:`finish`
    returns the ``ekf-rts`` solution too; ``calibration_pass``: run the ``ekf.installation_calibration = "pass"``
    first pass if configured (False inside that pass). After :meth:`start`: ``filter`` (the
    :class:`~fgnav.backends.ekf.filter._Filter`), ``stream_info`` (the ``iter_epochs`` info dict).
    """

    name = "ekf"

    def __init__(self, dataset: Dataset, cfg: Config, rts: bool = False, calibration_pass: bool = True):
        self._t_wall = time.perf_counter()
        #: per IMU row, the gap bridged up to it (a long row interval or a filled dropout, schema.bridge_lengths_s)
        self._bridge_s = S.imu_bridges_for_run(dataset.imu, source=f"{dataset.name}: IMU")
        self.screen_info: dict = {}     # implausible fixes rejected before fusion (fgnav.aiding.fix_screen)
        dataset = screen_dataset(dataset, cfg.aiding.policy, self.screen_info)
        self.dataset, self.cfg, self.rts = dataset, cfg, rts
        self._allow_pass = calibration_pass
        self.stream_info: dict = {}
        self.run_cfg = cfg                           # cfg with the calibration pass's values fixed (start)
        self.filter: _Filter | None = None
        self.initial: InitialState | None = None
        self.calib_pass: dict | None = None
        self.divergences: list[dict] = []
        self._pending: InitialState | None = None    # the new alignment after a divergence, not reached yet
        self._ended = False                          # a divergence without a possible re-alignment
        self._epochs = None
        self._arrays: tuple | None = None            # imu_views(dataset), from start()
        self._still: np.ndarray | None = None        # stillness detector flags per IMU row
        self._t_imu = dataset.imu[S.T].to_numpy(float)
        self._imu_out: ImuOutput | None = None     # ekf.output = "imu": the IMU-rate solution so far
        self._rows_done = 0                          # epoch records returned by estimates()
        self._imu_done = 0                           # IMU rows [0, _imu_done) returned by estimates()
        self._imu_last = -1                          # last IMU row that no later segment writes again
        self._imu_live = False                       # the last propagation wrote the IMU rows
        #: seconds spent compiling the kernel (first run after an install): not part of the reported wall time
        self.compile_s = 0.0

    # --- the step API ---------------------------------------------------------------------------------------

    def start(self, initial: InitialState) -> None:
        """Calibration pass (if configured), the filter at ``initial``, the stillness detector and the epochs."""
        self.initial = initial
        heap.release()                               # the alignment's temporaries, before the kernels load
        cfg, cc = self.cfg, self.cfg.aiding.constraints
        if (self._allow_pass and cfg.ekf.installation_calibration == "pass" and cc.nhc
                and (cc.estimate_mounting or cc.estimate_nhc_point)):
            cfg, self.calib_pass = _calibration_pass(self.dataset, cfg, initial)
        self.run_cfg = cfg
        self._arrays = imu_views(self.dataset)    # the IMU for the filter and the stream (no copy if possible)
        f = self.filter = _Filter(self.dataset, cfg, initial, self.rts, self._arrays)
        cc = cfg.aiding.constraints
        force_nhc = cc.nhc and (cc.estimate_mounting or cc.estimate_nhc_point)
        self._still = detect_stillness(self.dataset.imu, cc, initial.lat_rad, initial.h_m)
        if cfg.ekf.output == "imu":
            self._imu_out = ImuOutput(len(self.dataset.imu))
        self.compile_s += _warm_up(f, None if self._imu_out is None else self._imu_out.store)
        n = f.layout.n
        f.record(initial.t_s, f.P.copy() if self.rts else None, np.eye(n) if self.rts else None,
                 np.zeros(n) if self.rts else None)
        self._epochs = iter_epochs(self.dataset, cfg, initial.t_s, still=self._still, force_nhc=force_nhc,
                                   info=self.stream_info, arrays=self._arrays)

    def next_epoch(self) -> Epoch | None:
        if self._ended:
            return None
        return next(self._epochs, None)

    def push(self, ep: Epoch) -> None:
        """Propagate to ``ep.t_s``, update with its measurements, record; a divergence schedules a re-alignment."""
        f, rts, n = self.filter, self.rts, self.filter.layout.n
        seg = ep.segment
        boundary = False
        if self._pending is not None:
            pending = self._pending
            if ep.t_s < pending.t_s - T_EPS_S:      # waiting for the new alignment: propagate only, no output
                self._propagate(seg)
                return
            arrays = self._arrays
            self._propagate(imu_segment(*arrays, seg.t_start_s, pending.t_s))
            self.divergences[-1]["attitude_kept"] = f.restart(pending,
                                                              self.divergences[-1]["reason"].startswith("IMU gap"))
            seg = imu_segment(*arrays, pending.t_s, ep.t_s)
            self._pending = None
            boundary = True
        rest = not boundary and f.rest_segment(ep.t_s, ep.measurements, seg, self._still)
        Phi = self._propagate(seg, store=True, rest=rest)
        # the longest IMU row interval touching this segment: a gap spanning several epochs is split over their
        # segments, so the sub-step length is not the gap's (the graph's rule, navigator.push)
        gap, t_gap_end = self._row_gap(seg)
        if gap > REINIT_GAP_S:
            self._diverged(f"IMU gap of {gap:.2f} s (t = {t_gap_end - gap:.3f} to {t_gap_end:.3f} s): too long to "
                           f"bridge", ep.t_s, max(t_gap_end, ep.t_s))
            return
        # the covariance grows for a gap or an interpolated stretch (only a true gap is too long to bridge)
        bridged = max(gap, float(self._bridge_s[seg.rows].max())) if seg.n else gap
        if bridged > S.IMU_BRIDGE_MAX_S:
            f.inflate_for_gap(bridged)
        if boundary and rts:
            Phi = np.zeros((n, n))   # no smoothing across a re-initialisation
        Phi = f.gnss_err_at_fix(ep.measurements, Phi)     # correlated_error = "reported": this fix's Σ_k
        P_pred = f.P.copy() if rts else None
        dx = f.update(ep.t_s, ep.measurements)
        if rts and f.policy.reset_times and f.policy.reset_times[-1] == ep.t_s:
            Phi = np.zeros((n, n))   # gate-run reset: no smoothing back into the wrong state
        if self._imu_out is not None and seg.n:
            self._imu_out.set_row(int(seg.rows[-1]), f.nom.r, f.nom.v, f.nom.q, f.P)
        f.record(ep.t_s, P_pred, Phi if Phi is not None else (np.eye(n) if rts else None), dx)
        reason = f.divergence()
        if reason is not None:
            self._diverged(reason, ep.t_s, ep.t_s)

    def estimates(self) -> pd.DataFrame:
        """Rows completed since the previous call: the new epoch records, or with ``ekf.output = "imu"`` the IMU
        rows no later segment writes again (the row a segment's end splits is written again by the next one)."""
        if self.filter is None:
            return _empty_rows()
        if self._imu_out is not None:
            a, b = self._imu_done, self._imu_last + 1
            if not self._imu_live or b <= a:
                return _empty_rows()
            self._imu_done = b
            rows = self._imu_out.rows(a, b)
            return rows if len(rows) else _empty_rows()
        rec, a = self.filter.rec, self._rows_done
        b = self._rows_done = len(rec.Pb)
        if b <= a:
            return _empty_rows()
        return epoch_rows(rec, a, b)

    def finish(self, partial: bool = False) -> dict[str, Solution]:
        """``{"ekf": Solution}`` (epochs, or IMU samples with ``ekf.output = "imu"``); with ``rts`` the epoch
        output ``{"ekf": ..., "ekf-rts": ...}``. ``partial``: the run was stopped early (``info["partial"]``)."""
        wall = time.perf_counter() - self._t_wall - self.compile_s
        info = self._info(partial)
        info["kernel_compile_s"] = self.compile_s
        if self.rts:
            return self._finish_rts(info, wall)
        f = self.filter
        if self._imu_out is not None:
            traj = self._imu_out.finish()
            info["output"] = "imu"
        else:
            traj = epoch_rows(f.rec, 0, len(f.rec.t))
            info["output"] = "epochs"
        _mark_invalid(traj, info)
        return {"ekf": Solution("ekf", traj, alignment_time_s=self.initial.t_s, innovations=_innovations(f),
                                wall_time_s=wall, info=info)}

    # --- internals ------------------------------------------------------------------------------------------

    def _propagate(self, seg, store: bool = False, rest: bool = False) -> np.ndarray | None:
        """:meth:`_Filter.propagate`, keeping track of the IMU rows that are final (:meth:`estimates`); ``store``:
        write the sub-steps to the IMU-rate output (with ``ekf.output = "imu"``)."""
        out = self._imu_out if store else None
        self._imu_live = out is not None
        if self._imu_out is not None and seg.n:
            j = int(seg.rows[-1])
            self._imu_last = j if seg.t_s[-1] >= self._t_imu[j] - T_EPS_S else j - 1
        if out is None:
            return self.filter.propagate(seg, None, rest=rest)
        return self.filter.propagate(out.local(seg), out.store, rest=rest)

    def _row_gap(self, seg) -> tuple[float, float]:
        """(longest interval between consecutive IMU rows of ``seg`` [s], the time of the row ending it [s])."""
        if not seg.n:
            return 0.0, float(seg.t_end_s)
        t = self._t_imu
        row_dt = t[seg.rows] - t[np.maximum(seg.rows - 1, 0)]
        i = int(np.argmax(row_dt))
        return float(row_dt[i]), float(t[seg.rows[i]])

    def _diverged(self, reason: str, t_detected: float, t_from: float) -> None:
        """Record, warn, and schedule a re-alignment from the data after ``t_from``; if none is possible the
        estimator ends (:meth:`next_epoch` returns None)."""
        f = self.filter
        self._pending = record_divergence("ekf: filter", reason, t_detected, t_from, f.policy.t_gnss_ok_s, f.invalid,
                                          self.divergences, self.dataset, self.run_cfg)
        self._ended = self._pending is None

    def _info(self, partial: bool) -> dict:
        """``Solution.info`` of the forward pass (:func:`fgnav.backends.ekf.output._info` + divergences, pass)."""
        f, calib_pass = self.filter, self.calib_pass
        info = _info(f, self.initial, self.stream_info)
        info["reinitialisations"] = sum("t_realigned_s" in d for d in self.divergences)
        info["divergences"] = self.divergences
        info["invalid_intervals_s"] = [tuple(iv) for iv in f.invalid]
        info.update(self.screen_info)
        info["readmission_inflations"] = [float(x) for x in f.inflations]
        info["imu_noise_scale"] = f.noise_scale.summary()
        info["imu_noise_scale_history"] = [list(x) for x in f.noise_scale.history]
        if calib_pass is not None:
            info["installation_calibration_pass"] = calib_pass
            info["estimated_installation"] = info["estimated_installation"] + [
                f"{k} (calibration pass)" for k in ("mounting", "nhc_point") if f"{k}_rpy_deg" in calib_pass
                or f"{k}_b_m" in calib_pass]
        if partial:
            info["partial"] = True
        return info

    def _finish_rts(self, info: dict, wall_f: float) -> dict[str, Solution]:
        """The causal epoch solution and its RTS smoothing (:func:`fgnav.backends.ekf.rts.smooth`)."""
        f, t_align = self.filter, self.initial.t_s
        t0 = time.perf_counter()
        noms, Pbs = smooth(f.rec, f.layout)
        wall = wall_f + time.perf_counter() - t0
        rec = f.rec
        innovations = _innovations(f)
        fwd = Solution("ekf", epoch_rows(rec, 0, len(rec.t)), alignment_time_s=t_align, innovations=innovations,
                       wall_time_s=wall_f, info={**info, "output": "epochs"})
        traj = _traj(np.array(rec.t), np.array([n.r for n in noms]), np.array([n.v for n in noms]),
                     np.array([n.q for n in noms]), _blocks(Pbs))
        _mark_invalid(fwd.traj, fwd.info)
        _mark_invalid(traj, info)
        sm_info = {**info, "output": "epochs", "smoother": "rts (error-state, at the epochs)",
                   "forward_wall_time_s": wall_f}
        return {"ekf": fwd, "ekf-rts": Solution("ekf-rts", traj, alignment_time_s=t_align, innovations=innovations,
                                                wall_time_s=wall, info=sm_info)}


def imu_views(dataset: Dataset) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_s (n,), gyro_radps (n, 3), acc_mps2 (n, 3)) as read-only views of the IMU frame's memory where it holds
    its columns as one float64 block with the gyro and accelerometer axes side by side (as the readers build it),
    else :func:`fgnav.models.stream.imu_arrays`' copies. The views are column-major: the filter and the epoch
    stream index rows out of them (row-major copies of the segment), never reduce over them whole."""
    imu, cols = dataset.imu, [S.T, *S.GYRO, *S.ACC]
    if (any(c not in imu.columns for c in cols) or not imu.columns.is_unique
            or any(dt != np.float64 for dt in imu.dtypes)):
        return imu_arrays(dataset)
    vals = imu.to_numpy()
    t = imu[S.T].to_numpy()
    j = [imu.columns.get_loc(c) for c in cols]
    side_by_side = j[1:4] == list(range(j[1], j[1] + 3)) and j[4:] == list(range(j[4], j[4] + 3))
    if not (side_by_side and np.shares_memory(vals, t)):
        return imu_arrays(dataset)
    return t, vals[:, j[1]:j[1] + 3], vals[:, j[4]:j[4] + 3]


def _calibration_pass(dataset: Dataset, cfg: Config, init: InitialState) -> tuple[Config, dict]:
    """``ekf.installation_calibration = 'pass'``: estimate mounting/NHC point over the whole drive, return the
    configuration with those values fixed (and the estimation switched off) and what was found."""
    t_wall = time.perf_counter()
    est = EkfEstimator(dataset, cfg, calibration_pass=False)
    drive(est, init)
    cc = cfg.aiding.constraints
    c = est.filter.nom.calib
    changes = {"estimate_mounting": False, "estimate_nhc_point": False}
    found = {"wall_time_s": time.perf_counter() - t_wall}
    if cc.estimate_mounting:
        changes["mounting_rpy_deg"] = tuple(float(x) for x in R_to_euler(c.R_v_b) / DEG)
        found["mounting_rpy_deg"] = list(changes["mounting_rpy_deg"])
    if cc.estimate_nhc_point:
        changes["nhc_point_b_m"] = tuple(float(x) for x in c.nhc_point_b_m)
        found["nhc_point_b_m"] = list(changes["nhc_point_b_m"])
    new_cc = replace_dc(cc, **changes)
    return replace_dc(cfg, aiding=replace_dc(cfg.aiding, constraints=new_cc)), found


def _warm_up(f: _Filter, store) -> float:
    """Compile the filter's kernel before the first epoch (:meth:`_Filter.warm_up`), and the output conversion's
    (:func:`~fgnav.backends.ekf.output.warm_up_traj`): on a first run after an
    install this is its own phase of the run, announced, with the timing stage ``compile``; afterwards numba loads
    the code from its disk cache in a fraction of a second. Returns the seconds it took."""
    t0 = time.perf_counter()
    with timing.stage("compile"):
        if not (kernel_cached() and convert_cached()):
            log.info("compiling the EKF kernels, once (cached on disk for later runs; `fgnav warm-up` does it ahead)")
        f.warm_up(store)
        warm_up_traj(store is not None, store is None or f.rts)
    return time.perf_counter() - t0


def _drive(dataset: Dataset, cfg: Config, progress: bool, init: InitialState | None, rts: bool) -> dict:
    est = EkfEstimator(dataset, cfg, rts=rts)
    initial = init if init is not None else aligned(est.dataset, cfg)   # the screened fixes
    total_s = float(dataset.imu[S.T].iloc[-1] - initial.t_s)
    return drive(est, initial, progress, total_s=total_s)


def online_estimator(dataset: Dataset, cfg: Config, initial: InitialState | None = None) -> EkfEstimator:
    """The ``ekf`` causal filter as a step-API estimator (the catalogue's online entry; ``fgnav replay``)."""
    return EkfEstimator(dataset, cfg)


def run(dataset: Dataset, cfg: Config, progress: bool = True, init: InitialState | None = None) -> Solution:
    """The ``ekf`` backend: causal filter solution (epochs, or every IMU sample with ``ekf.output = 'imu'``)."""
    return _drive(dataset, cfg, progress, init, rts=False)["ekf"]


def filter_and_smoother(dataset: Dataset, cfg: Config, progress: bool = True,
                        init: InitialState | None = None) -> tuple[Solution, Solution]:
    """One forward pass and its RTS backward pass: (causal ``ekf`` Solution, smoothed ``ekf-rts`` Solution)."""
    sols = _drive(dataset, cfg, progress, init, rts=True)
    return sols["ekf"], sols["ekf-rts"]


def run_rts(dataset: Dataset, cfg: Config, progress: bool = True, init: InitialState | None = None) -> Solution:
    """The ``ekf-rts`` backend: the filter plus a Rauch–Tung–Striebel backward pass (output at the epochs).

    The innovations are the forward filter's; :func:`filter_and_smoother` returns both solutions (one pass).
    A first pass that learnt a larger IMU noise or re-admitted GNSS is followed by a second one
    (:mod:`fgnav.backends.second_pass`, from the same ``init``).
    """
    first = filter_and_smoother(dataset, cfg, progress, init)[1]
    return with_second_pass(lambda d, c: filter_and_smoother(d, c, progress, init)[1], dataset, cfg, first)


__all__ = ["EkfEstimator", "run", "run_rts", "filter_and_smoother"]
