"""The smoothers' second pass: the whole drive solved again with what the first pass learnt (``ekf-rts``,
``batch`` and the end-of-run smoothing of ``isam2``, whose causal output stays the first pass's;
``aiding.policy.smoother_second_pass``).

A causal pass makes two decisions it cannot revisit. It learns the IMU noise only after its innovations have shown
it too small (:mod:`fgnav.aiding.noise_scale`: the IMU factors / process noise before that carry the stated noise),
and it gates the fixes against its own prediction: once it is over-confident it rejects good fixes, and a
re-admission then cuts its IMU link (the graph's weakened link, the EKF's P inflation). A smoother built on that
pass inherits both — on the KITTI drive of the gtsam wheel, whose IMU misses 8–12° of some turns, the smoothers
ended 1.7–4.2 m off with 1.5-m white fixes; with the noise known beforehand and no causal gate they reach ~0.8 m.

When the first pass found the IMU noisier than stated (its adaptive scale rose above 1) or had to re-admit GNSS
after a run of rejections, the smoother runs once more on the same data:

- the fixes are judged by the first pass's *smoothed* solution, which has seen the whole drive, instead of a
  causal prediction: a fix whose position differs from the smoothed antenna position by more than the gate,
  d² = Σ_axes e² / (σ_fix² + σ_smoothed²) > χ²(3, ``gate_probability``), is left out, and the second pass runs
  without the χ² gate (no rejection runs, no re-admission, no cut links);
- the IMU noise for the whole drive is one scale ``s`` of the stated noise (white-noise densities and bias /
  scale-factor random walks × ``s``, steady-state sigmas × √s, as
  :func:`fgnav.aiding.noise_scale.scaled_process_noise`), chosen by maximum likelihood of the GNSS innovations
  (the prediction-error decomposition, Schweppe 1965; Mehra 1970): the causal EKF without a gate runs on the kept
  fixes at s = s₀·√10^j, s₀ = the first pass's largest adaptive scale, and the innovations' log-likelihood under
  a multivariate Student t (robust to the heavy tails of real fix errors; ν = ``ML_T_DOF``),
  ln L(s) = Σ_fixes [−½ ln det S − (ν + m)/2 · ln(1 + rᵀ S⁻¹ r / ν)] (m the fix's dimension, r its innovation,
  det S from the innovation sigmas: the product of the diagonal, an upper bound), is climbed up or down half a
  decade at a time to its maximum (:func:`ml_noise_scale`;
  one EKF run per step, for the batch too: both backends share the noise model); the adaptive scale keeps running
  on top of it;
- a second solve whose smoothed solution leaves out different fixes is followed by one more with those.

Both passes' decisions are in ``info["second_pass"]``; ``wall_time_s`` covers both.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import replace

import numpy as np
import pandas as pd

from .. import schema as S
from ..aiding.noise_scale import SCALE_MAX
from ..aiding.policy import chi2_quantile
from ..config import Config
from ..evaluation.errors import POS_ERR, compute_errors
from ..models.stream import fix_position_sigmas
from ..types import Dataset, Solution

#: a first pass whose adaptive IMU noise scale stayed below this is taken as consistent (no second pass)
SCALE_TRIGGER = 1.0
#: most passes after the first: each judges the fixes by the previous smoothed solution, until the left-out fixes
#: and the noise stop changing
MAX_EXTRA_PASSES = 2
#: the maximum-likelihood scale search's step (half a decade)
ML_STEP = float(np.sqrt(10.0))
#: degrees of freedom of the innovations' Student t in the likelihood (Lange, Little & Taylor 1989: ν ≈ 4 bounds
#: the pull of heavy-tailed fix errors; a Gaussian likelihood let the urban multipath of nagoya-ln200 drive the
#: scale to 7.5e5, as a Gaussian gains more from larger S on its few large innovations than ln det S costs)
ML_T_DOF = 4.0


def second_pass_reasons(first: Solution) -> list[str]:
    """Why ``first`` (a smoother's first-pass solution) should be solved again; empty: it is final. A first pass
    that re-initialised is final: its chain was cut at a fault (an IMU gap, a spike burst) whose rows it marked
    invalid, and a gate-free solve would run through the fault instead."""
    ri = first.run_info
    if ri.reinitialisations:
        return []
    out = []
    if ri.imu_noise_scale.max > SCALE_TRIGGER:
        out.append(f"IMU noise scale rose to {ri.imu_noise_scale.max:.3g}")
    n_reset = sum(ri.counts.gate_resets.get(k, 0) for k in ("gnss_pos", "gnss_vel"))
    if n_reset:
        out.append(f"{n_reset} GNSS re-admission(s) after runs of rejections")
    return out


def _fix_residuals(dataset: Dataset, traj: pd.DataFrame) -> pd.DataFrame:
    """fix − solution at the antenna (IMU point without a lever arm), north/east/up [m] (:data:`POS_ERR`), at the
    times ``t_s`` of ``dataset.gnss``'s fixes inside the solution's span: :func:`fgnav.evaluation.errors.
    compute_errors` with the fixes as the solution and ``traj`` as the reference; empty where nothing overlaps."""
    g = dataset.gnss
    if len(g) == 0 or len(traj) < 2:
        return pd.DataFrame(columns=[S.T, *POS_ERR])
    fixes = g.assign(**{c: np.nan for c in S.SOLUTION_COLUMNS if c not in g.columns})[S.SOLUTION_COLUMNS]
    lever = dataset.lever_arm_b_m
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")          # evaluation warnings about the reference do not apply here
        return compute_errors(fixes, traj, point="antenna" if lever is not None else "imu",
                              antenna_lever_arm_b_m=lever)


def fixes_off_smoothed(dataset: Dataset, cfg: Config, smoothed: Solution) -> np.ndarray:
    """Rows of ``dataset.gnss`` (bool, its length) whose position disagrees with ``smoothed`` at the antenna
    beyond the χ²(3) gate of ``aiding.policy.gate_probability`` (module docstring; fix sigmas with the configured
    floor and scale, the smoothed sigmas interpolated at the fix times). Fixes outside the smoothed span, or
    without a smoothed position there, are kept."""
    g = dataset.gnss
    bad = np.zeros(len(g), bool)
    p = cfg.aiding.policy.gate_probability
    traj = smoothed.traj
    if p <= 0 or len(g) == 0 or len(traj) < 2:
        return bad
    err = _fix_residuals(dataset, traj)
    if not len(err):
        return bad
    t_fix = g[S.T].to_numpy(float)
    rows = np.searchsorted(t_fix, err[S.T].to_numpy(float))
    rows = np.clip(rows, 0, len(g) - 1)
    gc = cfg.aiding.gnss
    sig_fix = fix_position_sigmas(g, gc)[rows]
    t_sm = traj[S.T].to_numpy(float)
    sig_sm = np.column_stack([np.interp(err[S.T].to_numpy(float), t_sm, traj[c].to_numpy(float))
                              for c in S.POS_SIGMA])
    e = err[POS_ERR].to_numpy(float)
    d2 = np.sum(e**2 / (sig_fix**2 + np.nan_to_num(sig_sm, nan=0.0) ** 2), axis=1)
    bad[rows] = np.isfinite(d2) & (d2 > chi2_quantile(p, 3))
    return bad


def second_pass_config(cfg: Config, scale: float) -> Config:
    """``cfg`` with the IMU noise × ``scale`` (densities; sigmas × √scale, as the adaptive scale does) and no χ²
    gate (the fixes were judged against the first smoothed pass)."""
    r = float(np.sqrt(max(scale, 1.0)))
    imu = cfg.imu
    imu = replace(imu, noise_inflation=imu.noise_inflation * r,
                  gyro_bias_sigma_deg_per_h=imu.gyro_bias_sigma_deg_per_h * r,
                  acc_bias_sigma_mg=imu.acc_bias_sigma_mg * r,
                  gyro_sf_sigma_ppm=imu.gyro_sf_sigma_ppm * r, acc_sf_sigma_ppm=imu.acc_sf_sigma_ppm * r)
    policy = replace(cfg.aiding.policy, gate_probability=0.0)
    return replace(cfg, imu=imu, aiding=replace(cfg.aiding, policy=policy))


def gnss_log_likelihood_terms(sol: Solution) -> pd.Series:
    """Per GNSS epoch (index ``t_s``, time order), the ln L term of its innovations (position and velocity
    summed) under a multivariate Student t of ``ML_T_DOF`` degrees of freedom (module docstring, up to a
    constant); empty without any."""
    inn = sol.innovations
    if inn is None or not len(inn):
        return pd.Series(dtype=float)
    g = inn[inn["kind"].isin(("gnss_pos", "gnss_vel"))]
    if not len(g):
        return pd.Series(dtype=float)
    per = g.groupby([S.T, "kind"], sort=False)
    log_det = per["sigma"].apply(lambda x: float(np.sum(np.log(np.asarray(x, float) ** 2)))).to_numpy()
    nis, m = per["nis"].first().to_numpy(float), per["sigma"].size().to_numpy(float)
    nu = ML_T_DOF
    terms = pd.Series(-0.5 * log_det - 0.5 * (nu + m) * np.log1p(nis / nu),
                      index=per.size().index.get_level_values(0))
    return terms.groupby(level=0).sum().sort_index()


def gnss_log_likelihood(sol: Solution) -> float:
    """ln L of the GNSS innovations of a causal run (the sum of :func:`gnss_log_likelihood_terms`); −inf without
    any."""
    terms = gnss_log_likelihood_terms(sol)
    return float(terms.sum()) if len(terms) else -np.inf


def ml_noise_scale(dataset: Dataset, cfg: Config, s0: float) -> tuple[float, list[tuple[float, float]]]:
    """The IMU noise scale of largest GNSS-innovation likelihood (module docstring), climbing from ``s0`` in
    half-decade steps inside [1, ``SCALE_MAX``]; returns (s, [(s, ln L) evaluated])."""
    from . import get_backend  # noqa: PLC0415 (the catalogue's lazy entry: the EKF module imports this one)

    ekf = get_backend("ekf").__wrapped__   # the innovations only: no consider term on its sigmas
    seen: dict[float, float] = {}

    def loglik(sc: float) -> float:
        if sc not in seen:
            c = second_pass_config(cfg, sc)
            c = replace(c, aiding=replace(c.aiding, policy=replace(c.aiding.policy, adapt_imu_noise_block=0)))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")      # the likelihood runs' own warnings are the search's business
                seen[sc] = gnss_log_likelihood(ekf(dataset, c, False))
        return seen[sc]

    s = float(np.clip(s0, 1.0, SCALE_MAX))
    best, moved = loglik(s), False
    while s * ML_STEP <= SCALE_MAX and loglik(s * ML_STEP) > best:      # up while it improves ...
        s, moved = s * ML_STEP, True
        best = seen[s]
    while not moved and s / ML_STEP >= 1.0 and loglik(s / ML_STEP) > best:   # ... else down
        s /= ML_STEP
        best = seen[s]
    return s, sorted(seen.items())


def with_second_pass(solve, dataset: Dataset, cfg: Config, first: Solution,
                     smoothed: Solution | None = None) -> Solution:
    """The first pass's smoothed solution (``smoothed``, default ``first``) if ``first`` is final
    (:func:`second_pass_reasons`), else the drive solved again by ``solve(dataset', cfg') -> smoothed Solution``
    on the fixes the first smoothed solution agrees with and with the maximum-likelihood IMU noise (module
    docstring), once more if its own smoothed solution leaves out other fixes; the passes in
    ``info["second_pass"]``. ``first`` is the first pass's solution that carries its run information (for isam2
    the causal one, whose ``smoothed`` is the end-of-run smoothing)."""
    smoothed = first if smoothed is None else smoothed
    reasons = second_pass_reasons(first) if cfg.aiding.policy.smoother_second_pass else []
    if not reasons:
        return smoothed
    tic = time.perf_counter()
    bad = fixes_off_smoothed(dataset, cfg, smoothed)

    def keep(b: np.ndarray) -> Dataset:
        return dataset if not b.any() else replace(dataset, gnss=dataset.gnss.loc[~b].reset_index(drop=True))

    scale, evaluated = ml_noise_scale(keep(bad), cfg, first.run_info.imu_noise_scale.max)
    passes = []
    prev = None
    for _ in range(MAX_EXTRA_PASSES):
        if prev is not None:
            bad_next = fixes_off_smoothed(dataset, cfg, prev)
            if np.array_equal(bad_next, bad):
                break
            bad = bad_next
        try:
            prev_n = solve(keep(bad), second_pass_config(cfg, scale))
        except (RuntimeError, np.linalg.LinAlgError) as e:   # a solver failure (GraphSolverError) of a re-solve
            why = f"second smoother pass at IMU noise scale {scale:.3g} failed ({str(e).splitlines()[0][:200]})"
            warnings.warn(f"{why}; keeping the {'first' if prev is None else 'previous'} pass", RuntimeWarning,
                          stacklevel=2)
            if prev is None:
                smoothed.info["second_pass_failed"] = why
                return smoothed
            prev.info["second_pass_failed"] = why
            break
        prev = prev_n
        passes.append({"imu_noise_scale": float(scale), "fixes_left_out": int(bad.sum()),
                       "fixes_left_out_t_s": [float(t) for t in dataset.gnss[S.T].to_numpy(float)[bad][:50]]})
    prev.info["second_pass"] = {
        "reasons": reasons, "passes": passes, "imu_noise_scale": float(scale),
        "likelihood_scales": [[float(k), float(v)] for k, v in evaluated], "fixes_left_out": passes[-1]["fixes_left_out"],
        "first_pass_wall_time_s": float(smoothed.wall_time_s), "extra_wall_time_s": time.perf_counter() - tic,
        "first_pass_imu_noise_scale": first.info.get("imu_noise_scale"),
        "first_pass_gate_resets": dict(first.run_info.counts.gate_resets),
    }
    prev.wall_time_s = float(smoothed.wall_time_s) + (time.perf_counter() - tic)
    return prev


__all__ = ["second_pass_reasons", "fixes_off_smoothed", "second_pass_config", "with_second_pass", "ml_noise_scale", "SCALE_TRIGGER",
           "MAX_EXTRA_PASSES", "ML_STEP", "ML_T_DOF"]
