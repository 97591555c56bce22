"""Course offset by acceleration matching (fgnav.ins.course_offset): a body at an unknown mounting yaw in a car."""

import warnings
from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.config import config_from_dict
from fgnav.constants import DEG
from fgnav.ins.alignment import AlignmentWarning, align
from fgnav.models.installation import initial_calib
from fgnav.rotations import R_to_euler, euler_to_R, wrap_pi
from fgnav.sim import gnss as simg
from fgnav.sim import imu as simi
from fgnav.sim import trajectory as simt
from fgnav.sim.motion import mounted
from fgnav.sim.scenarios import GnssFaults, build, draw_spec, scenario_config
from fgnav.types import Dataset

#: an honest sigma: the initial heading error is inside this many sigmas
K_SIGMA = 3.0
#: with a city drive's turns and speed changes the offset is informative: the heading sigma stays below this [deg]
MAX_INFORMED_SIGMA_DEG = 5.0
#: a heading sigma above this says "unknown" (no horizontal acceleration) [deg]
MIN_UNKNOWN_SIGMA_DEG = 90.0
#: a phone-in-car scenario (consumer IMU at 25.5 Hz, city drive) and a city car, used with their faults removed
PHONE_SEED, CAR_SEED = 4, 1
DURATION_S = 150.0


def _scenario(seed: int, **changes):
    spec = replace(draw_spec(seed), faults=GnssFaults(), duration_s=DURATION_S, gnss_condition="open-sky",
                   **changes)
    return build(spec), spec


def _heading_error_and_sigma(ds, init) -> tuple[float, float]:
    tr = ds.truth
    k = int(np.argmin(np.abs(tr[S.T].to_numpy() - init.t_s)))
    err = float(wrap_pi(R_to_euler(init.R_ned_b)[2] - tr[S.ATT[2]].iloc[k] * DEG))
    return err, float(init.sigma_att_rad[2])


def _align(ds, cfg):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return align(ds, cfg)


@pytest.mark.parametrize("gnss_model", ["spp", "phone"])
@pytest.mark.parametrize("yaw_deg", [90.0, -140.0])
def test_phone_at_a_large_mounting_yaw_gets_an_honest_heading(gnss_model, yaw_deg):
    """Phone at roll 12°, pitch −18°, yaw 90° / −140° in the car, with Doppler velocities (``spp``) or speed and
    course only (``phone``: the sigma then comes from the residuals). The old alignment took the course as the
    heading: error ≈ −yaw at a 2° sigma."""
    ds, spec = _scenario(PHONE_SEED, gnss_model=gnss_model, mounting_rpy_deg=(12.0, -18.0, yaw_deg))
    init = _align(ds, scenario_config(spec))
    err, sig = _heading_error_and_sigma(ds, init)
    assert abs(err) <= K_SIGMA * sig, (err / DEG, sig / DEG)
    assert sig <= MAX_INFORMED_SIGMA_DEG * DEG
    assert init.info["course_offset"]["used"]


def test_the_alignment_mounting_starts_the_nhc_near_the_true_mounting():
    """The offset's R_P_b becomes the NHC's initial mounting (yaw within 3 sigma of the truth)."""
    ds, spec = _scenario(PHONE_SEED, gnss_model="spp", mounting_rpy_deg=(5.0, 10.0, 60.0))
    cfg = scenario_config(spec)
    init = _align(ds, cfg)
    calib, info = initial_calib(ds, cfg, init)
    assert info["mounting_source"].startswith("alignment")
    yaw_err = wrap_pi(R_to_euler(calib.R_v_b)[2] - 60.0 * DEG)
    assert abs(yaw_err) <= K_SIGMA * init.info["course_offset"]["sigma_deg"] * DEG


def test_without_horizontal_acceleration_the_heading_is_unknown():
    """Straight at a constant 12 m/s: the mounting yaw is unobservable; the sigma says so and the quality is poor."""
    segs = [simt.Straight(150.0)]
    traj = simt.from_segments(segs, (51.0 * DEG, -114.0 * DEG, 1100.0), t_start_s=1000.0, heading0_deg=30.0,
                              speed0_mps=12.0)
    traj = mounted(traj, euler_to_R(0.1, -0.2, 1.5), (1.0, 0.2, -0.5))
    imu, _ = simi.simulate_imu(traj, simi.CONSUMER, 3)
    t_g = np.arange(traj.t_start_s + 1.0, traj.t_end_s - 0.5, 1.0)
    g = simg.simulate_fixes(traj, t_g, simg.SPP, 1003, lever_arm_b_m=np.zeros(3))
    ds = Dataset("straight", imu, g, traj.truth(imu[S.T].to_numpy()), lever_arm_b_m=np.zeros(3))
    cfg = config_from_dict({"profile": {"platform": "phone-in-car"}, "imu": {"grade": "consumer"}}, "test")
    with pytest.warns(AlignmentWarning):
        init = align(ds, cfg)
    assert init.info["sigma_heading_deg"] >= MIN_UNKNOWN_SIGMA_DEG
    assert init.info["alignment_quality"] == "poor"
    assert init.info["course_offset"]["sigma_deg"] == pytest.approx(180.0)


def test_a_car_whose_data_agree_keeps_the_course_heading_bit_for_bit():
    """Car profile (``course_offset = assume``): the offset is computed, agrees with the unstated ±1° mounting,
    and the heading is exactly the one of a config that states the mounting (where no offset is computed)."""
    ds, spec = _scenario(CAR_SEED)
    cfg = scenario_config(spec)
    init = _align(ds, cfg)
    stated = config_from_dict({**_as_dict(spec), "aiding": {"constraints": {"mounting_rpy_deg": [0.0, 0.0, 0.0]}}},
                              "stated")
    ref = _align(ds, stated)
    assert not init.info["course_offset"]["used"]
    assert "course_offset" not in ref.info
    assert R_to_euler(init.R_ned_b)[2] == R_to_euler(ref.R_ned_b)[2]
    assert init.sigma_att_rad[2] == ref.sigma_att_rad[2]


def test_a_car_whose_data_contradict_the_assumed_mounting_takes_the_estimate():
    """Car profile with the IMU turned 35° (not stated): the data contradict the assumed 0 ± 3°; the heading takes
    the estimate (inside 3 sigma) and a warning says so."""
    ds, spec = _scenario(CAR_SEED, mounting_rpy_deg=(0.5, -0.5, 35.0))
    with pytest.warns(AlignmentWarning, match="contradicts the assumed mounting"):
        init = align(ds, scenario_config(spec))
    err, sig = _heading_error_and_sigma(ds, init)
    assert abs(err) <= K_SIGMA * sig, (err / DEG, sig / DEG)
    assert init.info["course_offset"]["contradicts_assumed"]


def _as_dict(spec) -> dict:
    return {"backend": "ekf", "evaluation": {"figures": False}, "profile": {"platform": spec.profile},
            "imu": {"grade": spec.grade}}
