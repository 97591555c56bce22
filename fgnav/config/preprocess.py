"""Section ``[preprocess]``: the smartphone pre-processing applied to a loaded dataset before any backend runs.

Every step defaults to OFF, so a configuration without the section behaves as before. The steps run in this order
(:func:`fgnav.preprocess.apply.prepare`), each recording its automatic choices in the run's metrics under
``"preprocess"``:

``[preprocess.timebase]``   regularise the IMU sampling interval (jitter, dropped samples).
``[preprocess.phone_gnss]`` phone fixes without a velocity vector → velocity from speed × course (v_U = 0) with
                            propagated sigmas (thesis §6.2.1).
``[preprocess.clock]``      IMU–GNSS clock offset by cross-correlation; recorded, optionally corrected.
``[preprocess.static]``     static periods → turn-on biases removed from the IMU data (the backends then estimate
                            only what is left), noise densities from the static data recorded.
``[preprocess.denoise]``    wavelet denoising of the gyro and accelerometer signals (thesis §6.2.3).
``[preprocess.magnetometer]`` hard/soft-iron calibration, tilt-compensated heading at the GNSS fixes, quality test;
                            the heading is attached to the fixes (``heading_deg``, ``sigma_heading_deg``) only when
                            the test passes (``aiding.constraints.heading`` must be on for the backends to use it).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from .base import check


@dataclass(frozen=True)
class TimebaseConfig:
    """Δt regularisation (:func:`fgnav.preprocess.timebase.regularize_imu`)."""

    #: ``off``; ``fit`` (robust line through the sample indices, dropped samples filled); ``constant`` (thesis:
    #: mean of the wavelet-denoised Δt series, correct only without dropped samples)
    method: Literal["off", "fit", "constant"] = "off"


@dataclass(frozen=True)
class PhoneGnssConfig:
    """Velocity for phone fixes that lack one (:func:`fgnav.preprocess.phone_gnss.phone_fixes_to_gnss`)."""

    #: derive ``vel_*``/``sigma_vel_*`` when the fixes have ``horiz_acc_m`` and ``speed_mps`` but no velocity
    derive_velocity: bool = False
    #: course source: ``auto`` (reported bearing at speed, else made good), ``made_good`` (thesis), ``reported``
    course: Literal["auto", "made_good", "reported"] = "auto"
    #: position sigmas: ``keep`` (the dataset's), ``thesis`` (hacc split along the course), ``isotropic``
    #: (per-axis sigma of a circular Gaussian whose 68 % radius is the reported accuracy: hacc / 1.5096),
    #: ``correlated`` (isotropic × the equivalent white-noise factor of the fix errors' time correlation, fitted to
    #: the fixes and their Doppler velocity: :func:`fgnav.preprocess.phone_gnss.fix_error_correlation`),
    #: ``white_part`` (isotropic × √(1 − f), f the fitted correlated fraction: the white remainder, for use with
    #: ``aiding.gnss.correlated_error`` modelling the correlated part)
    pos_sigma: Literal["keep", "thesis", "isotropic", "correlated", "white_part"] = "keep"
    #: below this reported speed the course carries no information [m/s]
    min_speed_mps: float = 0.5
    #: speed sigma when the fixes report no speed accuracy: ``propagated`` (thesis: differenced positions) or
    #: ``estimated`` (the Doppler speed's own white noise from its second differences; a reported bearing then
    #: gets σ_c = σ_s / speed) (:func:`fgnav.preprocess.phone_gnss.speed_noise_sigma`)
    speed_sigma: Literal["propagated", "estimated"] = "propagated"

    def __post_init__(self):
        check(self.min_speed_mps > 0, "preprocess.phone_gnss.min_speed_mps", "must be > 0")


@dataclass(frozen=True)
class ClockConfig:
    """IMU–GNSS clock offset (:func:`fgnav.preprocess.timebase.estimate_clock_offset`)."""

    #: ``off``; ``estimate`` (recorded only); ``correct`` (the IMU stamps are moved onto the GNSS clock when the
    #: correlation peak reaches ``min_correlation``)
    mode: Literal["off", "estimate", "correct"] = "off"
    signal: Literal["turn_rate", "acc_h"] = "turn_rate"
    max_offset_s: float = 1.0
    min_correlation: float = 0.5
    #: GNSS epochs slower than this are not used for the turn rate [m/s]
    min_speed_mps: float = 2.0

    def __post_init__(self):
        check(self.max_offset_s > 0, "preprocess.clock.max_offset_s", "must be > 0")
        check(0 <= self.min_correlation <= 1, "preprocess.clock.min_correlation", "must be in [0, 1]")
        check(self.min_speed_mps > 0, "preprocess.clock.min_speed_mps", "must be > 0")


@dataclass(frozen=True)
class StaticConfig:
    """Static calibration (:mod:`fgnav.preprocess.static_calibration`)."""

    #: remove the turn-on biases found in the first static period from the IMU data
    seed_biases: bool = False
    #: moving-window length of the detector and shortest usable static period [s]
    window_s: float = 1.0
    min_duration_s: float = 10.0
    #: detector thresholds = this factor × the quietest (5th-percentile) moving std of the record
    threshold_factor: float = 3.0
    #: GNSS epochs with a speed above this veto the static flag around them [m/s] (thesis: 0.05 for a receiver's
    #: Doppler speed; a phone's reported speed is noisier)
    gnss_speed_mps: float = 0.05
    #: static periods must end within this time of the data start to count as turn-on periods [s]
    #: (0 = any static period: the first one found is used)
    max_start_s: float = 0.0
    #: offline: replace the gyro and accelerometer samples of every detected static period (shrunk by
    #: ``window_s`` at both ends) by the period's mean, so that the backends do not integrate the sensor noise of
    #: a standstill into the attitude (a phone gyro's 0.01 rad/s/√Hz is 4.4 deg of heading per minute); uses the
    #: whole period, i.e. up to its length of future data (:func:`fgnav.preprocess.static_calibration.hold_static`)
    hold_static: bool = False

    def __post_init__(self):
        for name in ("window_s", "min_duration_s", "threshold_factor", "gnss_speed_mps"):
            check(getattr(self, name) > 0, f"preprocess.static.{name}", "must be > 0")
        check(self.max_start_s >= 0, "preprocess.static.max_start_s", "must be >= 0")


@dataclass(frozen=True)
class DenoiseConfig:
    """Wavelet denoising of ``gyro_*`` and ``acc_*`` (:mod:`fgnav.preprocess.wavelet`)."""

    enabled: bool = False
    #: ``offline`` (zero-phase DWT approximation) or ``causal`` (à-trous FIR for online replay; the output is
    #: re-stamped by the filter's low-frequency delay, which is recorded)
    variant: Literal["offline", "causal"] = "offline"
    wavelet: str = "db8"
    #: level of decomposition for every signal; 0 = automatic per signal (spectrum rule)
    level: int = 0
    #: motion/noise threshold of the spectrum rule [Hz]; 0 = automatic from each signal's spectrum
    threshold_hz: float = 0.0
    #: causal variant: the levels are chosen on this leading part of the record [s] (0 = the whole record)
    causal_selection_s: float = 300.0

    def __post_init__(self):
        check(self.level >= 0, "preprocess.denoise.level", "must be >= 0 (0 = automatic)")
        check(self.threshold_hz >= 0, "preprocess.denoise.threshold_hz", "must be >= 0 (0 = automatic)")
        check(self.causal_selection_s >= 0, "preprocess.denoise.causal_selection_s", "must be >= 0")


@dataclass(frozen=True)
class MagnetometerConfig:
    """Magnetic heading aiding (:mod:`fgnav.preprocess.magnetometer`)."""

    heading: bool = False
    #: calibration model: ``sphere`` (hard iron only; a car drive turning about the vertical) or ``ellipsoid``
    model: Literal["sphere", "ellipsoid"] = "sphere"
    #: magnetic declination, east positive [deg]
    declination_deg: float = 0.0
    #: expected field magnitude [µT] (World Magnetic Model); 0 = unknown (test skipped)
    expected_field_ut: float = 0.0
    #: field inclination, down positive [deg] (World Magnetic Model). A car turns about the vertical only, so the
    #: hard iron along the body's down axis is not observable from the sphere fit; with the magnitude and the
    #: inclination known it follows from the vertical field B_D = B sin I. Unused when the magnitude is 0.
    inclination_deg: float = 0.0
    #: sigma given to each magnetic heading [deg]
    sigma_heading_deg: float = 5.0
    #: trailing window of the accelerometer levelling that gives roll/pitch causally [s]
    level_window_s: float = 1.0
    #: remove the vehicle acceleration (forward: GNSS speed change; lateral: speed × GNSS course rate, both from
    #: the last two fixes, so causal) from the specific force before levelling; assumes the body x axis points
    #: forward (or the dataset's R_v_b)
    level_compensation: bool = True
    #: GNSS course is the quality test's reference heading above this speed [m/s]
    reference_min_speed_mps: float = 3.0
    #: quality-test limit on the heading RMS against the reference [deg]
    max_heading_rms_deg: float = 10.0

    def __post_init__(self):
        for name in ("sigma_heading_deg", "level_window_s", "reference_min_speed_mps", "max_heading_rms_deg"):
            check(getattr(self, name) > 0, f"preprocess.magnetometer.{name}", "must be > 0")
        check(self.expected_field_ut >= 0, "preprocess.magnetometer.expected_field_ut", "must be >= 0")
        check(-90 <= self.inclination_deg <= 90, "preprocess.magnetometer.inclination_deg", "must be in [-90, 90]")


@dataclass(frozen=True)
class PreprocessConfig:
    """Section ``[preprocess]`` (all steps off by default)."""

    timebase: TimebaseConfig = field(default_factory=TimebaseConfig)
    phone_gnss: PhoneGnssConfig = field(default_factory=PhoneGnssConfig)
    clock: ClockConfig = field(default_factory=ClockConfig)
    static: StaticConfig = field(default_factory=StaticConfig)
    denoise: DenoiseConfig = field(default_factory=DenoiseConfig)
    magnetometer: MagnetometerConfig = field(default_factory=MagnetometerConfig)
