"""Platform profiles (``[profile] platform``) and IMU grade presets (``[imu] grade``).

Each is a partial config (a nested dict of config keys) merged under the file's own keys. Precedence, lowest first:
the dataclass defaults < the platform profile < the IMU grade < the keys the config file states (an explicit key
always wins). The resolved ``config.toml`` of a run shows every resulting value.

Values come from physical reasoning or datasheet classes, each with its reason; none is fitted to a dataset's score.
"""

from __future__ import annotations

from .base import ConfigError

#: ``aiding.gnss.correlated_error`` of the car, pedestrian and phone-in-car profiles (issue 13, "inside 3 sigma"):
#: ``"off"`` (the fixes' reported covariance is white noise) or ``"reported"`` (it is the total error covariance,
#: a share ``correlated_fraction`` of it a Gauss-Markov error: :mod:`fgnav.models.gnss_error`). The one switch
#: by which the profiles' value is changed; an explicit key in a config file always wins.
PROFILE_GNSS_CORRELATED_ERROR = "off"


def _gnss_profile() -> dict:
    """The profiles' ``[aiding.gnss]`` keys: empty while :data:`PROFILE_GNSS_CORRELATED_ERROR` is ``"off"``."""
    if PROFILE_GNSS_CORRELATED_ERROR == "off":
        return {}
    return {"correlated_error": PROFILE_GNSS_CORRELATED_ERROR}


#: ``[preprocess.phone_gnss]`` of the phone-borne platforms (pedestrian, phone-in-car): a phone's fixes carry a
#: Doppler speed and a bearing but no velocity vector; without these keys that speed is unused. The velocity is
#: speed × course with sigmas propagated; the speed's sigma, when the fixes state none, is the Doppler speed's own
#: white noise from its second differences (the phone sets' setting). No effect on fixes that carry a velocity.
#: Measured on the campaign's seed set 7000 (ekf horizontal RMS): phones in cars 7005 7.73 -> 4.27 m, 7041
#: 8.26 -> 6.47 m; walkers 7039 12.2 -> 9.0 m, 7040 4.74 -> 3.32 m, 7010 11.7 -> 3.1 m
_PHONE_FIXES = {"derive_velocity": True, "speed_sigma": "estimated"}

#: platform name -> partial config. ``none`` = the dataclass defaults (a car with a standstill start, NHC only in
#: GNSS outages: the thesis's policy)
PLATFORMS: dict[str, dict] = {
    "none": {},
    "car": {
        "aiding": {"gnss": _gnss_profile(), "constraints": {
            # a car's body does not move sideways or vertically at its rear axle: the NHC at every epoch. Its
            # sigmas stay the defaults (0.1 m/s): the RMS rear-axle sideslip of normal driving (slip angle ~0.5 deg
            # at 10 m/s; Gillespie 1992 ch. 6); hard turns (1-2 deg at 0.3 g: 0.2-0.35 m/s) are the tail that the
            # gate and the robust kernels handle. Measured: 0.3 m/s changed hguide-hill by +0.001 m and made
            # hguide-motox worse (ekf 3.61 -> 3.82 m, heading 2.2 -> 3.1 deg)
            "policy": "always",
            "nhc": True,
            # the IMU is rarely at the rear axle and rarely aligned to better than a few degrees with the car's
            # axis: both are estimated from the NHC itself (prior sigmas 2 m per axis, 3 deg)
            "estimate_nhc_point": True,
            "estimate_mounting": True,
        }},
    },
    "pedestrian": {
        "aiding": {
            "gnss": _gnss_profile(),
            "constraints": {
                # a walking person has no non-holonomic constraint (side steps, turning on the spot)
                "nhc": False,
                # standing still, a body-worn or hand-held IMU sways: gyro spread ~0.02-0.05 rad/s and specific-force
                # spread ~0.1-0.3 m/s² (postural sway, hand tremor); the window mean changes correspondingly more
                "zupt_gyro_std_radps": 0.05,
                "zupt_acc_std_mps2": 0.3,
                "zupt_gyro_change_radps": 0.02,
                "zupt_acc_change_mps2": 0.1,
                # walking is 1.2-1.5 m/s: a GNSS-speed ZUPT needs a speed well below it; a receiver's speed noise at
                # rest is 0.05-0.1 m/s
                "zupt_gnss_speed_mps": 0.2,
                # a walker's IMU looks still only at a standstill (every step shakes it), so an IMU-still ZUPT is
                # refused only above a walker's top speed: at 0.5 m/s a filter whose speed had run away refused the
                # ZUPTs that would have corrected it (seed 7010: 4.8 m/s while standing). Campaign seeds, ekf
                # horizontal RMS: 7039 9.0 -> 4.3 m, 1033 40.4 -> 5.1 m, 3008 6.9 -> 7.2 m, 5 others unchanged
                "zupt_imu_max_speed_mps": 3.0,
            },
            # in a GNSS outage a walker's speed is its cadence × the stride the fixes before it showed: the drift
            # follows the heading error, not the accelerometer bias's t² (fgnav.models.steps)
            "steps": {"use": True},
        },
        "preprocess": {"phone_gnss": _PHONE_FIXES},
        "alignment": {
            # walking speed 1.2-1.5 m/s: the course of the GNSS velocity is usable from ~0.8 m/s (0.1 m/s velocity
            # noise -> ~7 deg heading sigma); a pedestrian's start rarely has 10 s of stillness
            "min_speed_mps": 0.8,
            "static_min_s": 4.0,
            # a walker's heading wobbles with each step (±5-10 deg at ~1 Hz)
            "max_yaw_rate_radps": 0.2,
        },
    },
    "phone-in-car": {
        "aiding": {"gnss": _gnss_profile(), "constraints": {
            # a car (see "car"), seen by a phone in a holder or a pocket: its mounting is unknown up to tens of
            # degrees and it sits far from the rear axle, so both are estimated with wide priors
            "policy": "always",
            "nhc": True,
            "estimate_nhc_point": True,
            "estimate_mounting": True,
            "mounting_sigma_deg": 10.0,
        }},
        # a phone lies at any yaw in the cabin: the heading is the GNSS course plus a mounting yaw that nothing
        # states, estimated by matching the phone's specific force to the GNSS acceleration (fgnav.ins.course_offset)
        "alignment": {"course_offset": "estimate"},
        "preprocess": {"phone_gnss": _PHONE_FIXES},
    },
}

#: IMU grade -> ``[imu]`` keys. Class figures from Groves, *Principles of GNSS, Inertial, and Multisensor
#: Integrated Navigation Systems*, 2nd ed. 2013, Tables 4.1 (biases) and 4.2-4.3 (scale factor, noise), and
#: typical datasheets named per grade. ``tactical`` and ``industrial`` are the simulator's LN200 and HG4930 presets
#: (:mod:`fgnav.sim.imu`, ``to_noise_config()``), so a simulated drive and its filter agree.
GRADES: dict[str, dict] = {
    "none": {},
    # MEMS in phones and automotive ECUs (Bosch BMI160, TDK ICM-42688 class): noise density 0.007 deg/s/√Hz
    # (0.4 deg/√h) and 180 µg/√Hz (0.1 m/s/√h); in-run bias 5-20 deg/h, 0.05-0.2 mg; zero-rate offset ±0.5-3 deg/s
    # (1 deg/s = 3600 deg/h as the turn-on sigma), accel offset ±20-40 mg; sensitivity tolerance 1-3 % (Groves:
    # automotive/consumer gyro bias > 100 deg/h, accel > 10 mg)
    "consumer": {
        "gyro_arw_deg_rthr": 0.4, "acc_vrw_mps_rthr": 0.1,
        "gyro_bias_sigma_deg_per_h": 10.0, "acc_bias_sigma_mg": 0.1, "bias_tau_s": 3600.0,
        "gyro_turn_on_sigma_deg_per_h": 3600.0, "acc_turn_on_sigma_mg": 30.0,
        "gyro_sf_sigma_ppm": 20000.0, "acc_sf_sigma_ppm": 10000.0,
    },
    # industrial MEMS (Honeywell HG4930, ADIS16465 class): ARW 0.04 deg/√h, VRW 0.03 m/s/√h, in-run bias
    # 0.25 deg/h and 0.025 mg; turn-on 10 deg/h, 1 mg; SF 300/500 ppm (= fgnav.sim.imu.HG4930)
    "industrial": {
        "gyro_arw_deg_rthr": 0.04, "acc_vrw_mps_rthr": 0.03,
        "gyro_bias_sigma_deg_per_h": 0.25, "acc_bias_sigma_mg": 0.025, "bias_tau_s": 3600.0,
        "gyro_turn_on_sigma_deg_per_h": 10.0, "acc_turn_on_sigma_mg": 1.0,
        "gyro_sf_sigma_ppm": 300.0, "acc_sf_sigma_ppm": 500.0,
    },
    # tactical FOG/RLG (Northrop Grumman LN-200 class; Groves: tactical gyro bias 1-100 deg/h, accel 1-10 mg):
    # ARW 0.07 deg/√h, 50 µg/√Hz, turn-on 1 deg/h and 0.3 mg, SF 100/300 ppm (= fgnav.sim.imu.LN200)
    "tactical": {
        "gyro_arw_deg_rthr": 0.07, "acc_vrw_mps_rthr": 0.02942,
        "gyro_bias_sigma_deg_per_h": 0.1, "acc_bias_sigma_mg": 0.03, "bias_tau_s": 3600.0,
        "gyro_turn_on_sigma_deg_per_h": 1.0, "acc_turn_on_sigma_mg": 0.3,
        "gyro_sf_sigma_ppm": 100.0, "acc_sf_sigma_ppm": 300.0,
    },
    # navigation-grade RLG (Honeywell HG9900 class; Groves: aviation gyro bias 0.01 deg/h, accel 0.03-0.1 mg,
    # ARW ~0.002 deg/√h): VRW 10 µg/√Hz (0.006 m/s/√h); SF 5/100 ppm
    "navigation": {
        "gyro_arw_deg_rthr": 0.002, "acc_vrw_mps_rthr": 0.006,
        "gyro_bias_sigma_deg_per_h": 0.003, "acc_bias_sigma_mg": 0.01, "bias_tau_s": 3600.0,
        "gyro_turn_on_sigma_deg_per_h": 0.01, "acc_turn_on_sigma_mg": 0.05,
        "gyro_sf_sigma_ppm": 5.0, "acc_sf_sigma_ppm": 100.0,
    },
}


#: IMU grade -> the state model it needs beyond ``[imu]``. A consumer MEMS's sensitivity tolerance (1-3 %, the
#: grade's ``gyro_sf_sigma_ppm`` / ``acc_sf_sigma_ppm``) is 2 % of every turn's angle (1.8° per 90° turn) and of
#: every acceleration, 40-70 times the industrial class's: the scale factors are estimated (``ekf.n_states = 21``;
#: the graph follows, ``graph.scale_factors = "auto"``), as the shipped phone configs do. Other grades keep 15.
GRADE_STATE_MODELS: dict[str, dict] = {
    "consumer": {"ekf": {"n_states": 21}},
}


def deep_merge(base: dict, over: dict) -> dict:
    """``base`` with ``over``'s keys replacing its own, table by table (neither is modified)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = deep_merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _choice(data: dict, section: str, key: str, table: dict) -> str:
    sec = data.get(section)
    value = sec.get(key, "none") if isinstance(sec, dict) else "none"
    if value not in table:
        raise ConfigError(f"config key '{section}.{key}': must be one of {sorted(table)}, got {value!r}")
    return value


def apply_presets(data: dict) -> dict:
    """``data`` (a parsed config dict) with the platform profile and the IMU grade (its ``[imu]`` keys and
    :data:`GRADE_STATE_MODELS`) filled in under its own keys: defaults < profile < grade < explicit keys. Unknown names raise :class:`ConfigError` naming the key."""
    platform = _choice(data, "profile", "platform", PLATFORMS)
    grade = _choice(data, "imu", "grade", GRADES)
    presets = deep_merge(deep_merge(PLATFORMS[platform], {"imu": GRADES[grade]}), GRADE_STATE_MODELS.get(grade, {}))
    return deep_merge(presets, data)
