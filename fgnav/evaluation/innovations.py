"""Innovation consistency: normalised innovation statistics per measurement kind (``metrics.json``
``innovation_consistency``), with a warning and a suggested sigma scale when the reported sigmas do not match.

For a consistent estimator the normalised innovation squared of an accepted ``d``-dimensional measurement,
``NIS = νᵀ S⁻¹ ν``, is χ²(d): its mean per degree of freedom is 1 (Bar-Shalom et al. 2001, §5.4.2), and so is the
RMS of the per-component normalised innovations ``ν_i / √S_ii``. A mean NIS per dof of ``r`` means the
innovation covariance is ``r`` times too small: the measurement sigmas look ``√r`` times too small (if the
measurement noise dominates ``S``; the state's share makes the factor a lower bound on the needed scale).

Only accepted measurements count (what the estimator used); the χ² gate truncates the tail, so a large
rejected fraction is reported next to the statistics.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pandas as pd

from .. import schema as S

#: measurement kind -> (label, what the sigma is) for the warning text
KIND_LABELS = {
    "gnss_pos": ("GNSS position", "the fix sigmas"),
    "gnss_vel": ("GNSS velocity", "the velocity sigmas"),
    "nhc": ("NHC", "aiding.constraints.nhc_sigma_lateral_mps / _vertical_mps"),
    "zupt": ("ZUPT", "aiding.constraints.zupt_sigma_mps"),
    "zaru": ("ZARU", "aiding.constraints.zaru_sigma_radps"),
    "height": ("height", "the height constraint sigma"),
    "heading": ("heading", "the heading sigmas"),
    "odometer": ("odometer", "aiding.odometer.sigma_mps"),
    "step_speed": ("step speed", "the stride spread and aiding.steps.sigma_cycle_mps"),
}
#: kinds that are sensor measurements (their sigmas are reported by the sensor or stated by its datasheet); the
#: others are pseudo-measurements (ZUPT, ZARU, NHC, height) whose sigmas are conservative on purpose: that they
#: look too large is recorded in the verdict but not reported as a message
SENSOR_KINDS = frozenset({"gnss_pos", "gnss_vel", "heading", "odometer"})
#: mean NIS per dof outside [1 / NIS_RATIO_WARN, NIS_RATIO_WARN] (sigmas off by more than √2) is reported, if it is
#: also statistically significant (more than NIS_SIGNIFICANCE standard errors from 1)
NIS_RATIO_WARN = 2.0
NIS_SIGNIFICANCE = 3.0
#: above this rejected fraction the message says that the state, not the sigmas, may be at fault
REJECTED_CAVEAT = 0.05
#: fewer accepted epochs of a kind than this: statistics only, no verdict
MIN_EPOCHS = 10


class ConsistencyWarning(UserWarning):
    """The reported sigmas of a measurement kind do not match its innovations."""


def _kind_stats(g: pd.DataFrame) -> dict:
    """Statistics of one kind's innovation rows (one row per component, ``nis`` repeated per epoch)."""
    acc = g[g["accepted"].astype(bool)]
    epochs = acc.groupby(S.T, sort=False)
    dof = int(epochs.size().max()) if len(acc) else int(g.groupby(S.T).size().max())
    nis = epochs["nis"].first().to_numpy(float)
    nis = nis[np.isfinite(nis)]
    z = acc["normalized"].to_numpy(float)
    z = z[np.isfinite(z)]
    n_all = int(g[S.T].nunique())
    out = {"dof": dof, "n_epochs": int(nis.size), "n_rejected": n_all - int(acc[S.T].nunique()),
           "rejected_fraction": (n_all - int(acc[S.T].nunique())) / n_all if n_all else None,
           "nis_mean": float(nis.mean()) if nis.size else None,
           "nis_per_dof": float(nis.mean() / dof) if nis.size and dof else None,
           "rms_normalized": float(np.sqrt(np.mean(z * z))) if z.size else None,
           "suggested_sigma_scale": None, "verdict": "too few epochs"}
    r = out["nis_per_dof"]
    if r is None or nis.size < MIN_EPOCHS:
        return out
    # mean of n χ²(d)/d draws: standard error √(2 / (n d)) (independent epochs; real innovations are correlated,
    # hence the ratio threshold on top)
    se = math.sqrt(2.0 / (nis.size * dof))
    off = (r > NIS_RATIO_WARN or r < 1.0 / NIS_RATIO_WARN) and abs(r - 1.0) > NIS_SIGNIFICANCE * se
    out["suggested_sigma_scale"] = math.sqrt(r)
    out["verdict"] = ("sigmas too small" if r > 1 else "sigmas too large") if off else "consistent"
    return out


def innovation_consistency(innovations: pd.DataFrame | None) -> dict:
    """kind -> statistics (``dof``, ``n_epochs``, ``n_rejected``, ``rejected_fraction``, ``nis_mean``,
    ``nis_per_dof``, ``rms_normalized``, ``suggested_sigma_scale`` = √(NIS/dof), ``verdict``), plus ``messages``:
    one line per kind whose sigmas look too small, or, for a sensor (:data:`SENSOR_KINDS`), too large. Empty
    without innovations."""
    if innovations is None or len(innovations) == 0 or "nis" not in innovations:
        return {}
    out: dict = {}
    for kind, g in innovations.groupby("kind", sort=True):
        out[str(kind)] = _kind_stats(g)
    out["messages"] = [consistency_message(k, v) for k, v in out.items() if _worth_a_message(k, v["verdict"])]
    return out


def _worth_a_message(kind: str, verdict: str) -> bool:
    """Over-confidence of any kind, pessimism only of a sensor (a constraint's sigma is a deliberate margin)."""
    return verdict == "sigmas too small" or (verdict == "sigmas too large" and kind in SENSOR_KINDS)


def consistency_message(kind: str, stats: dict) -> str:
    """One line: ``GNSS position NIS 8.4 per dof (3 dof, 600 epochs): the fix sigmas look 2.9× too small``."""
    label, what = KIND_LABELS.get(kind, (kind, f"the {kind} sigmas"))
    s = stats["suggested_sigma_scale"]
    size = f"{s:.2g}× too small" if s > 1 else f"{1.0 / s:.2g}× too large"
    rej = stats.get("rejected_fraction") or 0.0
    caveat = (f"; {100 * rej:.0f} % of them were rejected: the state may be wrong rather than the sigmas"
              if rej > REJECTED_CAVEAT else "")
    return (f"{label} NIS {stats['nis_per_dof']:.2f} per dof ({stats['dof']} dof, {stats['n_epochs']} epochs): "
            f"{what} look {size} (suggested scale {s:.2f}){caveat}")


def imu_noise_message(final: float, peak: float) -> str | None:
    """One line when the adaptive IMU noise scale (:mod:`fgnav.aiding.noise_scale`) ended above 1 (``final``,
    ``peak``: its last and largest value), else None (a scale that relaxed back to 1 was a transient)."""
    if final <= 1.0:
        return None
    return (f"IMU noise: the GNSS innovations showed the IMU noisier than stated (process-noise scale up to "
            f"{peak:.3g}, {final:.3g} at the end): the stated densities look {np.sqrt(peak):.2g}× too small "
            f"at worst (suggested [imu] noise_inflation {np.sqrt(max(final, 1.0)):.2g})")


def warn_inconsistent(block: dict, source: str = "") -> None:
    """One :class:`ConsistencyWarning` per message of an :func:`innovation_consistency` block."""
    for msg in block.get("messages", []):
        warnings.warn(f"{source}: {msg}" if source else msg, ConsistencyWarning, stacklevel=2)
