"""Screening of the GNSS fixes for physically impossible jumps, shared by every backend (before the estimator and
any re-alignment sees them): a fix that moves to another continent or 5 km up must never be fused, nor become the
fix a divergence recovery re-initialises onto.

A fix is *implausible* when the displacement from the last plausible fix, over the time between them, implies a
horizontal or vertical speed beyond ``[aiding.policy] max_fix_speed_mps`` / ``max_fix_vspeed_mps`` by more than
``FIX_SCREEN_SIGMAS`` combined fix sigmas (d_h ≤ v_max Δt + k √(σ_h,a² + σ_h,b²), likewise up), or — between two
plausible intervals — a change of the implied velocity beyond ``max_fix_acc_mps2`` (|v₂ − v₁| ≤ a_max Δt +
k σ_Δv, σ_Δv from the fix sigmas of the three fixes). The reference is the last *plausible* fix, so a run of
mutually consistent fixes far from the track stays rejected for as long as it cannot be reached at v_max
(another continent: hours), while a moderate real jump (a 30 m step of the fixes) is reachable within a second
and is followed. Only runs of at least ``MIN_RUN`` fixes are removed (an isolated outlier is left to the
χ² gate, which rejects and counts it). The implausible runs are reported with their time span (one warning per run).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from .. import schema as S
from ..frames import R_ned_ecef, lla_to_ecef

#: runs shorter than this stay with the estimators' χ² gate (an isolated outlier is its job, counted there); a
#: run is what a gate re-admission or a re-alignment could lock onto
MIN_RUN = 2
#: combined-sigma margin of every plausibility test (fix noise never trips the screen)
FIX_SCREEN_SIGMAS = 5.0


class ImplausibleFixWarning(UserWarning):
    """A run of GNSS fixes implies an impossible speed or acceleration and was rejected before fusion."""


@dataclass(frozen=True)
class FixSpan:
    """A run of rejected fixes: first / last fix time [s], count, the largest jump from the track [m], why."""

    t_start_s: float
    t_end_s: float
    n: int
    max_jump_m: float
    reason: str

    def message(self, source: str) -> str:
        return (f"{source}: {self.n} GNSS fixes from t = {self.t_start_s:.3f} s to {self.t_end_s:.3f} s rejected "
                f"before fusion: {self.reason} (up to {self.max_jump_m:.4g} m from the last plausible fix)")


def _limits_ned(lat_deg, lon_deg, h_m, sig_ned_m):
    """(n, 3) ECEF positions [m], (n, 3, 3) R_ned_ecef, (n,) horizontal and vertical sigmas [m]."""
    lat, lon = np.deg2rad(lat_deg), np.deg2rad(lon_deg)
    p = lla_to_ecef(lat, lon, h_m)
    sig_h = np.hypot(sig_ned_m[:, 0], sig_ned_m[:, 1])
    return p, R_ned_ecef(lat, lon), sig_h, sig_ned_m[:, 2]


def implausible_fixes(gnss, pc) -> tuple[np.ndarray, list[FixSpan]]:
    """Flags (n,) bool of the implausible fixes of ``gnss`` (time-ordered fix table, :mod:`fgnav.schema`) and
    their runs; ``pc``: :class:`fgnav.config.AidingPolicyConfig` (module docstring for the tests)."""
    n = len(gnss)
    bad = np.zeros(n, bool)
    if n < 2 or pc.max_fix_speed_mps <= 0:
        return bad, []
    t = gnss[S.T].to_numpy(float)
    sig = np.nan_to_num(gnss[S.POS_SIGMA].to_numpy(float), nan=10.0)
    p, R, sh, su = _limits_ned(gnss[S.LAT].to_numpy(float), gnss[S.LON].to_numpy(float),
                               gnss[S.H].to_numpy(float), sig)
    k = FIX_SCREEN_SIGMAS
    jump = np.zeros(n)
    why = [""] * n
    ref, v_ref, t_vref, sv_ref = 0, None, None, 0.0
    for i in range(1, n):
        dt = max(t[i] - t[ref], 1e-3)
        d = R[ref] @ (p[i] - p[ref])
        dh, du = float(np.hypot(d[0], d[1])), abs(float(d[2]))
        s_h, s_u = float(np.hypot(sh[i], sh[ref])), float(np.hypot(su[i], su[ref]))
        v = d / dt
        if dh > pc.max_fix_speed_mps * dt + k * s_h:
            why[i] = f"implied horizontal speed {dh / dt:.4g} m/s > {pc.max_fix_speed_mps:g} m/s"
        elif du > pc.max_fix_vspeed_mps * dt + k * s_u:
            why[i] = f"implied vertical speed {du / dt:.4g} m/s > {pc.max_fix_vspeed_mps:g} m/s"
        elif v_ref is not None and i == ref + 1:
            dv = float(np.linalg.norm(v - v_ref))
            s_v = float(np.hypot(s_h, sv_ref)) / dt
            if dv > pc.max_fix_acc_mps2 * (t[i] - t_vref) + k * s_v:
                why[i] = f"implied acceleration {dv / (t[i] - t_vref):.4g} m/s² > {pc.max_fix_acc_mps2:g} m/s²"
        if why[i]:
            bad[i] = True
            jump[i] = float(np.linalg.norm(d))
            continue
        v_ref, t_vref, sv_ref = v, 0.5 * (t[i] + t[ref]), s_h
        ref = i
    spans = [s for s in _spans(t, bad, jump, why) if s.n >= MIN_RUN]
    bad[:] = False
    for s in spans:
        bad[(t >= s.t_start_s) & (t <= s.t_end_s)] = True
    return bad, spans


def _spans(t: np.ndarray, bad: np.ndarray, jump: np.ndarray, why: list) -> list[FixSpan]:
    spans, i, n = [], 0, bad.size
    while i < n:
        if not bad[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and bad[j + 1]:
            j += 1
        spans.append(FixSpan(float(t[i]), float(t[j]), j - i + 1, float(jump[i:j + 1].max()), why[i]))
        i = j + 1
    return spans


def screen_dataset(dataset, pc, info: dict | None = None):
    """``dataset`` without its implausible fixes (:func:`implausible_fixes`), one
    :class:`ImplausibleFixWarning` per run naming its time span; ``info`` (optional) gets
    ``implausible_fix_spans_s`` [(t_start, t_end, n)] and ``implausible_fixes`` (the count)."""
    gnss = dataset.gnss
    if gnss is None or len(gnss) < 2:
        return dataset
    bad, spans = implausible_fixes(gnss, pc)
    if info is not None:
        info["implausible_fixes"] = int(bad.sum())
        info["implausible_fix_spans_s"] = [(s.t_start_s, s.t_end_s, s.n) for s in spans]
    if not bad.any():
        return dataset
    for s in spans:
        warnings.warn(s.message(dataset.name), ImplausibleFixWarning, stacklevel=3)
    return replace(dataset, gnss=gnss.loc[~bad].reset_index(drop=True))
