"""Installation parameters (antenna lever arm, IMU mounting angles, NHC point): config over dataset over default.

One function so every backend starts from the same values and records the same provenance.
"""

from __future__ import annotations

import numpy as np

from ..config import Config
from ..constants import DEG
from ..rotations import R_to_euler, euler_to_R
from ..types import Dataset
from .measurements import Calib


def initial_calib(dataset: Dataset, cfg: Config, initial=None) -> tuple[Calib, dict]:
    """The starting :class:`Calib` and a dict saying where each value came from.

    Lever arm: ``aiding.gnss.lever_arm_b_m`` if set, else ``dataset.lever_arm_b_m``, else zero.
    Mounting: ``aiding.constraints.mounting_rpy_deg`` if set (roll, pitch, yaw of the IMU body in the vehicle
    frame, R_v_b = euler_to_R(roll, pitch, yaw)), else the alignment's estimate (``initial.info
    ["mounting_from_alignment"]``, :class:`fgnav.types.InitialState` ``initial``: the course offset by acceleration
    matching, :mod:`fgnav.ins.course_offset`), else ``dataset.R_v_b``, else identity.
    NHC point: ``aiding.constraints.nhc_point_b_m``.
    """
    gc, cc = cfg.aiding.gnss, cfg.aiding.constraints
    info: dict = {}
    if len(gc.lever_arm_b_m) == 3:
        lever = np.array(gc.lever_arm_b_m, float)
        info["lever_arm_source"] = "config"
    elif dataset.lever_arm_b_m is not None:
        lever = np.asarray(dataset.lever_arm_b_m, float).copy()
        info["lever_arm_source"] = "dataset"
    else:
        lever = np.zeros(3)
        info["lever_arm_source"] = "default zero (unknown)"
    if len(cc.mounting_rpy_deg) == 3:
        R_v_b = euler_to_R(*(np.array(cc.mounting_rpy_deg, float) * DEG))
        info["mounting_source"] = "config"
    elif initial is not None and "mounting_from_alignment" in initial.info:
        R_v_b = euler_to_R(*(np.array(initial.info["mounting_from_alignment"]["rpy_deg"], float) * DEG))
        info["mounting_source"] = "alignment (course offset by acceleration matching)"
        info["mounting_initial_sigma_rpy_deg"] = list(initial.info["mounting_from_alignment"]["sigma_rpy_deg"])
    elif dataset.R_v_b is not None:
        R_v_b = np.asarray(dataset.R_v_b, float).copy()
        info["mounting_source"] = "dataset"
    else:
        R_v_b = np.eye(3)
        info["mounting_source"] = "default identity"
    nhc = np.array(cc.nhc_point_b_m, float)
    info["lever_arm_initial_b_m"] = lever.tolist()
    info["mounting_initial_rpy_deg"] = (R_to_euler(R_v_b) / DEG).tolist()
    info["nhc_point_initial_b_m"] = nhc.tolist()
    return Calib(lever, R_v_b, nhc), info
