"""The GNSS time-stamp offset against the IMU clock (``[aiding.gnss] time_offset``), found from the data.

A receiver whose fixes are stamped ``δt`` late (t_stamp = t_true + δt: a logger's clock mapping, a phone's fix
latency) puts a moving antenna ``speed × δt`` behind where the stamp says: 3 m at 30 m/s and 0.1 s, a bias along
the track that no estimator fed with those stamps can see, since on a straight road it is indistinguishable from
the fixes' own slowly varying error. It shows in turns and speed changes, where the IMU says when the vehicle
turned: the fixes then disagree with the IMU's path, and a filter's GNSS innovations grow.

``"auto"`` (the default) estimates δt by maximum likelihood of those innovations (the prediction-error method,
as :func:`fgnav.backends.second_pass.ml_noise_scale` does for the IMU noise). The causal EKF runs on the first
:data:`WINDOW_S` of fixes with every fix re-stamped t − δt, every run from one initial state (the alignment of
the un-shifted data) and without the χ² gate, so that every run scores the same fixes; ln L(δt), the innovations'
Student-t log-likelihood (:func:`fgnav.backends.second_pass.gnss_log_likelihood_terms`), is searched from
δt = 0 in steps of :data:`STEP_S` while it rises, then refined at the vertex of the parabola through the best
three values (:func:`search_max`). The fixes' errors are correlated, so the curvature of ln L overstates the
evidence; the decision uses the sandwich sigma instead (:func:`sandwich_sigma_s`: the per-fix scores' long-run
variance over one correlation time ``correlated_tau_s``).

The estimate is applied (every fix re-stamped t − δt̂ for every navigation backend; the raw-fix baseline keeps the
receiver's stamps) only when it is clear and matters:

- |δt̂| ≥ :data:`Z_APPLY` sigmas (two-sided 0.1 %), the sigma being the larger of the sandwich and the curvature
  sigma, and
- |δt̂| × the fixes' median speed ≥ :data:`MIN_EFFECT_FRACTION` × their median horizontal sigma: an offset whose
  displacement is far inside the fix noise (a walker's decimetres) is not worth a correction that the innovations
  of a slow, shaking platform can fake.

Only the relative offset is observable. fgnav keeps the IMU clock (its output rows are IMU epochs) and moves the
fixes; when the truth is on the GNSS clock and the IMU stamps were the late ones (a logging delay), state that
delay as the IMU stream's ``time_offset_s`` instead.

A number states the offset (no search); ``"off"`` keeps the stamps. Datasets whose streams share one clock by
their format or origin, or whose offset is stated (``Dataset.meta[schema.GNSS_IMU_CLOCK_KEY]``: an integrated
GNSS/INS unit's log, fgnav's simulator sets, a stream's ``time_offset_s``) are not searched under ``"auto"``.
The search's runs and decision are in the run's ``info["gnss_time_offset"]`` (:class:`fgnav.results.TimeOffset`;
:func:`calibrate_time_offset`), with a warning naming the offset when one is applied.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field, replace

import numpy as np
import pandas as pd

from .. import schema as S
from ..config import Config
from ..frames import lla_to_ecef
from ..models.stream import fix_position_sigmas
from ..types import Dataset

#: fixes of the search's runs: the first this many seconds of them (an offset is one number for the whole drive)
WINDOW_S = 300.0
#: spacing of the search's grid [s]
STEP_S = 0.1
#: largest offset searched [s]
MAX_ABS_S = 1.0
#: the estimate is applied when it is this many robust sigmas from 0 (two-sided 0.1 % of a normal)
Z_APPLY = 3.29
#: smallest |δt̂| × median speed, as a share of the fixes' median horizontal sigma, to apply the estimate
MIN_EFFECT_FRACTION = 0.25
#: baseline of the fixes' speed where they carry no velocity [s]
SPEED_BASELINE_S = 10.0
#: fewest fixes in the window for a search
MIN_FIXES = 30


class TimeOffsetWarning(UserWarning):
    """The GNSS stamps were found offset from the IMU clock and corrected."""


@dataclass
class OffsetCalibration:
    """The outcome of :func:`calibrate_time_offset`: ``source`` ``"estimated"`` / ``"stated"`` / ``"off"`` /
    ``"shared-clock"`` / ``"stated-by-data"`` / ``"not-searched"``; ``offset_s`` the offset applied (fixes
    re-stamped t − offset) [s]; ``estimate_s`` the search's maximum, ``sigma_s`` its curvature sigma and
    ``sigma_robust_s`` its sandwich sigma [s]; ``loglik_gain`` ln L(δt̂) − ln L(0); ``evaluated`` [(δt, ln L)];
    ``window_s`` the searched span of fixes [s]; ``reason`` why the estimate was or was not applied."""

    source: str
    offset_s: float = 0.0
    estimate_s: float | None = None
    sigma_s: float | None = None
    loglik_gain: float | None = None
    evaluated: list = field(default_factory=list)
    window_s: float | None = None
    reason: str = ""
    wall_time_s: float = 0.0
    sigma_robust_s: float | None = None

    def as_info(self) -> dict:
        return {"source": self.source, "offset_s": self.offset_s, "estimate_s": self.estimate_s,
                "sigma_s": self.sigma_s, "loglik_gain": self.loglik_gain,
                "evaluated": [[float(a), float(b)] for a, b in self.evaluated], "window_s": self.window_s,
                "sigma_robust_s": self.sigma_robust_s, "reason": self.reason, "wall_time_s": self.wall_time_s}


def restamped(data: Dataset, offset_s: float) -> Dataset:
    """Copy of ``data`` with every fix re-stamped t − ``offset_s`` (the fixes' rows otherwise unchanged)."""
    if offset_s == 0.0:
        return data
    g = data.gnss.copy()
    g[S.T] = g[S.T].to_numpy(float) - float(offset_s)
    return replace(data, gnss=g)


def leading_window(data: Dataset, window_s: float) -> Dataset:
    """Copy of ``data`` cut to its first ``window_s`` of fixes (and the IMU rows up to the last of them plus one
    fix interval); the truth is dropped (the search never uses it)."""
    t_g = data.gnss[S.T].to_numpy(float)
    t_hi = t_g[0] + window_s
    if t_g[-1] <= t_hi:
        return replace(data, truth=None)
    t_imu_hi = t_hi + float(np.median(np.diff(t_g)))
    imu = data.imu.loc[data.imu[S.T].to_numpy(float) <= t_imu_hi].reset_index(drop=True)
    gnss = data.gnss.loc[t_g <= t_hi].reset_index(drop=True)
    odo = data.odometer
    if odo is not None:
        odo = odo.loc[odo[S.T].to_numpy(float) <= t_imu_hi].reset_index(drop=True)
    return replace(data, imu=imu, gnss=gnss, truth=None, odometer=odo,
                   outages=[(a, b) for a, b in data.outages if a <= t_imu_hi])


@dataclass(frozen=True)
class SearchResult:
    """:func:`search_max`'s answer: the maximiser [s], its parabola sigma [s] (None: no concave bracket) and the
    grid bracket (δt₋, δt₀, δt₊) around the best grid point (None at the edge of the search)."""

    estimate_s: float
    sigma_s: float | None
    bracket_s: tuple[float, float, float] | None


def search_max(loglik, step_s: float = STEP_S, max_abs_s: float = MAX_ABS_S) -> SearchResult:
    """The δt maximising ``loglik(δt)``: the grid k·``step_s`` walked from 0 uphill while it rises (|δt| ≤
    ``max_abs_s``), then the vertex of the parabola through the best grid value and its two neighbours (kept if it
    is better); σ = step / √(−second difference) from that parabola (None when it is not concave)."""
    f0, fp, fm = loglik(0.0), loglik(step_s), loglik(-step_s)
    k = 0
    if fp > f0 or fm > f0:
        d = 1 if fp >= fm else -1
        k = d
        while abs(k + d) * step_s <= max_abs_s + 1e-12 and loglik((k + d) * step_s) > loglik(k * step_s):
            k += d
    if abs(k) * step_s + step_s > max_abs_s + 1e-12:
        return SearchResult(k * step_s, None, None)   # at the edge of the search: no bracket
    bracket = ((k - 1) * step_s, k * step_s, (k + 1) * step_s)
    lo, mid, hi = (loglik(x) for x in bracket)
    second = lo - 2.0 * mid + hi
    if not np.isfinite(second) or second >= 0.0:
        return SearchResult(k * step_s, None, bracket)
    x_v = k * step_s + 0.5 * step_s * (lo - hi) / second  # vertex of the parabola through the three values
    best = x_v if loglik(x_v) > mid else k * step_s
    return SearchResult(best, float(step_s / np.sqrt(-second)), bracket)


def sandwich_sigma_s(terms: tuple, step_s: float, lag: int) -> float | None:
    """Robust sigma [s] of the maximum-likelihood offset from the per-fix ln L terms at the bracket (δt₋, δt₀,
    δt₊) of spacing ``step_s`` (three aligned arrays, one value per fix): σ² = J / H² (Huber 1967's sandwich for a
    likelihood that treats correlated innovations as independent), with H = −Σ_i ∂²l_i and J the Newey–West
    (1987) long-run variance of the per-fix scores s_i = ∂l_i (central differences) with Bartlett weights up to
    ``lag`` fixes. None when the curvature is not negative."""
    lo, mid, hi = (np.asarray(x, float) for x in terms)
    score = (hi - lo) / (2.0 * step_s)
    H = -float(np.sum(hi - 2.0 * mid + lo)) / step_s ** 2
    if not H > 0.0 or score.size < 2:
        return None
    u = score - score.mean()
    J = float(u @ u)
    for k in range(1, min(lag, u.size - 1) + 1):
        J += 2.0 * (1.0 - k / (lag + 1.0)) * float(u[k:] @ u[:-k])
    return float(np.sqrt(max(J, 0.0)) / H)


def _median_speed_mps(gnss) -> float:
    """Median horizontal speed of the fixes [m/s]: their velocity columns, else their displacement over
    :data:`SPEED_BASELINE_S` (3-D; over one fix interval a walker's 3-m fix noise would read as 4 m/s)."""
    if all(c in gnss.columns for c in S.VEL[:2]):
        v = np.hypot(*(gnss[c].to_numpy(float) for c in S.VEL[:2]))
        v = v[np.isfinite(v)]
        if v.size:
            return float(np.median(v))
    lla = gnss[[S.LAT, S.LON, S.H]].to_numpy(float)
    p = lla_to_ecef(np.radians(lla[:, 0]), np.radians(lla[:, 1]), lla[:, 2])
    t = gnss[S.T].to_numpy(float)
    j = np.searchsorted(t, t + SPEED_BASELINE_S)
    ok = j < t.size
    if not ok.any():
        return 0.0
    i, j = np.flatnonzero(ok), j[ok]
    return float(np.median(np.linalg.norm(p[j] - p[i], axis=1) / (t[j] - t[i])))


def _estimate(data: Dataset, cfg: Config) -> OffsetCalibration:
    """The search of the module docstring on ``data`` (already checked to hold enough fixes)."""
    from ..ins.alignment import align                 # noqa: PLC0415
    from . import get_backend                          # noqa: PLC0415 (the EKF module imports this package)
    from .second_pass import gnss_log_likelihood_terms  # noqa: PLC0415

    ekf = get_backend("ekf").__wrapped__               # the innovations only: no consider term, no search
    window = leading_window(data, WINDOW_S)
    c = replace(cfg, aiding=replace(cfg.aiding, gnss=replace(cfg.aiding.gnss, time_offset="off"),
                                    policy=replace(cfg.aiding.policy, gate_probability=0.0)))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")               # the run itself reports the alignment
        init = align(window, c)
    terms: dict[float, pd.Series] = {}

    def loglik(dt_s: float) -> float:
        key = round(float(dt_s), 9)
        if key not in terms:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")       # the search runs' own warnings are its business
                try:
                    t = gnss_log_likelihood_terms(ekf(restamped(window, key), c, False, init))
                    t.index = np.round(t.index.to_numpy(float) + key, 6)   # keyed by the fix's own stamp
                except (RuntimeError, ValueError, np.linalg.LinAlgError):
                    t = pd.Series(dtype=float)
                terms[key] = t
        t = terms[key]
        return float(t.sum()) if len(t) else -np.inf

    res = search_max(loglik)
    est = float(res.estimate_s)
    gain = loglik(est) - loglik(0.0)
    robust = None
    if res.bracket_s is not None:
        per = pd.concat([terms[round(x, 9)] for x in res.bracket_s], axis=1, join="inner").sort_index()
        lag = int(np.ceil(cfg.aiding.gnss.correlated_tau_s * max(data.gnss_rate_hz, 1e-3)))
        robust = sandwich_sigma_s(tuple(per[k].to_numpy() for k in per.columns), STEP_S, lag)
    span = float(window.gnss[S.T].iloc[-1] - window.gnss[S.T].iloc[0])
    out = OffsetCalibration("estimated", 0.0, est, res.sigma_s, float(gain),
                            sorted((k, float(v.sum()) if len(v) else -np.inf) for k, v in terms.items()), span,
                            sigma_robust_s=robust)
    sig_h = float(np.median(np.mean(fix_position_sigmas(data.gnss, cfg.aiding.gnss)[:, :2], axis=1)))
    effect_m = abs(est) * _median_speed_mps(data.gnss)
    # the decision's sigma: the sandwich's, never below the curvature's (a likelihood that treats the fixes as
    # independent already states the most evidence they can hold)
    sig = None if robust is None or res.sigma_s is None else max(robust, res.sigma_s)
    if sig is None or not abs(est) >= Z_APPLY * sig:
        rs = "none" if sig is None else f"{1e3 * sig:.0f} ms"
        out.reason = f"|estimate| {1e3 * abs(est):.0f} ms < {Z_APPLY} × its sigma ({rs}): not applied"
    elif effect_m < MIN_EFFECT_FRACTION * sig_h:
        out.reason = (f"displacement {effect_m:.2f} m (offset × median speed) < {MIN_EFFECT_FRACTION} × the fixes' "
                      f"median horizontal sigma {sig_h:.2f} m: not applied")
    else:
        out.offset_s = est
        out.reason = (f"{abs(est) / sig:.1f} sigmas, likelihood gain {gain:.1f}, displacement "
                      f"{effect_m:.2f} m: applied")
    return out


def calibrate_time_offset(data: Dataset, cfg: Config, *backends: str) -> tuple[Dataset, OffsetCalibration]:
    """``data`` with its fixes re-stamped by the GNSS time offset of ``aiding.gnss.time_offset`` (module
    docstring) and the calibration record, for a run of ``backends`` (nothing is done when they are all the
    raw-fix baseline); warns with the offset when an estimated one is applied."""
    from .consider import RAW_BACKENDS                # noqa: PLC0415 (a sibling module: no cycle, loaded lazily)

    tic = time.perf_counter()
    mode = cfg.aiding.gnss.time_offset
    if backends and all(b in RAW_BACKENDS for b in backends):
        cal = OffsetCalibration("off", reason="raw fixes only: the receiver's stamps")
    elif not isinstance(mode, str):
        cal = OffsetCalibration("stated", float(mode), reason="stated in aiding.gnss.time_offset")
    elif mode == "off":
        cal = OffsetCalibration("off", reason="aiding.gnss.time_offset = \"off\"")
    elif data.meta.get(S.GNSS_IMU_CLOCK_KEY) == S.CLOCK_SHARED:
        cal = OffsetCalibration("shared-clock", reason="the dataset's GNSS and IMU stamps come from one clock")
    elif data.meta.get(S.GNSS_IMU_CLOCK_KEY) == S.CLOCK_STATED:
        cal = OffsetCalibration("stated-by-data", reason="the offset between the dataset's streams is stated "
                                                         "(a stream's time_offset_s) and applied by its reader")
    elif len(data.gnss) < MIN_FIXES:
        cal = OffsetCalibration("not-searched", reason=f"fewer than {MIN_FIXES} fixes")
    else:
        cal = _estimate(data, cfg)
        if cal.offset_s != 0.0:
            sig = f" ± {1e3 * cal.sigma_robust_s:.0f}" if cal.sigma_robust_s is not None else ""
            warnings.warn(f"GNSS time stamps are {1e3 * cal.offset_s:+.0f}{sig} ms late against the IMU clock "
                          f"(maximum likelihood of the EKF's GNSS innovations over the first {cal.window_s:.0f} s "
                          f"of fixes, {len(cal.evaluated)} runs); every fix is re-stamped t − offset. Set "
                          f"[aiding.gnss] time_offset to a number to state it, \"off\" to keep the stamps",
                          TimeOffsetWarning, stacklevel=2)
    cal.wall_time_s = time.perf_counter() - tic
    return restamped(data, cal.offset_s), cal


__all__ = ["OffsetCalibration", "TimeOffsetWarning", "calibrate_time_offset",
           "leading_window", "restamped", "search_max"]
