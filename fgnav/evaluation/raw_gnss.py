"""The raw-GNSS row of ``fgnav run`` and ``fgnav compare``: the fixes the backends used, evaluated at the antenna.

The lever arm is the dataset's or, when the dataset does not know it, the one estimated by the first backend that
reports one (:attr:`fgnav.results.Installation.lever_arm_b_m`); the row covers the navigation backends' span (from
the first navigation row's first epoch; its ``converged`` section starts where that row's does), so that every
row of a table covers the same epochs.
"""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np

from .. import schema as S
from ..backends import get_backend
from ..config import Config
from ..types import Dataset, Solution
from .metrics import evaluate


def _lever_arm(data: Dataset, solutions: dict[str, Solution]) -> tuple[np.ndarray | None, str]:
    """The antenna lever arm for the raw-GNSS row and where it comes from."""
    if data.lever_arm_b_m is not None:
        return np.asarray(data.lever_arm_b_m, float), "dataset"
    for name, sol in solutions.items():
        lever = sol.run_info.installation.lever_arm_b_m
        if lever is not None:
            return np.asarray(lever, float), f"estimated by {name}"
    return None, "unknown (compared at the IMU point)"


def raw_gnss_row(gnss: Solution, data: Dataset, solutions: dict[str, Solution]) -> tuple[Solution, Dataset, dict]:
    """The raw-GNSS solution restricted to the navigation span, the dataset with the lever arm to evaluate it
    with, and what was chosen (``lever_arm_source``, ``lever_arm_b_m``, ``span_from``, ``t_start_s``)."""
    lever, source = _lever_arm(data, solutions)
    nav = next((s for k, s in solutions.items() if k != "gnss" and len(s.traj)), None)
    sol, note = gnss, {"lever_arm_source": source, "lever_arm_b_m": None if lever is None else lever.tolist()}
    if nav is not None:
        t_nav0 = float(nav.traj[S.T].iloc[0])
        traj = gnss.traj.loc[gnss.traj[S.T].to_numpy(float) >= t_nav0].reset_index(drop=True)
        sol = replace(gnss, traj=traj, alignment_time_s=nav.alignment_time_s)
        note.update(span_from=nav.backend, t_start_s=t_nav0)
    return sol, (data if lever is None else replace(data, lever_arm_b_m=lever)), note


def evaluate_raw_gnss(data: Dataset, cfg: Config, solution: Solution | None = None) -> dict:
    """Metrics of the raw GNSS fixes (the raw-GNSS row) by the rule of :func:`raw_gnss_row`, against the span and
    the lever arm of ``solution`` (the backend's run)."""
    gnss = get_backend("gnss")(data, cfg, False)
    sol, eval_data, note = raw_gnss_row(gnss, data, {} if solution is None else {solution.backend: solution})
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="antenna lever arm unknown")
        m = evaluate(sol, eval_data, cfg.evaluation)
    m.update(note)
    return m


__all__ = ["evaluate_raw_gnss", "raw_gnss_row"]
