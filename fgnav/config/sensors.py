"""IMU noise, aiding and alignment settings shared by every backend (one configuration for ekf and the graph).

Noise parameters are given in datasheet units; :mod:`fgnav.ins.noise` converts them to SI densities:
``ARW [deg/√h] -> rad/s/√Hz : × π/180 / 60``, ``VRW [m/s/√h] -> m/s²/√Hz : / 60``,
bias instability ``[deg/h] -> rad/s : × π/180 / 3600``, ``[mg] -> m/s² : × 9.80665e-3``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from .base import check


@dataclass(frozen=True)
class ImuNoiseConfig:
    """IMU error model in datasheet units (section ``[imu]``).

    ``grade`` fills every other key from a datasheet class (:data:`fgnav.config.profiles.GRADES`); keys the
    config states override it."""

    grade: Literal["none", "consumer", "industrial", "tactical", "navigation"] = "none"
    gyro_arw_deg_rthr: float = 0.15
    acc_vrw_mps_rthr: float = 0.06
    #: first-order Gauss-Markov bias: steady-state sigma and correlation time
    gyro_bias_sigma_deg_per_h: float = 1.0
    acc_bias_sigma_mg: float = 0.1
    bias_tau_s: float = 3600.0
    #: turn-on (repeatability) bias: initial sigma of the bias states
    gyro_turn_on_sigma_deg_per_h: float = 100.0
    acc_turn_on_sigma_mg: float = 5.0
    #: scale factors (used by the 21- and 27-state models)
    gyro_sf_sigma_ppm: float = 1000.0
    acc_sf_sigma_ppm: float = 1000.0
    sf_tau_s: float = 3600.0
    #: multiplies the white-noise densities (vibration, unmodelled errors)
    noise_inflation: float = 1.0
    #: IMU data rate used when rates must be converted from increments [Hz]; 0 = from the time stamps
    rate_hz: float = 0.0

    def __post_init__(self):
        for name in ("gyro_arw_deg_rthr", "acc_vrw_mps_rthr", "gyro_bias_sigma_deg_per_h", "acc_bias_sigma_mg",
                     "bias_tau_s", "gyro_turn_on_sigma_deg_per_h", "acc_turn_on_sigma_mg", "sf_tau_s",
                     "noise_inflation"):
            check(getattr(self, name) > 0, f"imu.{name}", f"must be > 0, got {getattr(self, name)!r}")
        for name in ("gyro_sf_sigma_ppm", "acc_sf_sigma_ppm", "rate_hz"):
            check(getattr(self, name) >= 0, f"imu.{name}", f"must be >= 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class GnssAidingConfig:
    """How GNSS fixes are used (section ``[aiding.gnss]``)."""

    use_position: bool = True
    use_velocity: bool = True
    #: antenna lever arm, body frame FRD [m]; empty = the dataset's value
    lever_arm_b_m: tuple[float, ...] = ()
    #: estimate the lever arm as extra states / a graph variable, starting from the value above
    estimate_lever_arm: bool = False
    lever_arm_sigma_m: float = 0.5
    #: floors and multipliers on the reported sigmas
    pos_sigma_floor_m: float = 0.05
    vel_sigma_floor_mps: float = 0.02
    pos_sigma_scale: float = 1.0
    vel_sigma_scale: float = 1.0
    #: velocity sigma used when the fixes carry velocity without sigmas [m/s]
    vel_sigma_default_mps: float = 0.1
    #: GNSS position/velocity noise with the receiver's correlations (RTKLIB ``sdne/sdeu/sdun``, ``sdvne/...``)
    #: and the standard deviations above (floors/scales applied); fixes without those columns stay diagonal
    full_covariance: bool = False
    #: time-correlated GNSS position error (slowly varying single-point biases: atmosphere, orbit/clock, multipath):
    #: a first-order Gauss-Markov error of the fixes with correlation time ``correlated_tau_s``, estimated as extra
    #: EKF states / graph variables (:mod:`fgnav.models.gnss_error`). ``"off"``: the reported covariance is white
    #: noise. ``"fixed"`` (``true``): steady-state sigma ``correlated_sigma_h_m`` per local axis north/east and
    #: ``correlated_sigma_v_m`` down, on top of the fixes' reported (floored, scaled) covariance, which is then the
    #: white part. ``"reported"``: the reported covariance is the TOTAL error covariance, per fix a share
    #: ``correlated_fraction`` of it Gauss-Markov and the rest white (``false`` = ``"off"``).
    correlated_error: bool | Literal["off", "fixed", "reported"] = "off"
    #: the smoothers' (``ekf-rts``, ``batch``, isam2's final smoothing) mode while ``correlated_error`` is ``"off"``
    #: (``"same"``: white too). A smoother combines fixes from both sides of every epoch: treating a slow error as
    #: white, it averages fixes that share one error as if they were independent, and its gain over the filter
    #: vanishes (issue 13: one drive with its fixes redrawn, smoother/filter RMS median 0.95 with the simulated
    #: receiver's Gauss-Markov error, 0.57 with white fixes of the same sigma). ``"fixed"`` adds
    #: ``correlated_sigma_h_m`` / ``correlated_sigma_v_m`` on top of the reported (white) covariance. Measured
    #: (ekf-rts vs the ekf, scenario campaign): open-sky runs gain (seeds 7000 median ratio 0.89 -> 0.61), the urban
    #: Nagoya transplants and nagoya-ln200 lose (1.620 -> 1.664 m), so not the default. Not with
    #: ``estimate_lever_arm`` (the graph cannot combine the two): the smoothers then stay white
    smoother_correlated_error: Literal["same", "off", "fixed", "reported"] = "same"
    correlated_sigma_h_m: float = 1.0
    correlated_sigma_v_m: float = 2.0
    #: mode ``"reported"`` and the consider term below: Gauss-Markov share f of the reported position variance [-],
    #: 0 < f < 1. 0.8: single-point
    #: errors are mostly slowly varying atmosphere/orbit/clock/multipath terms, the white part is code noise and
    #: fast multipath (Groves 2013 §9.3; Misra & Enge 2011 ch. 5; reasoning in fgnav.models.gnss_error)
    correlated_fraction: float = 0.8
    correlated_tau_s: float = 60.0
    #: mode ``"off"``: the solution's position sigmas include the part of the fixes' correlated error (share
    #: ``correlated_fraction``, correlation time ``correlated_tau_s``) that the estimator, treating the fixes as
    #: white, cannot average out: a consider term (:func:`fgnav.models.gnss_error.consider_gm_var`, applied by
    #: :mod:`fgnav.backends.consider`); the estimate is unchanged. ``false``: the estimator's own sigmas.
    consider_correlated: bool = True
    #: GNSS time-stamp offset against the IMU clock (fixes stamped this late: each is re-stamped t − offset) [s]:
    #: a number states it; ``"auto"`` estimates it by maximum likelihood of the EKF's GNSS innovations and applies
    #: it when it is clear and matters (:mod:`fgnav.backends.time_offset`; not searched for datasets whose two
    #: streams share one clock); ``"off"`` keeps the stamps
    time_offset: float | Literal["auto", "off"] = "auto"

    def __post_init__(self):
        check(len(self.lever_arm_b_m) in (0, 3), "aiding.gnss.lever_arm_b_m", "must have 3 elements or be empty")
        to = self.time_offset
        check(to in ("auto", "off") or (isinstance(to, (int, float)) and not isinstance(to, bool)
                                        and math.isfinite(to) and abs(to) < 10.0),
              "aiding.gnss.time_offset", f"must be \"auto\", \"off\" or a number of seconds (|x| < 10), got {to!r}")
        if isinstance(self.correlated_error, bool):        # the shipped configs' true / false
            object.__setattr__(self, "correlated_error", "fixed" if self.correlated_error else "off")
        check(self.correlated_error in ("off", "fixed", "reported"), "aiding.gnss.correlated_error",
              f"must be one of ['off', 'fixed', 'reported'] or true/false, got {self.correlated_error!r}")
        check(self.smoother_correlated_error in ("same", "off", "fixed", "reported"),
              "aiding.gnss.smoother_correlated_error",
              f"must be one of ['same', 'off', 'fixed', 'reported'], got {self.smoother_correlated_error!r}")
        check(0.0 < self.correlated_fraction < 1.0, "aiding.gnss.correlated_fraction",
              f"must be in (0, 1), got {self.correlated_fraction!r}")
        for name in ("correlated_sigma_h_m", "correlated_sigma_v_m", "correlated_tau_s"):
            check(getattr(self, name) > 0, f"aiding.gnss.{name}", f"must be > 0, got {getattr(self, name)!r}")
        for name in ("pos_sigma_floor_m", "vel_sigma_floor_mps", "pos_sigma_scale", "vel_sigma_scale",
                     "vel_sigma_default_mps", "lever_arm_sigma_m"):
            check(getattr(self, name) > 0, f"aiding.gnss.{name}", f"must be > 0, got {getattr(self, name)!r}")


@dataclass(frozen=True)
class ConstraintConfig:
    """ZUPT, non-holonomic, height and heading constraints (section ``[aiding.constraints]``)."""

    #: `thesis`: NHC/height only during GNSS outages at 1 Hz; `always`: at every constraint epoch; `off`
    policy: Literal["thesis", "always", "off"] = "thesis"
    rate_hz: float = 1.0
    zupt: bool = True
    #: ZUPT when the GNSS horizontal speed is below this [m/s] (thesis: 0.05)
    zupt_gnss_speed_mps: float = 0.05
    #: a GNSS-speed ZUPT also needs the IMU stillness detector to agree (false: the thesis's speed-only rule,
    #: which also fires in the last centimetres per second of a stop)
    zupt_gnss_requires_imu_still: bool = True
    #: ZUPT also from IMU stillness (works in outages)
    zupt_imu: bool = True
    zupt_window_s: float = 1.0
    zupt_gyro_std_radps: float = 0.01
    zupt_acc_std_mps2: float = 0.1
    zupt_sigma_mps: float = 0.01
    #: stillness: largest change of the window-mean gyro rate / specific force from the previous window
    #: [rad/s], [m/s²], and largest accelerometer spread (engine vibration at idle is allowed) [m/s²]
    zupt_gyro_change_radps: float = 0.002
    zupt_acc_change_mps2: float = 0.03
    zupt_acc_vibration_max_mps2: float = 1.0
    #: an IMU-stillness ZUPT is applied only while the backend's own speed is below this [m/s]
    #: (steady driving without vibration looks still to an IMU)
    zupt_imu_max_speed_mps: float = 1.0
    #: zero angular-rate update at IMU-stillness ZUPT epochs (the Earth-relative turn rate is zero; Groves 2013
    #: §15.3.3): EKF ``ZaruMeas`` on the window-mean gyro rate, graph rotation part of the standstill between-factor
    zaru: bool = True
    #: sigma of the true body turn rate at a standstill (rocking, vibration) [rad/s]; the EKF adds the gyro white
    #: noise of the window mean
    zaru_sigma_radps: float = 1e-4
    nhc: bool = True
    nhc_sigma_lateral_mps: float = 0.1
    nhc_sigma_vertical_mps: float = 0.1
    #: IMU-to-vehicle mounting angles roll, pitch, yaw [deg]; empty = the dataset's (or zero)
    mounting_rpy_deg: tuple[float, ...] = ()
    estimate_mounting: bool = False
    #: prior sigma of the mounting angles when estimated [deg]
    mounting_sigma_deg: float = 3.0
    #: point the NHC applies at, relative to the IMU, body FRD [m] (e.g. the rear axle)
    nhc_point_b_m: tuple[float, ...] = (0.0, 0.0, 0.0)
    #: estimate the NHC point (extra states / graph variable), prior sigma per axis [m]
    estimate_nhc_point: bool = False
    nhc_point_sigma_m: float = 2.0
    height: bool = False
    heading: bool = False

    def __post_init__(self):
        check(self.rate_hz > 0, "aiding.constraints.rate_hz", "must be > 0")
        check(len(self.mounting_rpy_deg) in (0, 3), "aiding.constraints.mounting_rpy_deg", "3 elements or empty")
        check(len(self.nhc_point_b_m) == 3, "aiding.constraints.nhc_point_b_m", "must have 3 elements")
        for name in ("zupt_gnss_speed_mps", "zupt_window_s", "zupt_gyro_std_radps", "zupt_acc_std_mps2",
                     "zupt_sigma_mps", "zupt_imu_max_speed_mps", "nhc_sigma_lateral_mps", "nhc_sigma_vertical_mps",
                     "mounting_sigma_deg", "nhc_point_sigma_m", "zupt_gyro_change_radps", "zupt_acc_change_mps2",
                     "zupt_acc_vibration_max_mps2", "zaru_sigma_radps"):
            check(getattr(self, name) > 0, f"aiding.constraints.{name}", f"must be > 0, got {getattr(self, name)!r}")


Kernel = Literal["none", "huber", "cauchy"]


@dataclass(frozen=True)
class AidingPolicyConfig:
    """The one aiding policy of every backend (section ``[aiding.policy]``; :class:`fgnav.aiding.AidingPolicy`).

    A measurement whose normalised innovation squared exceeds the χ² quantile of ``gate_probability`` is rejected
    (0 disables the gate); after ``readmit_after`` consecutive rejections of a GNSS kind (position or velocity) the
    next one is accepted (the state, not the fixes, is wrong: the EKF first inflates the measured states'
    covariance by the squared innovation); already after ``readmit_drift_after`` rejections (0: never) when the
    rejected innovations grow with time beyond the fix noise (a drifting estimate, not a fix plateau:
    :meth:`fgnav.aiding.policy.AidingPolicy._run_drifts`). Robust kernels (M-estimator weights, Huber / Cauchy of width
    ``robust_k`` sigmas): ``robust_kernel`` on GNSS, one per constraint kind with width ``robust_k_constraints``.
    Fix screening (:mod:`fgnav.aiding.fix_screen`, before any estimator or re-alignment sees the fixes): a fix
    whose displacement from the last plausible fix implies a horizontal speed above ``max_fix_speed_mps``, a
    vertical speed above ``max_fix_vspeed_mps`` or an acceleration above ``max_fix_acc_mps2`` (beyond 5 combined
    fix sigmas) is rejected (``max_fix_speed_mps = 0``: no screening). The defaults bound any land vehicle.
    Adaptive IMU noise (:mod:`fgnav.aiding.noise_scale`): blocks of ``adapt_imu_noise_block`` GNSS position epochs
    whose innovations are too large and correlated in time scale the IMU process noise up (0: the stated noise
    only).
    Smoothers' second pass (``smoother_second_pass``, :mod:`fgnav.backends.second_pass`): after a first pass that
    learnt a larger IMU noise or re-admitted GNSS, ekf-rts and batch run again with that noise and without the
    causal gate, the fixes judged by the first smoothed solution.
    """

    gate_probability: float = 0.9999
    readmit_after: int = 10
    readmit_drift_after: int = 3
    robust_kernel: Kernel = "none"
    robust_k: float = 1.345
    robust_kernel_nhc: Kernel = "none"
    robust_kernel_zupt: Kernel = "none"
    robust_kernel_height: Kernel = "none"
    robust_kernel_heading: Kernel = "none"
    robust_k_constraints: float = 1.345
    max_fix_speed_mps: float = 150.0
    max_fix_vspeed_mps: float = 50.0
    max_fix_acc_mps2: float = 50.0
    adapt_imu_noise_block: int = 10
    #: the smoothers (ekf-rts, batch) solve the drive once more when their first pass found the IMU noisier than
    #: stated or re-admitted GNSS after a run of rejections: with the learnt IMU noise from the start and the
    #: fixes judged by the first smoothed solution instead of the causal gate (:mod:`fgnav.backends.second_pass`)
    smoother_second_pass: bool = True

    def __post_init__(self):
        check(self.adapt_imu_noise_block >= 0, "aiding.policy.adapt_imu_noise_block", "must be >= 0")
        for name in ("max_fix_speed_mps", "max_fix_vspeed_mps", "max_fix_acc_mps2"):
            check(getattr(self, name) >= 0, f"aiding.policy.{name}", f"must be >= 0, got {getattr(self, name)!r}")
        check(0 <= self.gate_probability < 1, "aiding.policy.gate_probability", "must be in [0, 1)")
        check(self.readmit_after >= 1, "aiding.policy.readmit_after", "must be >= 1")
        check(self.readmit_drift_after >= 0, "aiding.policy.readmit_drift_after", "must be >= 0")
        for name in ("robust_k", "robust_k_constraints"):
            check(getattr(self, name) > 0, f"aiding.policy.{name}", f"must be > 0, got {getattr(self, name)!r}")

    def kernel_of(self, kind: str) -> tuple[str, float]:
        """(kernel, width) for measurement ``kind`` (GNSS kinds: ``robust_kernel``; constraints: their own)."""
        if kind.startswith("gnss"):
            return self.robust_kernel, self.robust_k
        return getattr(self, f"robust_kernel_{kind}", "none"), self.robust_k_constraints


#: keys that moved into ``[aiding.policy]`` (old key -> new key): a config naming the old key gets an error
#: saying where it went
MOVED_KEYS = {
    "aiding.gnss.gate_probability": "aiding.policy.gate_probability",
    "aiding.gnss.robust_kernel": "aiding.policy.robust_kernel",
    "aiding.gnss.robust_k": "aiding.policy.robust_k",
    "ekf.gate_reset_after": "aiding.policy.readmit_after",
    "graph.gate_reset_count": "aiding.policy.readmit_after",
    "graph.robust_kernel_gnss_pos": "aiding.policy.robust_kernel",
    "graph.robust_kernel_gnss_vel": "aiding.policy.robust_kernel",
    "graph.robust_kernel_nhc": "aiding.policy.robust_kernel_nhc",
    "graph.robust_kernel_zupt": "aiding.policy.robust_kernel_zupt",
    "graph.robust_kernel_height": "aiding.policy.robust_kernel_height",
    "graph.robust_kernel_heading": "aiding.policy.robust_kernel_heading",
    "graph.robust_k_constraints": "aiding.policy.robust_k_constraints",
}


@dataclass(frozen=True)
class OdometerConfig:
    """Wheel-speed / odometer updates (section ``[aiding.odometer]``; ``Dataset.odometer``): the measured forward
    speed of the odometer point (the NHC point ``aiding.constraints.nhc_point_b_m``), one update per constraint
    epoch (:class:`fgnav.models.measurements.OdometerMeas`)."""

    use: bool = False
    #: standard deviation of one speed update [m/s] (noise, quantisation, wheel-radius error)
    sigma_mps: float = 0.05
    #: multiplies the logged speed (wheel-radius calibration) [-]
    scale: float = 1.0
    #: no update at an epoch whose nearest odometer samples on either side are further apart than this [s]
    max_gap_s: float = 0.5

    def __post_init__(self):
        check(self.sigma_mps > 0, "aiding.odometer.sigma_mps", f"must be > 0, got {self.sigma_mps!r}")
        check(0.5 <= self.scale <= 2.0, "aiding.odometer.scale", f"must be in [0.5, 2], got {self.scale!r}")
        check(self.max_gap_s > 0, "aiding.odometer.max_gap_s", f"must be > 0, got {self.max_gap_s!r}")


@dataclass(frozen=True)
class StepsConfig:
    """A walker's step speed (section ``[aiding.steps]``; :mod:`fgnav.models.steps`): inside GNSS outages, the
    horizontal speed from the IMU's step cadence × the stride the fixes before the outage showed, one update per
    constraint epoch (:class:`fgnav.models.measurements.StepSpeedMeas`). The ``pedestrian`` profile turns it on."""

    use: bool = False
    #: the speed's fluctuation within a step (the trunk surges 0.1-0.2 m/s at the step frequency) [m/s]
    sigma_cycle_mps: float = 0.15

    def __post_init__(self):
        check(self.sigma_cycle_mps > 0, "aiding.steps.sigma_cycle_mps", f"must be > 0, got {self.sigma_cycle_mps!r}")


@dataclass(frozen=True)
class AidingConfig:
    """Section ``[aiding]``."""

    gnss: GnssAidingConfig = field(default_factory=GnssAidingConfig)
    constraints: ConstraintConfig = field(default_factory=ConstraintConfig)
    odometer: OdometerConfig = field(default_factory=OdometerConfig)
    steps: StepsConfig = field(default_factory=StepsConfig)
    policy: AidingPolicyConfig = field(default_factory=AidingPolicyConfig)


@dataclass(frozen=True)
class AlignmentConfig:
    """Initial alignment (section ``[alignment]``); every automatic choice can be overridden here."""

    #: `auto`: static coarse roll/pitch + kinematic heading from GNSS velocity; `given`: use the values below
    mode: Literal["auto", "given"] = "auto"
    #: GNSS horizontal speed above which the course gives the heading [m/s]
    min_speed_mps: float = 3.0
    max_yaw_rate_radps: float = 0.05
    #: minimum standstill before the start for turn-on bias estimation [s]
    static_min_s: float = 10.0
    estimate_gyro_bias_from_static: bool = True
    #: the kinematic heading's offset from the GNSS course (the IMU's mounting yaw): `assume` = the stated mounting
    #: (identity if none), replaced by the acceleration-matching estimate only when the data contradict it;
    #: `estimate` = always the acceleration-matching estimate (fgnav.ins.course_offset), for a body whose
    #: mounting is unknown (the `phone-in-car` profile)
    course_offset: Literal["assume", "estimate"] = "assume"
    #: `auto`: a heading the alignment could not give (sigma over 30 deg) is found by likelihood over a bank of
    #: headings (fgnav.backends.initial_heading); `off`: the alignment's heading and sigma as they are
    heading_search: Literal["auto", "off"] = "auto"
    #: overrides (NaN/empty = automatic)
    t_start_s: float | None = None
    roll_deg: float | None = None
    pitch_deg: float | None = None
    heading_deg: float | None = None
    gyro_bias_radps: tuple[float, ...] = ()
    acc_bias_mps2: tuple[float, ...] = ()
    #: initial sigmas
    sigma_pos_m: float = 1.0
    sigma_vel_mps: float = 0.1
    sigma_roll_pitch_deg: float = 0.5
    sigma_heading_deg: float = 2.0
    #: deflection of the vertical (true plumb line vs the normal gravity model) in the static tilt's sigma
    #: [arcsec]: of the order of 10 outside mountains; 0 for simulated data made with the model's own gravity
    vertical_deflection_arcsec: float = 10.0

    def __post_init__(self):
        check(self.min_speed_mps > 0, "alignment.min_speed_mps", "must be > 0")
        check(self.vertical_deflection_arcsec >= 0, "alignment.vertical_deflection_arcsec", "must be >= 0")
        check(self.max_yaw_rate_radps > 0, "alignment.max_yaw_rate_radps", "must be > 0")
        check(self.static_min_s >= 0, "alignment.static_min_s", "must be >= 0")
        check(len(self.gyro_bias_radps) in (0, 3), "alignment.gyro_bias_radps", "3 elements or empty")
        check(len(self.acc_bias_mps2) in (0, 3), "alignment.acc_bias_mps2", "3 elements or empty")
        for name in ("sigma_pos_m", "sigma_vel_mps", "sigma_roll_pitch_deg", "sigma_heading_deg"):
            check(getattr(self, name) > 0, f"alignment.{name}", "must be > 0")
