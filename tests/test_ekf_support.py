"""Simulated drives for the ins/models/ekf tests (built from :mod:`fgnav.sim`), and a check of the builder."""

from __future__ import annotations

import numpy as np

from fgnav import schema as S
from fgnav.constants import DEG
from fgnav.sim import gnss as simg
from fgnav.sim import imu as simi
from fgnav.sim import trajectory as simt
from fgnav.types import Dataset

ANCHOR = (45.0 * DEG, 7.0 * DEG, 300.0)
LEVER_B_M = np.array([-1.0, 0.2, -1.2])


def short_drive(duration_s: float = 240.0, static_s: float = 30.0, heading0_deg: float = 237.0):
    """Standstill, accelerate straight to 10 m/s, turns, a hill, a stop, more turns (≈ duration_s)."""
    segs = [simt.Stop(static_s), simt.Straight(15.0, 10.0), simt.Straight(10.0), simt.Turn(90.0, 10.0),
            simt.Straight(10.0, 15.0), simt.Climb(10.0, 20.0), simt.Turn(-120.0, 15.0), simt.Straight(10.0),
            simt.Stop(10.0), simt.Straight(10.0, 8.0), simt.Turn(60.0, 8.0)]
    used = sum(s.duration_s for s in simt._expand(segs, 0.0))
    if duration_s > used:
        n = int((duration_s - used) // 40.0)
        segs += [simt.Straight(10.0, 12.0), simt.Turn(-45.0, 8.0), simt.Straight(12.0), simt.Turn(45.0, 10.0)] * n
    return simt.from_segments(segs, ANCHOR, t_start_s=1000.0, heading0_deg=heading0_deg)


def make_dataset(traj, imu_model, gnss_model, seed: int, lever_b_m=LEVER_B_M, outages=(), gnss_rate_hz=1.0,
                 name="sim-test") -> tuple[Dataset, dict]:
    """A :class:`Dataset` from a trajectory, an IMU grade and a GNSS error model (deterministic for ``seed``)."""
    imu, info = simi.simulate_imu(traj, imu_model, seed)
    t0, t1 = traj.t_start_s, traj.t_end_s
    t_g = np.arange(np.ceil(t0 + 0.5), t1 - 0.5, 1.0 / gnss_rate_hz)
    g = simg.simulate_fixes(traj, t_g, gnss_model, seed + 1000, lever_arm_b_m=lever_b_m)
    truth = traj.truth(imu[S.T].to_numpy())
    ds = Dataset(name, imu, g, truth, lever_arm_b_m=np.asarray(lever_b_m, float), outages=list(outages),
                 meta={"source": "fgnav.sim (test)"})
    return ds, info


def test_short_drive_has_static_start_and_motion():
    traj = short_drive()
    t = np.linspace(traj.t_start_s, traj.t_end_s, 500)
    speed = np.linalg.norm(traj.vel_ecef(t), axis=1)
    assert speed[0] < 1e-6 and speed.max() > 9.0
    assert traj.t_end_s - traj.t_start_s > 200.0
