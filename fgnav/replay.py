"""``fgnav replay``: a recorded drive replayed as if it were arriving live.

The logs become one causal message stream (:func:`message_stream`): every IMU row and every available GNSS fix is a
message with a time stamp ``t_s`` and an arrival time ``arrival_s`` on the data clock. IMU rows arrive at their stamp
(plus ``LatencyModel.imu_delay_s``); GNSS fixes arrive ``gnss_delay_s`` after their stamp plus an optional seeded
exponential jitter of mean ``gnss_jitter_s``; with ``in_order`` (a serial link, the default) a fix never overtakes
the one before it. A fix that arrives later than ``max_delay_s`` after its stamp is *dropped* (counted, never used);
a fix that is late but within ``max_delay_s`` is used.

The driver (:func:`replay`) feeds the backend epoch by epoch (:func:`fgnav.models.stream.iter_epochs`, the same
epochs as the batch run) and emits every new estimate the moment it exists.

Late GNSS: the estimator waits (no reprocessing)
    An epoch is processed only when everything it depends on has arrived, so the replayed estimates are the batch
    ``isam2``/``ekf`` filtered estimates of the delivered data, bit for bit; the price is latency. An epoch at
    ``t`` needs (``epoch_ready_time``):

    - the IMU row containing ``t`` (the segment ends there);
    - at a GNSS epoch, its fix; and the knowledge that no other fix stamped before ``t`` is still on its way —
      the arrival of a later-stamped fix proves it on an in-order link, otherwise ``t + max_delay_s`` passing;
    - at a constraint-grid epoch (no fix), the knowledge that no fix is stamped in its constraint slot
      ``[t, t + 1/aiding.constraints.rate_hz)`` — the stream drops a grid epoch whose slot holds a fix, which
      looks one slot ahead; the driver waits for it (``t + slot + max_delay_s``, earlier on an in-order link when a
      later fix arrives);
    - at the last epoch (the end of the IMU data, which closes the last segment), the end of the log;
    - every earlier epoch processed.

    The first estimate (the alignment, :func:`fgnav.ins.alignment.align`) is emitted when the alignment fix, the
    fix after it (the alignment looks one fix ahead: "a moving fix needs the next fix to agree", and differenced
    velocities) and the IMU row at the state time have arrived.
Pre-processing
    ``[preprocess]`` steps run on the whole log before the replay, as in ``fgnav run`` (so the outputs agree); the
    ones that look ahead are listed in the summary (``preprocess.look_ahead``, :func:`preprocess_lookahead`) and
    warned about. Fix velocities derived by central differences (``phone_gnss``) are waited for.
Known look-ahead left in the shared code (not changed here; listed in the summary where it applies)
    :func:`fgnav.models.stream.iter_epochs` sets the outage gap to 1.5 × the median interval of *all* available
    fixes of the log. With a constant GNSS rate this equals the receiver's nominal interval; with a rate that
    changes during the drive, a live system could not know it in advance. The ``ekf`` backend's installation
    calibration pass and divergence re-alignment: :func:`backend_lookahead`.
Clock and latency
    ``latency_s`` of an estimate = the data-clock time at which it is emitted minus its time ``t_s``. With
    ``speed=None`` (as fast as possible) the data clock is simulated: an epoch starts at ``max(its ready time,
    the end of the previous epoch)`` and takes its measured compute time, i.e. the latency a real-time (1×) run on
    this machine would see, queueing included. With ``speed=X`` messages are paced on the wall clock (``X`` × real
    time) and the data clock is ``t0 + X · elapsed wall time``.
Output
    :func:`replay` yields one dict per estimate (``type = "estimate"``: time, position, velocity, attitude, their
    sigmas, latency) and at the end one ``type = "summary"`` dict (latency p50/p95/max, counts of messages, late
    and dropped fixes). ``fgnav replay`` writes them as JSON lines. A stop request
    (:func:`fgnav.runctl.stop_requested`: SIGINT/SIGTERM where :func:`fgnav.runctl.install_stop_handlers` is
    active, or :func:`fgnav.runctl.request_stop`) ends the replay after the current epoch with the summary marked
    ``partial``; ``fgnav replay`` does not install the handlers yet (Ctrl-C ends it with exit status 130, the
    JSON lines so far written, no summary).
Backends
    The catalogue's online backends (``isam2``: the fixed-lag filter of :mod:`fgnav.backends.graph`; ``ekf``),
    through their step-API estimators (:mod:`fgnav.backends.api`) and the shared :class:`~fgnav.backends.api.Driver`
    loop that ``fgnav run`` and ``fgnav compare`` use too: the driver pulls each epoch from the estimator's own
    stream, the replay waits for its data to arrive (``before_push``), then the estimator processes it. No thread,
    no private backend names.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import asdict, dataclass, field, replace
from typing import Callable, Iterator

import numpy as np
import pandas as pd

from . import schema as S
from .backends import ONLINE_BACKENDS, get_estimator_factory
from .backends.consider import ConsiderSigmas, WhiteFromResiduals
from .backends.time_offset import calibrate_time_offset
from .backends.api import Driver
from .config import Config
from .datasets import load_dataset
from .backends.initial_heading import aligned
from .models import stream as _stream
from .preprocess.apply import prepare
from .types import Dataset, InitialState

log = logging.getLogger(__name__)

#: message kinds
IMU, GNSS = "imu", "gnss"


# ---------------------------------------------------------------------------------------------------------------
# the causal message stream


@dataclass(frozen=True)
class LatencyModel:
    """When messages arrive, on the data clock.

    Attributes
    ----------
    gnss_delay_s : fixed GNSS latency (receiver computation + link) [s]
    gnss_jitter_s : mean of an extra exponential GNSS delay (0 = none) [s]
    max_delay_s : a fix arriving later than this after its stamp is dropped; later-but-within fixes are used [s]
    in_order : a fix never arrives before the previous one (serial link)
    imu_delay_s : fixed IMU latency [s]
    seed : seed of the jitter draws
    """

    gnss_delay_s: float = 0.1
    gnss_jitter_s: float = 0.0
    max_delay_s: float = 1.0
    in_order: bool = True
    imu_delay_s: float = 0.0
    seed: int = 0

    def __post_init__(self):
        for name in ("gnss_delay_s", "gnss_jitter_s", "max_delay_s", "imu_delay_s"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"replay latency model: {name} must be a finite number >= 0, got {v!r}")


@dataclass
class MessageStream:
    """The messages of one drive (arrays by kind) and the fixes the estimator receives in time.

    Attributes
    ----------
    imu_t_s, imu_arrival_s : (n,) IMU row stamps and arrival times
    gnss_t_s, gnss_arrival_s : (m,) stamps and arrival times of the available fixes (outages removed)
    gnss_rows : (m,) row of each fix in ``Dataset.gnss``
    gnss_dropped : (m,) arrived later than ``max_delay_s`` after the stamp (never used)
    latency : the model that drew the arrivals
    """

    imu_t_s: np.ndarray
    imu_arrival_s: np.ndarray
    gnss_t_s: np.ndarray
    gnss_arrival_s: np.ndarray
    gnss_rows: np.ndarray
    gnss_dropped: np.ndarray
    latency: LatencyModel

    @property
    def n_messages(self) -> int:
        return int(self.imu_t_s.size + self.gnss_t_s.size)

    @property
    def end_of_stream_s(self) -> float:
        """Arrival time of the last message."""
        last_g = float(self.gnss_arrival_s.max()) if self.gnss_arrival_s.size else -np.inf
        return max(float(self.imu_arrival_s[-1]), last_g)

    @property
    def gnss_late(self) -> np.ndarray:
        """(m,) used fixes that arrived after ``stamp + gnss_delay_s`` (jitter or queueing behind a late fix)."""
        late = self.gnss_arrival_s - self.gnss_t_s > self.latency.gnss_delay_s + 1e-9
        return late & ~self.gnss_dropped

    def messages(self) -> Iterator[tuple[float, str, float, int]]:
        """The messages in arrival order as ``(arrival_s, kind, t_s, row)`` (IMU before GNSS at equal arrival)."""
        arrival = np.concatenate([self.imu_arrival_s, self.gnss_arrival_s])
        kind = np.concatenate([np.zeros(self.imu_t_s.size, np.int8), np.ones(self.gnss_t_s.size, np.int8)])
        t = np.concatenate([self.imu_t_s, self.gnss_t_s])
        row = np.concatenate([np.arange(self.imu_t_s.size), self.gnss_rows])
        order = np.lexsort((kind, arrival))
        for i in order.tolist():
            yield float(arrival[i]), (IMU if kind[i] == 0 else GNSS), float(t[i]), int(row[i])

    def delivered(self, dataset: Dataset) -> Dataset:
        """``dataset`` without the dropped fixes: what the estimator receives."""
        if not self.gnss_dropped.any():
            return dataset
        gnss = dataset.gnss.drop(index=self.gnss_rows[self.gnss_dropped]).reset_index(drop=True)
        return replace(dataset, gnss=gnss, meta={**dataset.meta, "replay_dropped_fixes": int(self.gnss_dropped.sum())})

    # --- what is known when ---------------------------------------------------------------------------------
    def fix_arrival(self, t_s: float) -> float:
        """Arrival time of the delivered fix stamped ``t_s``."""
        ok = ~self.gnss_dropped
        t, a = self.gnss_t_s[ok], self.gnss_arrival_s[ok]
        k = int(np.searchsorted(t, t_s - _stream.T_EPS_S))
        if k >= t.size or abs(t[k] - t_s) > _stream.T_EPS_S:
            raise ValueError(f"replay: no delivered GNSS fix at t = {t_s:.6f} s")
        return float(a[k])

    def fixes_known_before(self, t_s: float) -> float:
        """Earliest data-clock time at which the set of usable fixes stamped before ``t_s`` is known.

        Any such fix has arrived by ``t_s + max_delay_s`` or is dropped; on an in-order link the arrival of a
        fix stamped at or after ``t_s`` tells it earlier.
        """
        known = t_s + self.latency.max_delay_s
        if self.latency.in_order:
            k = int(np.searchsorted(self.gnss_t_s, t_s - _stream.T_EPS_S))
            if k < self.gnss_t_s.size:
                known = min(known, float(self.gnss_arrival_s[k:].min()))
        return known

    def imu_arrival(self, t_s: float) -> float:
        """Arrival time of the IMU row containing ``t_s`` (the first row stamped at or after it)."""
        k = min(int(np.searchsorted(self.imu_t_s, t_s - _stream.T_EPS_S)), self.imu_t_s.size - 1)
        return float(self.imu_arrival_s[k])


def _available_rows(dataset: Dataset) -> np.ndarray:
    """Rows of ``dataset.gnss`` that :meth:`Dataset.gnss_available` keeps (outside the outages)."""
    t = dataset.gnss[S.T].to_numpy(float)
    keep = np.ones(t.size, bool)
    for t0, t1 in dataset.outages:
        keep &= ~((t >= t0) & (t < t1))
    return np.flatnonzero(keep)


def message_stream(dataset: Dataset, latency: LatencyModel | None = None) -> MessageStream:
    """The causal message stream of ``dataset`` under ``latency`` (see the module docstring)."""
    lat = latency if latency is not None else LatencyModel()
    t_imu = dataset.imu[S.T].to_numpy(float)
    rows = _available_rows(dataset)
    t_g = dataset.gnss[S.T].to_numpy(float)[rows]
    rng = np.random.default_rng(lat.seed)
    jitter = rng.exponential(lat.gnss_jitter_s, t_g.size) if lat.gnss_jitter_s > 0 else np.zeros(t_g.size)
    arrival = t_g + lat.gnss_delay_s + jitter
    if lat.in_order:
        arrival = np.maximum.accumulate(arrival) if arrival.size else arrival
    dropped = arrival - t_g > lat.max_delay_s + 1e-12
    return MessageStream(t_imu, t_imu + lat.imu_delay_s, t_g, arrival, rows, dropped, lat)


def alignment_ready_time(stream: MessageStream, dataset: Dataset, initial: InitialState) -> float:
    """Data-clock time at which everything :func:`fgnav.ins.alignment.align` used has arrived.

    The alignment fix and every fix before it (it is the first fix that qualifies), the IMU row at the state time,
    and the next delivered fix: the alignment looks one fix ahead — a fix counts as moving (ending the static
    period) only when the next fix agrees, and fixes without velocity get central-difference velocities.
    """
    del dataset  # the dependencies are the stream's; kept in the signature for callers that pass the data
    t_fix = float(initial.info.get("alignment_fix_time_s", initial.t_s))
    ready = max(stream.imu_arrival(initial.t_s), stream.fix_arrival(t_fix), stream.fixes_known_before(t_fix))
    later = stream.gnss_t_s[(stream.gnss_t_s > t_fix + _stream.T_EPS_S) & ~stream.gnss_dropped]
    if later.size:
        ready = max(ready, stream.fix_arrival(float(later[0])))
    return ready


def epoch_ready_time(stream: MessageStream, epoch, slot_dt_s: float, next_fix: bool = False) -> float:
    """Data-clock time at which everything ``epoch`` depends on is known (not counting earlier epochs).

    ``next_fix``: a GNSS epoch also needs the next delivered fix (fix velocities from central differences).
    """
    t = float(epoch.t_s)
    ready = stream.imu_arrival(t)
    if epoch.gnss:
        ready = max(ready, stream.fix_arrival(t), stream.fixes_known_before(t))
        if next_fix:
            later = stream.gnss_t_s[(stream.gnss_t_s > t + _stream.T_EPS_S) & ~stream.gnss_dropped]
            if later.size:
                ready = max(ready, stream.fix_arrival(float(later[0])))
    elif t >= stream.imu_t_s[-1] - _stream.T_EPS_S:
        ready = stream.end_of_stream_s          # the epoch at the end of the IMU data: known when the log ends
    else:
        ready = max(ready, stream.fixes_known_before(t + slot_dt_s - _stream.T_EPS_S))
    return ready


class ReplayError(RuntimeError):
    """The backend failed during a replay (the message carries the backend's error)."""


def online_config(cfg: Config, backend: str) -> Config:
    """``cfg`` for an online run of ``backend`` (the isam2 final smoothing is not part of the filtered output)."""
    if backend not in ONLINE_BACKENDS:
        raise ValueError(f"replay: backend {backend!r} does not run online; choose one of {list(ONLINE_BACKENDS)}")
    cfg = replace(cfg, backend=backend)
    if backend == "isam2":
        cfg = replace(cfg, graph=replace(cfg.graph, smoothed_output=False))
    return cfg


def preprocess_lookahead(cfg: Config) -> dict[str, str]:
    """The enabled ``[preprocess]`` steps that use data from after the sample they change, and how.

    :func:`replay` applies :func:`fgnav.preprocess.apply.prepare` to the whole log first (as ``fgnav run`` does), so
    its output equals the batch output; these steps are therefore not causal in a replay (the velocity of the
    ``phone_gnss`` step is waited for: its GNSS epochs wait for the next fix).
    """
    pc = getattr(cfg, "preprocess", None)
    out: dict[str, str] = {}
    if pc is None:
        return out
    if pc.timebase.method != "off":
        out["timebase"] = "time base fitted over the whole IMU record"
    if pc.phone_gnss.derive_velocity:
        out["phone_gnss"] = "central differences: a fix's velocity uses the next fix (waited for)"
    if pc.clock.mode != "off":
        out["clock"] = "clock offset by cross-correlation over the whole record"
    if pc.static.seed_biases:
        out["static"] = "detector thresholds from the 5th percentile of the moving std over the whole record"
    if pc.denoise.enabled:
        out["denoise"] = ("zero-phase wavelet approximation (uses later samples)" if pc.denoise.variant == "offline"
                          else "causal FIR re-stamped earlier by its delay (a sample uses data up to that delay "
                               "later); levels chosen on the leading part of the record")
    if pc.magnetometer.heading:
        out["magnetometer"] = "calibration fitted over the whole record"
    return out


def backend_lookahead(cfg: Config, backend: str) -> dict[str, str]:
    """Steps of ``backend`` under ``cfg`` that use later data than the epoch they serve (not gated by the replay).

    ``ekf`` with ``ekf.installation_calibration = "pass"`` (and NHC with estimated mounting or NHC point) first runs
    the filter over the whole log to fix the installation parameters; its divergence recovery re-aligns from the
    data after the detection (up to the next alignment fix and the one after it) at the moment it detects.
    """
    out: dict[str, str] = {}
    if backend == "ekf":
        ec, cc = cfg.ekf, cfg.aiding.constraints
        if (getattr(ec, "installation_calibration", "states") == "pass" and cc.nhc
                and (cc.estimate_mounting or cc.estimate_nhc_point)):
            out["ekf_installation_pass"] = "mounting/NHC point from a filter pass over the whole log"
        out["ekf_divergence_realignment"] = ("after a detected divergence the new alignment is computed at once "
                                             "from later data (only if a divergence occurs)")
    return out


# ---------------------------------------------------------------------------------------------------------------
# the driver


@dataclass
class _Clock:
    """The data clock of a replay: simulated (``speed=None``) or paced on the wall clock."""

    speed: float | None
    t0_s: float
    wall0_s: float = field(default_factory=time.perf_counter)
    now_s: float = -np.inf

    def start_epoch(self, ready_s: float) -> float:
        """Wait until ``ready_s`` (paced) or advance to it (simulated); returns the data-clock start time."""
        if self.speed is None:
            self.now_s = max(self.now_s, ready_s)
            return self.now_s
        wait = self.wall0_s + (ready_s - self.t0_s) / self.speed - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        self.now_s = self.t0_s + (time.perf_counter() - self.wall0_s) * self.speed
        return self.now_s

    def finish_epoch(self, compute_s: float) -> float:
        """Data-clock time at which the epoch's estimates exist."""
        if self.speed is None:
            self.now_s += compute_s
        else:
            self.now_s = self.t0_s + (time.perf_counter() - self.wall0_s) * self.speed
        return self.now_s


def _percentiles(x) -> dict:
    x = np.asarray(x, float)
    if x.size == 0:
        return {"p50": None, "p95": None, "max": None}
    return {"p50": float(np.percentile(x, 50)), "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def _estimate_dicts(rows: pd.DataFrame, emitted_s: float, epoch_t_s: float, compute_s: float, gnss: bool):
    cols = [c for c in S.SOLUTION_COLUMNS if c in rows.columns]
    vals = rows[cols].to_numpy(float)
    for r in vals:
        d = {"type": "estimate"}
        d.update({c: (float(v) if np.isfinite(v) else None) for c, v in zip(cols, r.tolist())})
        d["epoch_t_s"] = epoch_t_s
        d["emitted_s"] = emitted_s
        d["latency_s"] = emitted_s - d[S.T]
        d["compute_s"] = compute_s
        d["gnss"] = gnss
        yield d


def replay(cfg: Config, backend: str = "isam2", data: Dataset | None = None, latency: LatencyModel | None = None,
           speed: float | None = None, estimator_factory: Callable | None = None) -> Iterator[dict]:
    """Replay ``cfg``'s drive through ``backend`` as a live stream; yield each estimate when it exists.

    Parameters
    ----------
    cfg : run configuration (``cfg.dataset`` is loaded unless ``data`` is given)
    backend : an online backend of the catalogue (``isam2``, ``ekf``)
    data : an already loaded dataset
    latency : message latency model (default :class:`LatencyModel()`)
    speed : × real time for paced replay; ``None`` = as fast as possible (simulated clock)
    estimator_factory : ``(dataset, cfg, initial) -> Estimator`` (default: the catalogue's, see
        :func:`fgnav.backends.get_estimator_factory`)

    Yields
    ------
    dict
        ``type = "estimate"`` rows (:data:`fgnav.schema.SOLUTION_COLUMNS` plus ``epoch_t_s``, ``emitted_s``,
        ``latency_s``, ``compute_s``, ``gnss``), then one ``type = "summary"`` dict.
    """
    if speed is not None and not (np.isfinite(speed) and speed > 0):
        raise ValueError(f"replay: speed must be > 0 (× real time), got {speed!r}")
    cfg = online_config(cfg, backend)
    lat = latency if latency is not None else LatencyModel()
    if data is None:
        data = load_dataset(cfg.dataset)
    lookahead = preprocess_lookahead(cfg)
    data, pre_info = prepare(data, cfg)           # on the whole log, as fgnav run (see the module docstring)
    data, offset = calibrate_time_offset(data, cfg, backend)   # the whole log's first fixes, as fgnav run
    if offset.source == "estimated":
        lookahead["time_offset"] = f"GNSS time offset searched on the first {offset.window_s:.0f} s of fixes"
    stream = message_stream(data, lat)
    delivered = stream.delivered(data)
    if lookahead:
        warnings.warn("replay: pre-processing steps that look ahead in the log are applied to the whole log first: "
                      + "; ".join(f"{k}: {v}" for k, v in lookahead.items()), stacklevel=2)
    initial = aligned(delivered, cfg)
    factory = estimator_factory if estimator_factory is not None else get_estimator_factory(backend)
    est = factory(delivered, cfg, initial)
    run = _Run(stream, _Clock(speed, _first_arrival(stream)), 1.0 / cfg.aiding.constraints.rate_hz,
               "phone_gnss" in lookahead, alignment_ready_time(stream, delivered, initial), float(initial.t_s),
               consider=_consider(delivered, cfg))
    driver = Driver(est, initial, before_push=run.before_push, stop_every=1)
    wall0 = time.perf_counter()
    run.clock.start_epoch(run.ready_prev)
    steps = iter(driver)
    while True:
        try:
            step = next(steps)
        except StopIteration:
            break
        except Exception as e:  # the backend's failure, reported as the replay's
            raise ReplayError(f"backend failed during replay: {type(e).__name__}: {e}") from e
        yield from run.emit(step)
    yield _summary(run, stream, data, backend, lat, speed, driver, est, initial, time.perf_counter() - wall0,
                   {"info": pre_info, "look_ahead": lookahead, "gnss_time_offset": offset.as_info()},
                   backend_lookahead(cfg, backend))


def _consider(delivered: Dataset, cfg: Config) -> WhiteFromResiduals | None:
    """The position sigmas' consider term of ``fgnav run`` (:mod:`fgnav.backends.consider`) for the live rows."""
    term = ConsiderSigmas.for_run(delivered, cfg)
    return None if term is None else WhiteFromResiduals(term, delivered)


def _first_arrival(stream: MessageStream) -> float:
    return float(min(stream.imu_arrival_s[0], stream.gnss_arrival_s[0] if stream.gnss_arrival_s.size else np.inf))


@dataclass
class _Run:
    """The replay's bookkeeping around the shared driver loop: ready times, the clock, emitted figures."""

    stream: MessageStream
    clock: "_Clock"
    slot_dt_s: float
    next_fix: bool
    ready_prev: float
    epoch_t_s: float
    epoch_gnss: bool = False
    #: the position sigmas' consider term, as ``fgnav run`` applies it (:mod:`fgnav.backends.consider`; the
    #: latest delivered fix per row, w² from the fix epochs so far, the fix interval of the whole log)
    consider: WhiteFromResiduals | None = None
    latencies: list = field(default_factory=list)
    computes: list = field(default_factory=list)
    waits: list = field(default_factory=list)
    n_rows: int = 0

    def before_push(self, ep) -> None:
        """Wait (on the replay clock) until everything epoch ``ep`` depends on has arrived."""
        ready = max(epoch_ready_time(self.stream, ep, self.slot_dt_s, next_fix=self.next_fix), self.ready_prev)
        self.waits.append(ready - float(ep.t_s))
        self.ready_prev = ready
        self.clock.start_epoch(ready)
        self.epoch_t_s, self.epoch_gnss = float(ep.t_s), bool(ep.gnss)

    def emit(self, step) -> Iterator[dict]:
        """The estimate dicts of one driver step, stamped with the clock time at which they exist."""
        emitted = self.clock.finish_epoch(step.compute_s)
        self.computes.append(step.compute_s)
        if self.consider is not None and len(step.rows):
            rows = step.rows.copy()
            term = self.consider.add(step.rows, self.epoch_gnss and step.epoch is not None)
            rows[S.POS_SIGMA] = term.sigmas(rows[S.T].to_numpy(float), rows[S.POS_SIGMA].to_numpy(float))
            step = replace(step, rows=rows)
        for d in _estimate_dicts(step.rows, emitted, self.epoch_t_s, step.compute_s, self.epoch_gnss):
            self.latencies.append(d["latency_s"])
            yield d
        self.n_rows += len(step.rows)


def _summary(run: _Run, stream: MessageStream, data: Dataset, backend: str, lat: LatencyModel, speed, driver, est,
             initial: InitialState, wall: float, preprocess: dict, look_ahead: dict) -> dict:
    nav_s = float(stream.imu_t_s[-1] - initial.t_s)
    return {
        "type": "summary", "backend": backend, "dataset": data.name, "partial": driver.partial,
        "last_epoch_t_s": run.epoch_t_s,
        "speed": speed, "as_fast_as_possible": speed is None,
        "latency_model": asdict(lat),
        "n_estimates": run.n_rows, "n_epochs": driver.n_epochs,
        "latency_s": _percentiles(run.latencies),
        "wait_s": _percentiles(run.waits),
        "compute_ms": {k: (None if v is None else 1e3 * v) for k, v in _percentiles(run.computes).items()},
        "messages": {"imu": int(stream.imu_t_s.size), "gnss": int(stream.gnss_t_s.size),
                     "gnss_used": int((~stream.gnss_dropped).sum()), "gnss_late_used": int(stream.gnss_late.sum()),
                     "gnss_dropped": int(stream.gnss_dropped.sum())},
        "alignment_t_s": float(initial.t_s),
        "wall_time_s": wall, "x_real_time": nav_s / wall if wall > 0 else None,
        "stream": dict(getattr(est, "stream_info", {})),
        "preprocess": preprocess,
        "backend_look_ahead": look_ahead,
    }


__all__ = ["LatencyModel", "MessageStream", "message_stream", "alignment_ready_time", "epoch_ready_time",
           "preprocess_lookahead", "backend_lookahead",
           "ReplayError", "online_config", "replay", "ONLINE_BACKENDS"]
