"""Honest position sigmas for estimators that treat the GNSS fixes as white (``aiding.gnss.correlated_error =
"off"``, the default): every navigation backend's solution reports, per north/east/up axis,

    σ² = s² + Δσ²,   Δσ² = g² τ / (τ + r² Δt / (2 s²))      (:func:`fgnav.models.gnss_error.consider_gm_var`)

with s the estimator's own sigma, r the sigma of the latest fix it used (floored, scaled), Δt the fix interval, τ
the correlation time of the fixes' slowly varying error (``correlated_tau_s``) and g² its variance: what the
reported total r² leaves beyond the white variance w² that the fixes show, at most the share f
(``correlated_fraction``) of r² and f / (1 − f) times w² (:func:`fgnav.models.gnss_error.gm_var_bound`). w² per axis, at fix k, is ρ² r_k², the white share ρ² being
half the robust variance (1.4826 × MAD)² of the fixes' steps d_k = (fix_k − fix_{k−1}) − ∫ v dt (the solution's
velocity integrated over the interval, and the lever arm's turn: :func:`step_residuals`), each divided by its
fixes' reported sigma, over the last :data:`WINDOW_PAIRS` steps (causal; the share, not the level, so that a
canyon's larger sigmas count at once): over one fix interval the INS's displacement is accurate to far below the
fix noise, and the slow error barely changes.

The estimate is untouched: this is a consider term (an error source known to exist, not estimated), so the
sigmas cover the slowly varying fix error that averaging many fixes cannot remove. ``consider_correlated =
false`` keeps the estimator's own sigmas; the modes ``"fixed"`` / ``"reported"`` estimate the correlated error
and never get the term. The term is causal (the latest fix at or before each row, w² from the fixes up to it),
so ``fgnav replay`` gives its live rows the same sigmas as ``fgnav run`` (:class:`WhiteFromResiduals`).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd

from .. import schema as S
from ..config import Config
from ..frames import R_ecef_ned, lla_to_ecef
from ..models.gnss_error import consider_gm_var, gm_mode, gm_prior_var_diag, gm_prior_var_step, gm_var_bound
from ..models.stream import fix_position_sigmas
from ..rotations import euler_to_R
from ..types import Dataset, Solution

#: backends whose sigmas are the receiver's own (no averaging: nothing to add)
RAW_BACKENDS = ("gnss",)
#: consecutive fixes further apart than this many fix intervals give no step
PAIR_MAX_INTERVALS = 1.5
#: fewer steps than this in the window: no bound on g² yet (the reported share f alone)
MIN_PAIRS = 10
#: fix steps per w² estimate (the most recent ones; 5 min of 1-Hz fixes)
WINDOW_PAIRS = 300
#: w² is estimated at every this many fixes (fix rows k = 0, STRIDE, 2 STRIDE ...) and held until the next
STRIDE_FIXES = 10
#: solution rows per block where the term walks an IMU-rate solution (bounded temporaries)
CHUNK_ROWS = 1 << 15
#: estimates per block of the windowed median (bounds the temporary (block, 3, window) array: ≈ 7 MB)
BLOCK_FIXES = 1024
#: MAD -> standard deviation of a normal distribution
MAD_TO_SIGMA = 1.4826
#: relative standard error × √n of a variance from the MAD of n normal values: √(2 / 0.37), the MAD's
#: asymptotic efficiency being 37 % of the sample variance's (Huber & Ronchetti 2009 §5.1)
MAD_VAR_REL_SE = 2.32
#: standard errors added to the white variance estimate (:func:`white_var_trailing`)
WHITE_SE_MARGIN = 2.0


def step_residuals(fix_t_s: np.ndarray, fix_lla: np.ndarray, traj: pd.DataFrame, lever_b_m,
                   dt_fix_s: float) -> np.ndarray:
    """(m, 3) per fix k: its step from fix k − 1 minus the solution's over the same interval, north/east/down
    [m] at the antenna, d_k = (p_k − p_{k−1}) − ∫ v dt − (R_k − R_{k−1}) l (NaN for the first fix, across an
    outage — fixes more than :data:`PAIR_MAX_INTERVALS` intervals apart — and outside the solution's span).

    ``fix_t_s`` (m,) [s], ``fix_lla`` (m, 3) latitude, longitude [deg], height [m]; ``traj`` the solution rows
    (velocity and attitude, any rate: the velocity is integrated by trapezoids between the rows and linearly
    interpolated at the fix times); ``lever_b_m`` (3,) antenna from the IMU, body [m], or None. The solution's
    positions are not used: an update's pull towards its own fix does not enter d_k, which for fixes with white
    errors n_k is n_k − n_{k−1} (plus the slow error's change and the INS's own error over one interval)."""
    t_f = np.asarray(fix_t_s, float)
    m = len(t_f)
    out = np.full((m, 3), np.nan)
    t = traj[S.T].to_numpy(float)
    if m < 2 or len(t) < 2:
        return out
    lla = np.asarray(fix_lla, float)
    p = lla_to_ecef(np.radians(lla[:, 0]), np.radians(lla[:, 1]), lla[:, 2])
    C_ne = np.swapaxes(R_ecef_ned(np.radians(lla[:-1, 0]), np.radians(lla[:-1, 1])), -1, -2)
    step_fix = np.einsum("kij,kj->ki", C_ne, np.diff(p, axis=0))            # NED at fix k − 1
    at = np.column_stack([_integral_at(t, traj[c].to_numpy(float), t_f) * sign
                          for c, sign in zip(S.VEL, (1.0, 1.0, -1.0))])             # up -> down
    step = step_fix - np.diff(at, axis=0)
    if lever_b_m is not None:
        att = np.radians(np.column_stack([np.interp(t_f, t, traj[c].to_numpy(float)) for c in S.ATT[:2]]
                                         + [_interp_angle(t_f, t, traj[S.ATT[2]].to_numpy(float))]))
        arm = euler_to_R(att[:, 0], att[:, 1], att[:, 2]) @ np.asarray(lever_b_m, float)
        step -= np.diff(arm, axis=0)
    ok = (np.diff(t_f) <= PAIR_MAX_INTERVALS * dt_fix_s) & (t_f[:-1] >= t[0]) & (t_f[1:] <= t[-1])
    out[1:][ok] = step[ok]
    return out


def _integral_at(t: np.ndarray, y: np.ndarray, t_at: np.ndarray) -> np.ndarray:
    """∫ y dt from ``t[0]`` to each of ``t_at`` (trapezoids between the rows ``t``, ``y``; linear inside a row
    interval), :data:`CHUNK_ROWS` rows at a time (no full-length temporaries for an IMU-rate solution)."""
    out = np.full(len(t_at), np.nan)
    carry = 0.0
    for a in range(0, len(t) - 1, CHUNK_ROWS):
        b = min(len(t) - 1, a + CHUNK_ROWS)                      # rows a..b (the next chunk starts at b)
        cum = np.concatenate([[carry], carry + np.cumsum(0.5 * (y[a + 1:b + 1] + y[a:b]) * np.diff(t[a:b + 1]))])
        sel = (t_at >= t[a]) & (t_at <= t[b])
        out[sel] = np.interp(t_at[sel], t[a:b + 1], cum)
        carry = float(cum[-1])
    return out


def _interp_angle(t_new: np.ndarray, t: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """Heading [deg] interpolated across the ±180° wrap."""
    return np.degrees(np.interp(t_new, t, np.unwrap(np.radians(deg))))


def white_var_trailing(diffs_m: np.ndarray) -> np.ndarray:
    """(n, 3) white variance w² [m²] at each fix k from the finite differences ``diffs_m`` (n, 3)
    (:func:`step_residuals`, normalised) among the last :data:`WINDOW_PAIRS` up to fix k − k mod :data:`STRIDE_FIXES`:
    half the robust variance (1.4826 MAD)² (module docstring), taken at the upper end of its uncertainty:
    × (1 + :data:`WHITE_SE_MARGIN` · :data:`MAD_VAR_REL_SE` / √n) for n differences, so that fixes exactly as
    white as they report get no term from the estimate's sampling noise alone; NaN with fewer than
    :data:`MIN_PAIRS`. Causal: no difference after fix k enters it. The slow error's own change over one
    interval is in it too, g² (1 − e^(−Δt/τ)) ≈ g² Δt / τ: a small overestimate of w², which only loosens the
    bound of :func:`fgnav.models.gnss_error.gm_var_bound`."""
    d = np.asarray(diffs_m, float)
    n = len(d)
    pad = np.concatenate([np.full((WINDOW_PAIRS - 1, 3), np.nan), d])
    win_all = np.lib.stride_tricks.sliding_window_view(pad, WINDOW_PAIRS, axis=0)[::STRIDE_FIXES]
    est = np.full((len(win_all), 3), np.nan)
    for a in range(0, len(win_all), BLOCK_FIXES):
        est[a:a + BLOCK_FIXES] = _window_white_var(win_all[a:a + BLOCK_FIXES])
    return np.repeat(est, STRIDE_FIXES, axis=0)[:n]


def white_var_at(diffs_m: np.ndarray, k: int) -> np.ndarray:
    """(3,) the estimate of :func:`white_var_trailing` at fix ``k`` from the differences ``diffs_m`` (≥ k + 1,
    3) alone (one window: the replay's fix-by-fix form)."""
    kr = k - k % STRIDE_FIXES
    lo = max(0, kr - WINDOW_PAIRS + 1)
    win = np.concatenate([np.full((WINDOW_PAIRS - (kr + 1 - lo), 3), np.nan), np.asarray(diffs_m, float)[lo:kr + 1]])
    return _window_white_var(win.T[None])[0]


def _window_white_var(win: np.ndarray) -> np.ndarray:
    """(b, 3) half the robust variance of the finite values of each window ``win`` (b, 3, window); NaN with
    fewer than :data:`MIN_PAIRS`."""
    count = np.isfinite(win).sum(axis=2)
    med = _median_finite(win, count)
    mad = _median_finite(np.abs(win - med[..., None]), count)
    margin = 1.0 + WHITE_SE_MARGIN * MAD_VAR_REL_SE / np.sqrt(np.maximum(count, 1))
    return np.where(count >= MIN_PAIRS, (MAD_TO_SIGMA * mad) ** 2 / 2.0 * margin, np.nan)


def _median_finite(x: np.ndarray, count: np.ndarray) -> np.ndarray:
    """Median over the last axis of ``x`` of its ``count`` finite values (NaN sorts last; a sort is several
    times faster than ``np.nanmedian`` on many short rows); NaN where ``count`` is 0."""
    xs = np.sort(x, axis=-1)
    lo = np.clip((count - 1) // 2, 0, None)[..., None]
    hi = np.clip(count // 2, 0, None)[..., None]
    med = 0.5 * (np.take_along_axis(xs, lo, -1) + np.take_along_axis(xs, hi, -1))[..., 0]
    return np.where(count > 0, med, np.nan)


@dataclass(frozen=True)
class ConsiderSigmas:
    """The fixes of a run as the consider term needs them (module docstring).

    Attributes
    ----------
    fix_t_s : (m,) fix times [s], increasing
    fix_lla : (m, 3) fix latitude, longitude [deg], height [m]
    fix_var_m2 : (m, 3) fix variances north/east/up [m²] (floored, scaled)
    dt_fix_s : median fix interval [s]
    fraction : Gauss-Markov share f of the fix variance [-]
    tau_s : correlation time τ [s]
    white_var_m2 : (m, 3) white variance w² the fixes show, per fix [m²] (the white share of
        :func:`white_var_trailing` × r²; NaN: no bound on g² there)
    gm_var_m2 : (m, 3) the Gauss-Markov error's prior variance after each fix [m²]: the steady states
        :func:`fgnav.models.gnss_error.gm_var_bound` through the recursion of
        :func:`fgnav.models.gnss_error.gm_prior_var_diag` (a bias drawn under a worse sky decays with τ/2, it
        does not vanish when the receiver reports less)
    """

    fix_t_s: np.ndarray
    fix_lla: np.ndarray
    fix_var_m2: np.ndarray
    dt_fix_s: float
    fraction: float
    tau_s: float
    white_var_m2: np.ndarray
    gm_var_m2: np.ndarray

    @classmethod
    def for_run(cls, dataset: Dataset, cfg: Config) -> ConsiderSigmas | None:
        """The term for ``cfg`` on ``dataset``'s available fixes, w² unknown; None where it does not apply
        (switched off, the correlated error estimated, fewer than two fixes)."""
        gc = cfg.aiding.gnss
        if not gc.consider_correlated or gm_mode(gc) != "off":
            return None
        g = dataset.gnss_available()
        if len(g) < 2:
            return None
        t = g[S.T].to_numpy(float)
        dt = float(np.median(np.diff(t)))
        if not (np.isfinite(dt) and dt > 0):
            return None
        nan = np.full((len(t), 3), np.nan)
        return cls(t, g[[S.LAT, S.LON, S.H]].to_numpy(float), fix_position_sigmas(g, gc) ** 2, dt,
                   float(gc.correlated_fraction), float(gc.correlated_tau_s), nan, nan.copy()).with_white(nan)

    def steady_state(self, k, white_var_m2: np.ndarray) -> np.ndarray:
        """The Gauss-Markov steady state(s) Σ'_k [m²] of fix(es) ``k`` given their w²; NaN where w² is NaN
        (unknown: the fixes before :data:`MIN_PAIRS` steps; :meth:`gm_var` then assumes f r² for them
        alone, the track starts at the first known one)."""
        w2 = np.asarray(white_var_m2, float)
        return np.where(np.isfinite(w2), gm_var_bound(self.fix_var_m2[k], w2, self.fraction), np.nan)

    def gm_var(self, k) -> np.ndarray:
        """The Gauss-Markov variance [m²] of fix(es) ``k``: the tracked one, f r² where none is known yet."""
        M = self.gm_var_m2[k]
        return np.where(np.isfinite(M), M, self.fraction * self.fix_var_m2[k])

    def with_white(self, white_var_m2: np.ndarray) -> ConsiderSigmas:
        """This term with w² (m, 3) at every fix, and the Gauss-Markov variance that follows from it."""
        w2 = np.asarray(white_var_m2, float)
        sig = self.steady_state(slice(None), w2)
        return replace(self, white_var_m2=w2, gm_var_m2=gm_prior_var_diag(self.fix_t_s, sig, self.tau_s))

    def with_white_from(self, dataset: Dataset, traj: pd.DataFrame) -> ConsiderSigmas:
        """This term with w² at every fix from the fixes' steps against ``traj`` (``dataset``: its lever arm)."""
        return self.with_white(white_var_trailing(self.normalised_steps(dataset, traj)) * self.fix_var_m2)

    def normalised_steps(self, dataset: Dataset, traj: pd.DataFrame, rows=slice(None)) -> np.ndarray:
        """The fixes' :func:`step_residuals` against ``traj`` divided by √((r_k² + r_{k−1}²) / 2) (the white
        share's scale), for the fixes ``rows`` of :attr:`fix_t_s` (a contiguous slice)."""
        d = step_residuals(self.fix_t_s[rows], self.fix_lla[rows], traj, dataset.lever_arm_b_m, self.dt_fix_s)
        r2 = self.fix_var_m2[rows]
        d[1:] /= np.sqrt(0.5 * (r2[1:] + r2[:-1]))
        return d

    def sigmas(self, t_s: np.ndarray, sigma_m: np.ndarray) -> np.ndarray:
        """(n, 3) position sigmas [m] with the consider term, for rows at ``t_s`` (n,) [s] whose estimator sigmas
        are ``sigma_m`` (n, 3) north/east/up [m]; NaN stays NaN."""
        sig = np.asarray(sigma_m, float)
        k = np.clip(np.searchsorted(self.fix_t_s, np.asarray(t_s, float), side="right") - 1, 0, len(self.fix_t_s) - 1)
        s2 = sig**2
        return np.sqrt(s2 + consider_gm_var(s2, self.fix_var_m2[k], self.gm_var(k), self.dt_fix_s, self.tau_s))

    def apply(self, solution: Solution) -> None:
        """Replace ``solution``'s position sigma columns in place; ``info["consider_sigma"]`` records f, τ, Δt,
        the median w over the fixes and the median ratio of the new to the estimator's horizontal sigma."""
        traj = solution.traj
        t = traj[S.T].to_numpy(float)
        at = [traj.columns.get_loc(c) for c in S.POS_SIGMA]
        ratio = np.empty(len(t))
        for a in range(0, len(t), CHUNK_ROWS):              # bounded temporaries on an IMU-rate solution
            b = min(len(t), a + CHUNK_ROWS)
            sig = traj.iloc[a:b, at].to_numpy(float)
            got = self.sigmas(t[a:b], sig)
            traj.iloc[a:b, at] = got                        # in place: no second set of full-length columns
            with np.errstate(divide="ignore", invalid="ignore"):
                ratio[a:b] = np.hypot(got[:, 0], got[:, 1]) / np.hypot(sig[:, 0], sig[:, 1])
        ratio = ratio[np.isfinite(ratio)]
        w2 = self.white_var_m2
        white = ([float(v) for v in np.sqrt(np.nanmedian(w2, axis=0))]
                 if np.isfinite(w2).all(axis=1).any() else None)
        solution.info["consider_sigma"] = {"fraction": self.fraction, "tau_s": self.tau_s,
                                           "fix_interval_s": self.dt_fix_s, "white_sigma_ned_m": white,  # median
                                           "median_horizontal_ratio": float(np.median(ratio)) if ratio.size else None}


class WhiteFromResiduals:
    """:class:`ConsiderSigmas` as a replay goes: at each epoch with a fix, the fix's step against the rows since
    the previous fix epoch (:func:`step_residuals`), and w² at that fix from the steps so far — the values
    :meth:`ConsiderSigmas.with_white_from` gives the whole run at that fix (to rounding)."""

    def __init__(self, term: ConsiderSigmas, dataset: Dataset):
        m = len(term.fix_t_s)
        self.term = replace(term, white_var_m2=np.full((m, 3), np.nan), gm_var_m2=np.full((m, 3), np.nan))
        self.dataset = dataset
        self.steps = np.full((m, 3), np.nan)
        self.rows: list[pd.DataFrame] = []   # since the last fix epoch's last row (inclusive)
        self.n_tracked = 0           # fixes whose Gauss-Markov variance is final (their w² is)
        self._track(1)               # the first fix's w² is unknown (no step yet) whatever comes

    def add(self, rows: pd.DataFrame, gnss: bool) -> ConsiderSigmas:
        """Record an epoch's rows (estimator sigmas, before the term); ``gnss``: the epoch has a fix. Returns the
        term for the rows."""
        self.rows.append(rows)
        t_end = float(rows[S.T].iloc[-1])
        if gnss and len(self.rows) > 1:
            tm = self.term
            lo = int(np.searchsorted(tm.fix_t_s, float(self.rows[0][S.T].iloc[-1]), side="right")) - 1
            hi = int(np.searchsorted(tm.fix_t_s, t_end, side="right"))
            if lo >= 0 and hi - lo >= 2:
                d = tm.normalised_steps(self.dataset, pd.concat(self.rows, ignore_index=True), slice(lo, hi))
                for k in range(lo + 1, hi):        # every fix since the last epoch: its step (NaN across a gap)
                    if not np.isfinite(self.steps[k]).all():
                        self.steps[k] = d[k - lo]
                    tm.white_var_m2[k] = white_var_at(self.steps, k) * tm.fix_var_m2[k]
        if gnss:
            self.rows = [rows.iloc[-1:]]
        return self.term_at(t_end)

    def term_at(self, t_s: float) -> ConsiderSigmas:
        """The term for rows up to ``t_s`` [s]: the Gauss-Markov variance of every fix up to then (a fix the
        replay has no row for, e.g. before the alignment, has no w², as in the run)."""
        self._track(int(np.searchsorted(self.term.fix_t_s, t_s, side="right")))
        return self.term

    def _track(self, upto: int) -> None:
        """The Gauss-Markov variance of fixes [n_tracked, upto) (gm_prior_var_diag, one step at a time)."""
        tm = self.term
        for k in range(self.n_tracked, upto):
            prev = tm.gm_var_m2[k - 1] if k else None
            sig_prev = tm.steady_state(k - 1, tm.white_var_m2[k - 1]) if k else None
            tm.gm_var_m2[k] = gm_prior_var_step(prev, sig_prev, tm.steady_state(k, tm.white_var_m2[k]),
                                                tm.fix_t_s[k] - tm.fix_t_s[k - 1] if k else 0.0, tm.tau_s)
        self.n_tracked = max(self.n_tracked, upto)


def add_consider_sigmas(solution: Solution, dataset: Dataset, cfg: Config) -> Solution:
    """``solution`` (and its ``smoothed`` solution, under :func:`fgnav.backends.smoother_config`) with the
    consider term in its position sigmas (in place;
    returned for chaining; w² from each one's own residuals); unchanged for the raw-fixes baseline or where
    :meth:`ConsiderSigmas.for_run` is None."""
    if solution.backend in RAW_BACKENDS:
        return solution
    from . import smoother_config  # noqa: PLC0415 (the package imports this module lazily)

    # a smoothed solution (isam2's) ran with the smoothers' fix-error model, which may estimate the slow error
    for sol, c in ((solution, cfg), (solution.smoothed, smoother_config(cfg))):
        term = ConsiderSigmas.for_run(dataset, c) if sol is not None and len(sol.traj) else None
        if term is not None:
            term.with_white_from(dataset, sol.traj).apply(sol)
    return solution


__all__ = ["ConsiderSigmas", "MIN_PAIRS", "RAW_BACKENDS", "WINDOW_PAIRS", "WhiteFromResiduals", "add_consider_sigmas",
           "step_residuals", "white_var_at", "white_var_trailing"]
