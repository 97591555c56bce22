"""Typed metadata of a :class:`fgnav.types.Solution`: what the pipeline, ``fgnav compare``, the evaluation and the
benchmarks read, with one naming for every backend.

The backends still fill the untyped ``Solution.info`` dict; :meth:`RunInfo.from_info` is the one converter from it
(``Solution.run_info`` applies it), so no consumer reads ``info`` by string. Both backends count through the one
aiding policy (:class:`fgnav.aiding.AidingPolicy`: ``info["aiding_counts"]`` = accepted / rejected / readmitted /
downweighted per kind); :attr:`Counts.gate_resets` are its re-admissions.
Backend-specific detail (factor counts, solver iterations, marginals, ...) stays in :attr:`RunInfo.extra`.

Latency (:class:`Latency`): the compute time per causal epoch, percentiles in milliseconds. Filled from
``info["epoch_latency_s"]`` (per-epoch seconds, measured by the shared driver loop ``fgnav.backends.api.drive`` for
every causal backend) or, failing that, the graph's ``info["latency_epoch_ms"]`` (wall time per keyframe);
``None`` where neither exists.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

#: ``Solution.info["point"]``: the point a trajectory describes (the IMU; the antenna for the raw fixes)
POINT_IMU, POINT_ANTENNA = "imu", "antenna"

#: info keys converted into typed fields (everything else goes to ``extra``, including the raw counters
#: ``update_counts`` / ``factor_counts`` that :class:`Counts` summarises)
_TYPED_KEYS = frozenset({
    "rejected_counts", "downweighted_counts", "causal_wall_time_s",
    "forward_wall_time_s", "epoch_latency_s", "latency_epoch_ms", "alignment", "estimated_installation",
    "lever_arm_estimated_b_m", "lever_arm_sigma_b_m", "lever_arm_smoothed_b_m", "mounting_estimated_rpy_deg",
    "mounting_sigma_deg", "nhc_point_estimated_b_m", "nhc_point_sigma_b_m", "reinitialisations", "divergences",
    "invalid_intervals_s", "invalid_rows", "partial", "partial_output", "output", "point", "imu_noise_scale",
    "imu_noise_scale_history", "second_pass", "consider_sigma", "gnss_time_offset",
})


def _opt_float(d: dict, key: str) -> float | None:
    """``d[key]`` as a float, None where it is missing or None."""
    return None if d.get(key) is None else float(d[key])


def _floats(x) -> tuple[float, ...] | None:
    return None if x is None else tuple(float(v) for v in np.asarray(x, float).ravel())


@dataclass(frozen=True)
class Counts:
    """Measurements per kind (``gnss_pos``, ``gnss_vel``, ``zupt``, ``nhc``, ``height`` ...), one naming for both
    backends.

    Attributes
    ----------
    updates : measurements used (EKF: the policy's accepted; graph: factors added per kind)
    rejected : rejected by the innovation gate (the policy's ``rejected``)
    downweighted : accepted with a robust weight < 1 (EKF: the policy's ``downweighted``; the graph's robust
        kernels weight inside the solver and count nothing)
    gate_resets : accepted again after a run of gate rejections (the policy's ``readmitted``)
    """

    updates: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
    downweighted: dict[str, int] = field(default_factory=dict)
    gate_resets: dict[str, int] = field(default_factory=dict)

    @classmethod
    def from_info(cls, info: dict) -> Counts:
        ac = info.get("aiding_counts") or {}
        rejected, resets = dict(ac.get("rejected") or {}), dict(ac.get("readmitted") or {})
        if "update_counts" in info:  # the EKF: every measurement goes through the policy
            return cls(updates=dict(ac.get("accepted") or {}), rejected=rejected,
                       downweighted=dict(ac.get("downweighted") or {}), gate_resets=resets)
        raw = info.get("factor_counts")
        if raw is None:
            return cls()
        kinds = [k for k in raw if not k.endswith(_GRAPH_DERIVED) and k not in _GRAPH_NOT_KINDS]
        updates = {k: int(raw[k]) - rejected.get(k, 0) for k in kinds}
        return cls(updates=updates, rejected=rejected, gate_resets=resets)


#: graph counters that are outcomes of a kind, not a kind (``<kind>_gated`` ...), or no kind at all
_GRAPH_DERIVED = ("_rejected", "_readmitted", "_rejected_moving")
_GRAPH_NOT_KINDS = ("empty_epochs", "reinitialisations")


def _suffixed(raw: dict, suffix: str) -> dict[str, int]:
    """``{kind: n}`` of the counters named ``<kind><suffix>``."""
    return {k[:-len(suffix)]: int(v) for k, v in raw.items() if k.endswith(suffix)}


@dataclass(frozen=True)
class Latency:
    """Compute time per causal epoch [ms] and where it comes from (module docstring)."""

    p50_ms: float
    p95_ms: float
    max_ms: float
    source: str

    @classmethod
    def from_info(cls, info: dict) -> Latency | None:
        lat = info.get("epoch_latency_s")
        if lat is not None and len(lat):
            x = 1e3 * np.asarray(lat, float)
            return cls(float(np.percentile(x, 50)), float(np.percentile(x, 95)), float(x.max()), "epoch_latency_s")
        d = info.get("latency_epoch_ms")
        if isinstance(d, dict) and d.get("p50") is not None:
            return cls(float(d["p50"]), float(d["p95"]), float(d["max"]), "latency_epoch_ms")
        return None


@dataclass(frozen=True)
class Timing:
    """Wall times [s] of one backend call.

    Attributes
    ----------
    wall_time_s : the whole call (``Solution.wall_time_s``)
    causal_wall_time_s : the causal pass inside it (isam2 / batch: the incremental pass; ekf-rts: the forward
        filter), None where the call is only that pass
    latency : per-epoch compute time of the causal pass, None where not recorded
    """

    wall_time_s: float
    causal_wall_time_s: float | None = None
    latency: Latency | None = None

    def x_real_time(self, data_duration_s: float) -> float | None:
        """Data duration / wall time (None without a positive wall time)."""
        w = self.wall_time_s
        return data_duration_s / w if np.isfinite(w) and w > 0 else None


@dataclass(frozen=True)
class AlignmentSummary:
    """The automatic choices of the initial alignment (``InitialState.info``; the full record is in ``extra``)."""

    state_time_s: float | None = None
    roll_pitch_heading_deg: tuple[float, ...] | None = None
    heading_source: str | None = None
    tilt_source: str | None = None
    sigma_heading_deg: float | None = None
    static_period_s: tuple[float, ...] | None = None
    #: roll/pitch sigma [deg]; "good" or "poor" (an ``AlignmentWarning`` was issued); in-motion windows [s]
    sigma_roll_pitch_deg: float | None = None
    quality: str | None = None
    tilt_window_s: tuple[float, ...] | None = None
    heading_window_s: tuple[float, ...] | None = None
    #: the heading's offset from the GNSS course by acceleration matching and its sigma [deg], when the heading
    #: uses it (``fgnav.ins.course_offset``; None: the course plus the stated mounting)
    course_offset_deg: float | None = None
    sigma_course_offset_deg: float | None = None
    #: the search of an unknown heading (``fgnav.backends.initial_heading``): its decision and the best heading's
    #: ln L lead over the median hypothesis (None: not searched)
    heading_search: str | None = None
    heading_search_loglik_gain: float | None = None

    @classmethod
    def from_info(cls, a: dict | None) -> AlignmentSummary | None:
        if not a:
            return None
        t = a.get("state_time_s")
        hs = a.get("heading_search") or {}
        return cls(None if t is None else float(t), _floats(a.get("roll_pitch_heading_deg")),
                   a.get("heading_source"), a.get("tilt_source"),
                   None if a.get("sigma_heading_deg") is None else float(a["sigma_heading_deg"]),
                   _floats(a.get("static_period_s")),
                   None if a.get("sigma_roll_pitch_deg") is None else float(a["sigma_roll_pitch_deg"]),
                   a.get("alignment_quality"), _floats(a.get("tilt_window_s")), _floats(a.get("heading_window_s")),
                   *_course_offset(a.get("course_offset")), hs.get("reason"), _opt_float(hs, "loglik_gain"))


def _course_offset(co: dict | None) -> tuple[float | None, float | None]:
    """(offset, sigma) [deg] of the alignment's course offset when the heading used it, else (None, None)."""
    if not co or not co.get("used") or co.get("offset_deg") is None:
        return None, None
    return float(co["offset_deg"]), float(co["sigma_deg"])


@dataclass(frozen=True)
class Installation:
    """Installation parameters the backend estimated (None: not estimated). Body frame FRD."""

    estimated: tuple[str, ...] = ()
    lever_arm_b_m: tuple[float, ...] | None = None
    lever_arm_sigma_b_m: tuple[float, ...] | None = None
    #: the smoothed lever arm (isam2's final smoothing, batch)
    lever_arm_smoothed_b_m: tuple[float, ...] | None = None
    mounting_rpy_deg: tuple[float, ...] | None = None
    mounting_sigma_deg: tuple[float, ...] | None = None
    nhc_point_b_m: tuple[float, ...] | None = None
    nhc_point_sigma_b_m: tuple[float, ...] | None = None

    @classmethod
    def from_info(cls, info: dict) -> Installation:
        est = list(info.get("estimated_installation") or [])
        if info.get("lever_arm_estimated_b_m") is not None and "lever_arm" not in est:
            est.append("lever_arm")
        return cls(tuple(est), _floats(info.get("lever_arm_estimated_b_m")), _floats(info.get("lever_arm_sigma_b_m")),
                   _floats(info.get("lever_arm_smoothed_b_m")), _floats(info.get("mounting_estimated_rpy_deg")),
                   _floats(info.get("mounting_sigma_deg")), _floats(info.get("nhc_point_estimated_b_m")),
                   _floats(info.get("nhc_point_sigma_b_m")))


@dataclass(frozen=True)
class ImuNoiseScaleInfo:
    """The adaptive IMU process-noise scale (:mod:`fgnav.aiding.noise_scale`): its ``final`` and ``max`` value
    (1: the stated noise), the ``window`` in GNSS position epochs (0: off) and ``history`` ((t_s, scale) after
    every change)."""

    final: float = 1.0
    max: float = 1.0
    window: int = 0
    history: tuple[tuple[float, float], ...] = ()

    @classmethod
    def from_info(cls, info: dict) -> ImuNoiseScaleInfo:
        d = info.get("imu_noise_scale") or {}
        return cls(float(d.get("final", 1.0)), float(d.get("max", 1.0)), int(d.get("block", 0)),
                   tuple((float(t), float(s)) for t, s in info.get("imu_noise_scale_history") or ()))


@dataclass(frozen=True)
class SecondPass:
    """The smoothers' second pass (:mod:`fgnav.backends.second_pass`): why it ran (``reasons``), the IMU noise
    scale it used (maximum likelihood; ``likelihood_scales``: the (scale, ln L) evaluated), the fixes left out by
    the last solve (judged by the previous smoothed solution), the number of solves after the first, and the
    first pass's largest adaptive scale and wall time [s]."""

    reasons: tuple[str, ...]
    imu_noise_scale: float
    likelihood_scales: tuple[tuple[float, float], ...]
    fixes_left_out: int
    solves: int
    first_pass_imu_noise_scale_max: float
    first_pass_wall_time_s: float

    @classmethod
    def from_info(cls, info: dict) -> SecondPass | None:
        d = info.get("second_pass")
        if not d:
            return None
        first = d.get("first_pass_imu_noise_scale") or {}
        return cls(tuple(d.get("reasons") or ()), float(d["imu_noise_scale"]),
                   tuple((float(a), float(b)) for a, b in d.get("likelihood_scales") or ()),
                   int(d.get("fixes_left_out", 0)), len(d.get("passes") or ()), float(first.get("max", 1.0)),
                   float(d.get("first_pass_wall_time_s", float("nan"))))


@dataclass(frozen=True)
class ConsiderSigma:
    """The consider term in the position sigmas (:mod:`fgnav.backends.consider`): the fixes' Gauss-Markov share
    ``fraction`` and correlation time ``tau_s`` [s], the fix interval [s], the fixes' white sigma north/east/up
    that bounds the Gauss-Markov variance [m] (None: too few fix pairs) and the median ratio of the reported to
    the estimator's own horizontal sigma."""

    fraction: float
    tau_s: float
    fix_interval_s: float
    white_sigma_ned_m: tuple[float, ...] | None
    median_horizontal_ratio: float | None

    @classmethod
    def from_info(cls, info: dict) -> ConsiderSigma | None:
        d = info.get("consider_sigma")
        if not d:
            return None
        r = d.get("median_horizontal_ratio")
        return cls(float(d["fraction"]), float(d["tau_s"]), float(d["fix_interval_s"]),
                   _floats(d.get("white_sigma_ned_m")), None if r is None else float(r))


@dataclass(frozen=True)
class TimeOffset:
    """The GNSS time-stamp offset (:mod:`fgnav.backends.time_offset`): ``source`` (``estimated``, ``stated``,
    ``off``, ``shared-clock``, ``not-searched``), the offset applied to the fixes' stamps [s] (t − offset), the
    search's estimate, curvature sigma and robust (sandwich) sigma [s] (None where no search ran), its
    log-likelihood gain over no offset, the number of EKF runs, and why it was or was not applied."""

    source: str
    offset_s: float
    estimate_s: float | None
    sigma_s: float | None
    sigma_robust_s: float | None
    loglik_gain: float | None
    runs: int
    reason: str

    @classmethod
    def from_info(cls, info: dict) -> TimeOffset | None:
        d = info.get("gnss_time_offset")
        if not d:
            return None
        return cls(str(d["source"]), float(d["offset_s"]), _opt_float(d, "estimate_s"), _opt_float(d, "sigma_s"),
                   _opt_float(d, "sigma_robust_s"), _opt_float(d, "loglik_gain"), len(d.get("evaluated") or ()),
                   str(d.get("reason", "")))


@dataclass(frozen=True)
class Divergence:
    """One divergence event: detected at ``t_detected_s`` for ``reason``; rows (``invalid_from_s``,
    ``t_detected_s``] are marked invalid; ``t_realigned_s``: where the re-initialisation started (None: none)."""

    t_detected_s: float
    reason: str
    invalid_from_s: float | None = None
    t_realigned_s: float | None = None

    @classmethod
    def from_info(cls, d: dict) -> Divergence:
        return cls(float(d["t_detected_s"]), str(d.get("reason", "")), _opt_float(d, "invalid_from_s"),
                   _opt_float(d, "t_realigned_s"))


@dataclass(frozen=True)
class RunInfo:
    """Everything a consumer needs from one backend call (module docstring).

    Attributes
    ----------
    counts : measurement counters (:class:`Counts`)
    timing : wall times and latency (:class:`Timing`)
    alignment : summary of the initial alignment (None if the backend did none, e.g. ``gnss``)
    installation : estimated installation parameters
    reinitialisations : re-alignments after a divergence
    divergences : the divergence events
    invalid_intervals_s : (t_from, t_to] intervals of output known to be wrong (``valid = False`` rows)
    invalid_rows : rows with ``valid = False``
    partial : the run was stopped by a signal (results so far); ``partial_output`` says which output
    output : row type (``epochs``, ``keyframes``, ``imu``), None where the backend does not say
    point : where the trajectory refers to (``imu``; ``antenna`` for the raw fixes)
    imu_noise_scale : the adaptive IMU noise scale (:class:`ImuNoiseScaleInfo`)
    second_pass : the smoothers' second pass (:class:`SecondPass`), None where none ran
    consider_sigma : the consider term in the position sigmas (:class:`ConsiderSigma`), None where not applied
    gnss_time_offset : the GNSS time-stamp offset applied to the fixes (:class:`TimeOffset`), None where the
        caller did not calibrate (a backend called directly)
    extra : every other ``info`` key, backend-specific
    """

    counts: Counts
    timing: Timing
    alignment: AlignmentSummary | None = None
    installation: Installation = field(default_factory=Installation)
    reinitialisations: int = 0
    divergences: tuple[Divergence, ...] = ()
    invalid_intervals_s: tuple[tuple[float, float], ...] = ()
    invalid_rows: int = 0
    partial: bool = False
    partial_output: str | None = None
    output: str | None = None
    point: str = POINT_IMU
    imu_noise_scale: ImuNoiseScaleInfo = field(default_factory=ImuNoiseScaleInfo)
    second_pass: SecondPass | None = None
    consider_sigma: ConsiderSigma | None = None
    gnss_time_offset: TimeOffset | None = None
    extra: dict = field(default_factory=dict, repr=False)

    @classmethod
    def from_info(cls, info: dict, wall_time_s: float = float("nan")) -> RunInfo:
        """The typed view of a backend's ``info`` dict (``wall_time_s``: ``Solution.wall_time_s``)."""
        causal = info.get("causal_wall_time_s", info.get("forward_wall_time_s"))
        timing = Timing(float(wall_time_s), None if causal is None else float(causal), Latency.from_info(info))
        return cls(counts=Counts.from_info(info), timing=timing,
                   alignment=AlignmentSummary.from_info(info.get("alignment")),
                   installation=Installation.from_info(info),
                   reinitialisations=int(info.get("reinitialisations", 0)),
                   divergences=tuple(Divergence.from_info(d) for d in info.get("divergences") or ()),
                   invalid_intervals_s=tuple((float(a), float(b)) for a, b in info.get("invalid_intervals_s") or ()),
                   invalid_rows=int(info.get("invalid_rows", 0)), partial=bool(info.get("partial", False)),
                   partial_output=info.get("partial_output"), output=info.get("output"),
                   point=info.get("point", POINT_IMU), imu_noise_scale=ImuNoiseScaleInfo.from_info(info),
                   second_pass=SecondPass.from_info(info), consider_sigma=ConsiderSigma.from_info(info),
                   gnss_time_offset=TimeOffset.from_info(info),
                   extra={k: v for k, v in info.items() if k not in _TYPED_KEYS})

    def summary_json(self) -> dict:
        """The ``run`` section of ``metrics.json``: every typed field except ``extra`` (JSON types)."""
        d = asdict(self)
        d.pop("extra")
        return d


__all__ = ["POINT_ANTENNA", "POINT_IMU", "AlignmentSummary", "ConsiderSigma", "Counts", "Divergence", "ImuNoiseScaleInfo", "Installation", "Latency", "RunInfo", "SecondPass",
           "TimeOffset", "Timing"]
