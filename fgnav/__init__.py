"""fgnav — GNSS/INS navigation with an error-state EKF and GTSAM factor-graph smoothers.

Conventions (stated once here and in the README; every module follows them)
--------------------------------------------------------------------------
Frames
    ``ecef``  Earth-centred Earth-fixed, WGS84 (the e-frame of the thesis).
    ``ned``   local navigation frame: north, east, down, tangent to the WGS84
              ellipsoid at the current position (or at a fixed anchor where a
              module says so, e.g. the factor graph's local-level frame).
    ``enu``   east, north, up; used only where an outside format demands it.
    ``b``     IMU body frame: forward, right, down (FRD). Readers rotate sensor
              axes into it (``R_b_sensor``) so that every backend sees FRD.
    ``v``     vehicle frame: forward, right, down of the car; the IMU may be
              mounted at small angles to it (``R_v_b``).
Naming
    A vector ``x`` in frame ``a`` is ``x_a``; a rotation matrix taking frame
    ``b`` coordinates to frame ``a`` is ``R_a_b`` so that ``v_a = R_a_b @ v_b``.
    Angular rate of frame ``b`` relative to ``i`` expressed in ``b``: ``omega_ib_b``.
Units
    SI inside the code (m, s, rad, m/s, m/s², rad/s). Anything else carries a
    suffix: ``_deg``, ``_ut`` (micro-tesla), ``_deg_per_h`` ... DataFrame columns
    and config keys always carry their unit (``_m``, ``_mps``, ``_mps2``,
    ``_radps``, ``_s``, ``_hz``); noise densities ``_radps_rthz``, ``_mps2_rthz``.
Time
    One clock: ``t_s``, float seconds. GPS time (seconds since 1980-01-06 00:00
    GPST, no leap seconds) where the data have it, otherwise the device clock.
    An IMU row at ``t_s[k]`` holds the mean angular rate and mean specific force
    over the interval ``(t_s[k-1], t_s[k]]``, i.e. increment / Δt, stamped at
    the END of the interval (as KF-GINS increments are).
Attitude
    roll, pitch, heading are the z-y-x Euler angles of ``R_ned_b``: heading is
    clockwise from north (0..360 deg in outputs), pitch positive nose-up, roll
    positive right-wing-down. Attitude differences are wrapped to (-180, 180].
Schemas
    IMU, GNSS-fix and truth streams are pandas DataFrames with the column names
    in :mod:`fgnav.schema`, validated on load.
"""

__version__ = "0.1.0"
