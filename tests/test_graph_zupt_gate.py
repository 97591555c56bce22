"""The graph gates IMU-stillness ZUPTs on their normalised innovation, as the EKF gates every measurement.

A car creeping at walking pace on a straight road looks still to an IMU (no turn rate, nearly constant specific
force); an IMU-stillness ZUPT (allowed below ``zupt_imu_max_speed_mps``) then claims v = 0 while the vehicle moves.
Taken as a hard 1 cm/s velocity prior plus a zero-displacement between-factor it drags the trajectory metres off
the fixes (measured before the gate: 4.3 m RMS, 11 m max on this drive; on nagoya-ln200 a 3 m jump while the car
reversed at 0.36 m/s).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fgnav import schema as S
from fgnav.backends import get_backend
from fgnav.config import Config
from test_graph_sim import TACTICAL, simulate_drive, truth_errors

#: the simulated fixes' horizontal sigma is 0.5 m: a filter that is not dragged by false ZUPTs stays below it [m]
MAX_H_RMS_M = 0.5
#: the drive: parked this long before it starts to creep [s]
T_STATIC_S = 20.0
#: the simulator's start-up ramp from standstill to cruise speed (test_graph_sim._profile) [s]
RAMP_S = 12.0
#: scored from this long after the ramp: the filters' transient after the standstill (the first ZUPT-free fixes)
#: has settled [s]
SETTLE_S = 8.0


def _h_rms(sol, data) -> float:
    e = truth_errors(sol.traj, data.truth)
    t_score_from_s = float(data.truth[S.T].iloc[0]) + T_STATIC_S + RAMP_S + SETTLE_S
    keep = sol.traj[S.T].to_numpy() > t_score_from_s
    return float(np.sqrt(np.mean((e.pos_n**2 + e.pos_e**2)[keep])))


def test_false_stillness_zupts_are_gated_while_creeping():
    data = simulate_drive(duration_s=120.0, seed=3, v_cruise_mps=0.5, turn_amp_rad=0.0, t_static_s=T_STATIC_S)
    cfg = Config(backend="isam2", imu=TACTICAL)
    ekf = get_backend("ekf")(data, replace(cfg, backend="ekf"), False)
    isam2 = get_backend("isam2")(data, cfg, False)
    # the drive does produce false stillness ZUPTs, and both backends reject them
    assert ekf.info["update_counts"].get("zupt_imu_still_rejected", 0) > 0
    assert isam2.info["aiding_counts"]["rejected"].get("zupt_imu_still", 0) > 0
    assert _h_rms(ekf, data) < MAX_H_RMS_M
    assert _h_rms(isam2, data) < MAX_H_RMS_M
