"""Divergence bookkeeping and re-initialisation shared by the backends (one rule, one message).

A divergence detected at ``t_detected`` marks the output invalid from the last GNSS measurement that passed the gate
(or the start of an earlier invalid interval within DIVERGENCE_WINDOW_S), records the event, and re-aligns from the
data after ``t_from`` (:func:`fgnav.ins.alignment.realign_after`). One :class:`DivergenceWarning` line explains it.
"""

from __future__ import annotations

import warnings

from ..config import Config, ConfigError
from ..ins.alignment import realign_after
from ..types import Dataset, InitialState
from .policy import DIVERGENCE_WINDOW_S, DivergenceWarning


def record_divergence(who: str, reason: str, t_detected: float, t_from: float, t_gnss_ok_s: float, invalid: list,
                      divergences: list, data: Dataset, cfg: Config, note: str = "") -> InitialState | None:
    """Book a divergence and re-align; returns the new alignment, or None when none is possible (output ends).

    who : message prefix (``"ekf: filter"``, ``"isam2: graph"``); note : appended to the re-initialisation message
    invalid : (t_from, t_to] intervals of wrong output (appended to); divergences : event dicts (appended to)
    """
    t_bad = min([t_gnss_ok_s] + [a for a, b in invalid if b > t_detected - DIVERGENCE_WINDOW_S])
    invalid.append((t_bad, t_detected))
    event = {"t_detected_s": t_detected, "reason": reason, "invalid_from_s": t_bad}
    divergences.append(event)
    try:
        pending = realign_after(data, cfg, t_from)
    except (ValueError, ConfigError) as e:
        event["realigned"] = f"impossible ({e}); output ends here"
        warnings.warn(f"{who} diverged at t = {t_detected:.3f} s ({reason}); re-alignment impossible ({e}): the "
                      "solution ends there", DivergenceWarning, stacklevel=5)
        return None
    event["t_realigned_s"] = pending.t_s
    warnings.warn(f"{who} diverged at t = {t_detected:.3f} s ({reason}); re-initialised from the GNSS fixes at "
                  f"t = {pending.t_s:.3f} s{note}", DivergenceWarning, stacklevel=5)
    return pending


__all__ = ["record_divergence"]
