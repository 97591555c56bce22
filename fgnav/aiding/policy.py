"""The aiding policy shared by every backend: divergence thresholds, gate-run resets and robust weights.

Both the EKF (:mod:`fgnav.backends.ekf`) and the factor graph (:mod:`fgnav.backends.graph`) read these; nothing here
depends on a backend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .noise_scale import ImuNoiseScale

#: a position / velocity standard deviation above this means the covariance has blown up [m], [m/s]
DIVERGED_POS_SIGMA_M = 1e4
DIVERGED_VEL_SIGMA_MPS = 1e3
#: floor of the robust weight (a singular S gives ‖ν‖_S = inf; R / w stays finite)
MIN_ROBUST_WEIGHT = 1e-6
#: a second gate-run reset this soon after the first is a divergence [s]
DIVERGENCE_WINDOW_S = 60.0
#: largest covariance scale λ of one re-admission (σ × 100): a state whose innovation needs more is inconsistent,
#: not uncertain (noisy KITTI needs up to 680, an IMU spike burst or saturation 10⁶)
INFLATE_MAX = 1e4
#: a bridged step longer than this (attitude σ growth 0.1 rad: the error state stops being small) re-initialises [s]
REINIT_GAP_S = 0.5
#: the error of bridging an IMU gap (a held sample, or a dropout filled by interpolation) is bounded by the change
#: of the vehicle's acceleration and turn rate over the gap (car: about 2 m/s² and 0.2 rad/s, a 90 deg turn in 8 s)
BRIDGE_ACC_MPS2 = 2.0
BRIDGE_RATE_RADPS = 0.2



#: ``chi2_quantile`` of the default gate probability and of the median (the noise scale's), as
#: ``scipy.special.gammaincinv`` gives them (bit for bit: tests/test_aiding_policy.py), so that a run with the defaults
#: does not import ``scipy.special`` (≈ 0.3 s: its array-API layer imports ``numpy.f2py``)
_CHI2_KNOWN = {
    (0.5, 1): 0.454936423119572, (0.5, 2): 1.386294361119891, (0.5, 3): 2.3659738843753377,
    (0.5, 4): 3.3566939800333224, (0.5, 5): 4.351460191095526, (0.5, 6): 5.348120627447118,
    (0.9999, 1): 15.136705226623606, (0.9999, 2): 18.420680743952584, (0.9999, 3): 21.107513466160444,
    (0.9999, 4): 23.512742444991076, (0.9999, 5): 25.74483195905612, (0.9999, 6): 27.85634123601417,
}


def chi2_quantile(p: float, dof: int) -> float:
    """The chi-square quantile of probability ``p`` with ``dof`` degrees of freedom: ``2 · P⁻¹(dof/2, p)``, P the
    regularised lower incomplete gamma function (the formula of ``scipy.stats.chi2.ppf``, bit for bit, without
    importing ``scipy.stats``: half a second and tens of MB at start-up; the usual values from
    :data:`_CHI2_KNOWN`)."""
    known = _CHI2_KNOWN.get((p, dof))
    if known is not None:
        return known
    from scipy.special import gammaincinv  # noqa: PLC0415 (deferred: see _CHI2_KNOWN)

    return float(2.0 * gammaincinv(dof / 2.0, p))


class DivergenceWarning(UserWarning):
    """The filter diverged (NaN, covariance blow-up, repeated gate-run resets, IMU gap) and was re-initialised."""


def bridge_growth(gap_s: float) -> tuple[float, float, float]:
    """Variances added per axis for an IMU gap of ``gap_s`` [s] (:data:`BRIDGE_ACC_MPS2`, :data:`BRIDGE_RATE_RADPS`):
    position (½ a g²)² [m²], velocity (a g)² [m²/s²], attitude (ω g)² [rad²]; the EKF adds them to P, the graph
    spreads them over the keyframe interval as extra white-noise density."""
    g = float(gap_s)
    return (0.5 * BRIDGE_ACC_MPS2 * g**2) ** 2, (BRIDGE_ACC_MPS2 * g) ** 2, (BRIDGE_RATE_RADPS * g) ** 2


def book_gate_reset(reset_times: list, invalid: list, t_gnss_ok_s: float, t_s: float) -> bool:
    """Record a gate-run reset at ``t_s`` (shared by the EKF and the graph): the output since the last gated fix
    ``t_gnss_ok_s`` was wrong (appended to ``invalid``). Returns True when a reset at an earlier epoch lies within
    DIVERGENCE_WINDOW_S, i.e. the previous reset did not hold (lockout → re-initialisation)."""
    if reset_times and reset_times[-1] == t_s:
        return False                                        # pos and vel reset at the same epoch
    lockout = any(t_s - DIVERGENCE_WINDOW_S <= r < t_s for r in reset_times)
    reset_times.append(t_s)
    invalid.append((t_gnss_ok_s, t_s))
    return lockout


def nis_matching_scale(r: np.ndarray, P: np.ndarray, R: np.ndarray) -> float | None:
    """The smallest λ in [1, INFLATE_MAX] with rᵀ (λ P + R)⁻¹ r ≤ dim (bisection in log λ; Groves 2013 §17.3.2,
    covariance scaling on an innovation the filter cannot explain): the scale of the state covariance ``P``
    (m, m, in measurement space) that makes innovation ``r`` (m,) plausible with the measurement covariance ``R``
    (m, m); None if even INFLATE_MAX does not (the state is inconsistent)."""
    def nis(lam: float) -> float:
        try:
            return float(r @ np.linalg.solve(lam * P + R, r))
        except np.linalg.LinAlgError:
            return np.inf

    lo, hi = 1.0, INFLATE_MAX
    if nis(lo) <= r.size:
        return lo
    if nis(hi) > r.size:
        return None
    for _ in range(40):
        mid = float(np.sqrt(lo * hi))
        lo, hi = (mid, hi) if nis(mid) > r.size else (lo, mid)
    return hi


def robust_weight(kernel: str, r: float, k: float) -> float:
    """M-estimator weight w(r) of the normalised innovation norm ``r`` = √(νᵀ S⁻¹ ν) (dimensionless).

    Huber: w = 1 for r ≤ k, k / r above; Cauchy: w = 1 / (1 + (r / k)²) (Zhang 1997, "Parameter estimation
    techniques", Table 1; the weights of GTSAM's ``mEstimator.Huber`` / ``Cauchy``); ``none``: w = 1.
    """
    if kernel == "huber":
        return 1.0 if r <= k else k / r
    if kernel == "cauchy":
        return 1.0 / (1.0 + (r / k) ** 2)
    return 1.0


#: measurement kinds whose repeated rejection means the estimator, not the sensor, is wrong (absolute aiding):
#: after a run of rejections they are re-admitted. A constraint (ZUPT, NHC, height) may legitimately not hold
#: for a while (a creeping car, a skid), so its rejections never re-admit it.
READMIT_KINDS = ("gnss_pos", "gnss_vel")
#: measurement dimensions the gate has thresholds for
GATE_DIMS = (1, 2, 3, 4, 5, 6)


def counter_key(kind: str, source: str | None = None) -> str:
    """The one counter prefix of a measurement: its kind, ZUPTs by source (``zupt_imu_still``, ``zupt_gnss_speed``)."""
    return f"{kind}_{source}" if kind == "zupt" and source else kind


@dataclass(frozen=True)
class GateDecision:
    """What the policy decided for one measurement.

    accepted : use it
    readmitted : accepted although it failed the gate, because the run of rejections of its kind reached
        ``readmit_after`` (the estimator must make room for it: the EKF inflates the measured states' covariance)
    weight : robust M-estimator weight in (0, 1] (the measurement covariance is divided by it)
    """

    accepted: bool
    readmitted: bool = False
    weight: float = 1.0


class AidingPolicy:
    """The one gating / robust-weighting / re-admission policy of every backend, with one set of counters.

    Gate: a measurement with normalised innovation squared ``nis`` = νᵀ S⁻¹ ν above the χ²(dim) quantile of
    ``gate_probability`` fails (``gate_probability = 0``: no gate). Re-admission: after ``readmit_after``
    consecutive failures of a :data:`READMIT_KINDS` kind, its next failure is accepted (``readmitted``) and booked
    as a gate-run reset (:meth:`book_reset`); a second one within DIVERGENCE_WINDOW_S is a lock-out, i.e. a
    divergence. Robust weight (accepted and not re-admitted): the kind's kernel (``[aiding.policy]``) of √nis.
    ``t_gnss_ok_s``: the last GNSS measurement that passed the gate (where the output became wrong before a reset).

    Counters (``counts``): ``<key>_accepted`` (re-admitted ones included), ``<key>_rejected``, ``<key>_readmitted``,
    ``<key>_downweighted`` with ``key`` from :func:`counter_key`; backends add their own ``<key>_<reason>`` skips
    through :meth:`count`.
    """

    def __init__(self, cfg, t0_s: float):
        """``cfg``: :class:`fgnav.config.AidingPolicyConfig`; ``t0_s``: the start (alignment) time [s]."""
        self.cfg = cfg
        self.readmit_after = int(cfg.readmit_after)
        p = float(cfg.gate_probability)
        self.chi2 = {d: chi2_quantile(p, d) for d in GATE_DIMS} if p > 0 else {}
        self.counts: dict[str, int] = {}
        #: the adaptive IMU noise scale (:mod:`fgnav.aiding.noise_scale`) the backend feeds with its GNSS
        #: innovations: above 1 once they have shown the IMU worse than stated, which enables the drift re-admission
        self.noise_scale = ImuNoiseScale(cfg.adapt_imu_noise_block)
        self.restart(t0_s)

    def restart(self, t0_s: float) -> None:
        """Forget runs and resets (a re-initialisation at ``t0_s``); the counters stay."""
        self.runs: dict[str, int] = {}
        self._rejected: dict[str, list] = {}     # kind -> [(t, ν, R)] of its current run of rejections
        self.reset_times: list[float] = []
        self.lockout = False
        self.lockout_reason = ""
        self.t_gnss_ok_s = float(t0_s)

    def count(self, key: str, n: int = 1) -> None:
        self.counts[key] = self.counts.get(key, 0) + n

    def passes(self, nis: float, dim: int) -> bool:
        """True if ``nis`` passes the χ²(``dim``) gate (always without a gate)."""
        return not self.chi2 or nis <= self.chi2[dim]

    def decide(self, kind: str, nis: float, dim: int, t_s: float, key: str | None = None,
               innovation: tuple | None = None) -> GateDecision:
        """Gate, re-admit and weight one measurement of ``kind`` at ``t_s`` (counted under ``key``, default
        ``kind``). ``innovation``: (ν (m,), R (m, m)) of a GNSS kind, for the drift test of a run of rejections
        (:meth:`_run_drifts`)."""
        key = key or kind
        if not self.passes(nis, dim):
            run = self.runs.get(kind, 0) + 1
            drifts = self._run_drifts(kind, t_s, innovation)
            if kind in READMIT_KINDS and (run > self.readmit_after or drifts):
                self.runs[kind] = 0
                self._rejected.pop(kind, None)
                if drifts:
                    self.count(f"{key}_readmitted_drift")
                self.count(f"{key}_readmitted")
                self.count(f"{key}_accepted")
                return GateDecision(True, readmitted=True)
            self.runs[kind] = run
            self.count(f"{key}_rejected")
            return GateDecision(False)
        self.runs[kind] = 0
        self._rejected.pop(kind, None)
        if kind in READMIT_KINDS:
            self.t_gnss_ok_s = float(t_s)
        kernel, k = self.cfg.kernel_of(kind)
        w = 1.0
        if kernel != "none":
            w = max(robust_weight(kernel, float(np.sqrt(nis)), k), MIN_ROBUST_WEIGHT)
            if w < 1.0:
                self.count(f"{key}_downweighted")
        self.count(f"{key}_accepted")
        return GateDecision(True, weight=w)

    def _run_drifts(self, kind: str, t_s: float, innovation: tuple | None) -> bool:
        """Whether the run of rejected innovations of ``kind`` (this one included) grows like an estimator error.

        A fix plateau (multipath, a jump) leaves the rejected innovations ν_j ≈ constant: the estimator follows the
        true motion, the fixes stay offset; a wrong propagation (a heading or velocity error) makes them grow,
        ν_j ≈ a + b t_j. With at least ``readmit_drift_after`` rejections (0: never), the least-squares slope
        b = Σ (t_j − t̄) ν_j / S_tt, S_tt = Σ (t_j − t̄)², has covariance R̄ / S_tt under fix noise R̄ (the run's
        mean fix covariance); the run drifts when S_tt bᵀ R̄⁻¹ b exceeds the gate's χ²(m) quantile and the
        innovations grow away from the estimate (b · ν̄ > 0).
        """
        n_min = self.cfg.readmit_drift_after
        if not n_min or innovation is None or kind not in READMIT_KINDS or not self.chi2 or self.noise_scale.scale <= 1:
            return False
        nu, R_ = (np.asarray(a, float) for a in innovation)
        run = self._rejected.setdefault(kind, [])
        if run and run[-1][1].shape != nu.shape:
            run.clear()
        run.append((float(t_s), nu, R_))
        if len(run) < n_min:
            return False
        t = np.array([r[0] for r in run])
        V = np.vstack([r[1] for r in run])
        R_mean = np.mean([r[2] for r in run], axis=0)
        dt = t - t.mean()
        s_tt = float(dt @ dt)
        if s_tt <= 0:
            return False
        b = dt @ V / s_tt
        try:
            stat = s_tt * float(b @ np.linalg.solve(R_mean, b))
        except np.linalg.LinAlgError:
            return False
        return stat > self.chi2[nu.size] and float(b @ V.mean(axis=0)) > 0

    def book_reset(self, t_s: float, invalid: list, explained: bool | None = None) -> None:
        """A re-admission at ``t_s``: the output since :attr:`t_gnss_ok_s` was wrong (appended to ``invalid``).

        ``explained``: whether the backend's covariance scaling (EKF P ← λ P, graph: weakened link) found a scale
        below :data:`INFLATE_MAX` that makes the innovation plausible. True: the state is uncertain, not
        inconsistent, and keeps running; False: still inconsistent after the largest inflation — a divergence
        (:attr:`lockout`) at once; None (no scaling possible): :attr:`lockout` when an earlier reset lies within
        DIVERGENCE_WINDOW_S (:func:`book_gate_reset`)."""
        t_ok = self.t_gnss_ok_s
        lockout = book_gate_reset(self.reset_times, invalid, t_ok, t_s)
        if explained is False and not self.lockout:
            self.lockout_reason = (f"GNSS re-admitted at t = {t_s:.3f} s after {self.readmit_after} rejections "
                                   f"(last accepted fix t = {t_ok:.3f} s) inconsistent even with the covariance "
                                   f"scaled by {INFLATE_MAX:g}")
        elif explained is None and lockout and not self.lockout:
            self.lockout_reason = (f"a second GNSS gate-run reset within {DIVERGENCE_WINDOW_S:g} s (t = {t_s:.3f} "
                                   f"s): the reset onto the fixes did not hold")
        self.lockout |= (lockout if explained is None else not explained)

    def lockout_cause(self) -> bool | str:
        """False, or the one-line reason of the lock-out (for :func:`divergence_reason`)."""
        return (self.lockout_reason or True) if self.lockout else False

    def summary(self) -> dict:
        """``accepted`` / ``rejected`` / ``readmitted`` / ``downweighted`` counts per key (the metrics' naming)."""
        out: dict[str, dict[str, int]] = {"accepted": {}, "rejected": {}, "readmitted": {}, "downweighted": {}}
        for k, v in sorted(self.counts.items()):
            for what in out:
                if k.endswith(f"_{what}"):
                    out[what][k[: -len(what) - 1]] = v
        return out


def divergence_reason(finite: bool, var_pos: np.ndarray, var_vel: np.ndarray, lockout: bool | str) -> str | None:
    """Why an estimator must be re-initialised, or None (the same tests for every backend).

    finite : state and covariance free of NaN/inf
    var_pos, var_vel : (3,) position / velocity variances [m²], [(m/s)²]
    lockout : a lock-out (:meth:`AidingPolicy.book_reset`): True, or its one-line reason
    """
    if not finite:
        return "NaN/inf in the state or its covariance"
    var_pos, var_vel = np.asarray(var_pos), np.asarray(var_vel)
    if min(var_pos.min(), var_vel.min()) < 0:
        return "negative variance in the covariance"
    if var_pos.max() > DIVERGED_POS_SIGMA_M**2 or var_vel.max() > DIVERGED_VEL_SIGMA_MPS**2:
        return (f"covariance blow-up (position sigma {np.sqrt(np.max(var_pos)):.3g} m, velocity sigma "
                f"{np.sqrt(np.max(var_vel)):.3g} m/s)")
    if lockout:
        return (lockout if isinstance(lockout, str) else
                f"a second GNSS gate-run reset within {DIVERGENCE_WINDOW_S:g} s: the reset onto the fixes did not hold")
    return None


def constraint_skip(m, speed_mps: float, zupt_used: bool, cc) -> str | None:
    """Why constraint measurement ``m`` is not applied at this epoch (one rule set for every backend), or None.

    - an IMU-stillness ZUPT or a ZARU while the estimator's own speed exceeds ``zupt_imu_max_speed_mps``
      (a vibration-free steady drive looks still to an IMU): ``"speed_gated"``;
    - an NHC at an epoch that applied a ZUPT (at rest the NHC adds nothing and its point velocity is noise):
      ``"dropped_at_zupt"``.

    ``cc``: ``aiding.constraints``. The counter is ``<counter_key>_<reason>``.
    """
    if (m.kind == "zaru" or (m.kind == "zupt" and getattr(m, "source", None) == "imu_still")) \
            and speed_mps > cc.zupt_imu_max_speed_mps:
        return "speed_gated"
    if m.kind == "nhc" and zupt_used:
        return "dropped_at_zupt"
    return None
