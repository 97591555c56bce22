"""Physical constants: WGS84 and Earth rotation, one source for the whole package."""

import numpy as np

#: WGS84 semi-major axis [m]
WGS84_A_M = 6378137.0
#: WGS84 flattening [-]
WGS84_F = 1.0 / 298.257223563
#: WGS84 semi-minor axis [m]
WGS84_B_M = WGS84_A_M * (1.0 - WGS84_F)
#: WGS84 first eccentricity squared [-]
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)
#: Earth gravitational constant GM incl. atmosphere [m^3/s^2]
WGS84_GM_M3PS2 = 3.986004418e14
#: Earth rotation rate [rad/s]
OMEGA_IE_RADPS = 7.292115e-5
#: Second zonal harmonic J2 [-] (Groves 2013, eq. 2.142)
WGS84_J2 = 1.082627e-3
#: Earth rotation vector in the e-frame [rad/s]
OMEGA_IE_ECEF = np.array([0.0, 0.0, OMEGA_IE_RADPS])

#: Somigliana normal gravity at the equator and at the poles [m/s^2] (WGS84, NIMA TR8350.2 eq. 4-1)
GAMMA_EQUATOR_MPS2 = 9.7803253359
GAMMA_POLE_MPS2 = 9.8321849378
#: Somigliana constant k = (b*gamma_p)/(a*gamma_e) - 1 [-]
SOMIGLIANA_K = 0.00193185265241
#: m = omega^2 a^2 b / GM [-]
WGS84_M = OMEGA_IE_RADPS**2 * WGS84_A_M**2 * WGS84_B_M / WGS84_GM_M3PS2

#: Standard gravity, used only for unit conversions (g -> m/s^2) [m/s^2]
STANDARD_GRAVITY_MPS2 = 9.80665

#: GPS epoch offset helpers
SECONDS_PER_WEEK = 604800.0
#: GPS time (s since 1980-01-06) of the Unix epoch (1970-01-01) ignoring leap seconds
GPS_MINUS_UNIX_S = -315964800.0
#: GPS-UTC leap seconds valid since 2017-01-01
GPS_UTC_LEAP_S = 18.0

DEG = np.pi / 180.0
