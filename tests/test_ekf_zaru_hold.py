"""EKF attitude hold at consecutive zero angular-rate updates (``ekf.zaru_hold_attitude``) on a simulated phone drive.

At rest R_e_b is constant, but the EKF integrates the gyro noise into the attitude between the stop's epochs (the
ZARU observes only the bias): a Moto-X-grade gyro (N = 0.01 rad/s/√Hz) turns the heading by N √Δt ≈ 0.57 deg per
1-s epoch. With the hold, only the updates' corrections move the heading during a stop.
"""

from __future__ import annotations

import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.config import config_from_dict
from fgnav.pipeline import run

from phone_synth import phone_sim

PHONE_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "hguide-motox.toml"
#: heading random walk per 1-s epoch of the phone gyro: N √Δt [deg]
STEP_RW_DEG = np.rad2deg(0.01 * np.sqrt(1.0))
#: without the hold the RMS heading step at rest is at least this fraction of the random walk (0.62-0.71 deg on
#: seeds 3, 5, 7 of the sim drive) ...
NO_HOLD_MIN_FRACTION = 0.9
#: ... and with it at most this fraction: what is left are the updates' corrections (0.29-0.35 deg)
HOLD_MAX_FRACTION = 0.65
#: truth speed below which an epoch counts as at rest [m/s]
REST_SPEED_MPS = 0.01


def _heading_steps_at_rest(data, hold: bool) -> tuple[np.ndarray, dict]:
    cfg_d = tomllib.loads(PHONE_CONFIG.read_text())
    cfg_d["backend"] = "ekf"
    cfg_d["ekf"]["zaru_hold_attitude"] = hold
    cfg_d["evaluation"] = {"figures": False}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = run(config_from_dict(cfg_d, str(PHONE_CONFIG)), out_dir=None, progress=False, data=data)
    sol, tr = res.solution.traj, data.truth
    t = sol[S.T].to_numpy(float)
    heading = np.unwrap(np.deg2rad(sol[S.ATT[2]].to_numpy(float)))
    speed = np.interp(t, tr[S.T].to_numpy(float), np.hypot(tr[S.VEL[0]], tr[S.VEL[1]]).to_numpy(float))
    rest = speed < REST_SPEED_MPS
    pairs = rest[1:] & rest[:-1] & (np.diff(t) < 1.5)
    return np.rad2deg(np.diff(heading))[pairs], res.solution.info["update_counts"]


@pytest.fixture(scope="module")
def drive():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return phone_sim(seed=3)


def test_hold_keeps_the_heading_at_rest(drive):
    steps_free, counts_free = _heading_steps_at_rest(drive, hold=False)
    steps_held, counts_held = _heading_steps_at_rest(drive, hold=True)
    assert steps_free.size > 50 and steps_held.size == steps_free.size
    assert "zaru_attitude_held" not in counts_free
    assert counts_held["zaru_attitude_held"] > 50
    assert np.sqrt(np.mean(steps_free**2)) >= NO_HOLD_MIN_FRACTION * STEP_RW_DEG
    assert np.sqrt(np.mean(steps_held**2)) <= HOLD_MAX_FRACTION * STEP_RW_DEG
