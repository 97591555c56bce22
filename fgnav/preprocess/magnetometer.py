"""Magnetometer: hard/soft-iron calibration, tilt-compensated heading, and a trust test.

Measurement model (Ozyagcilar 2012, Freescale AN4246/AN4248; thesis §6.3 and Table 6-4)::

    m_b = W R_b_n B_n + V + noise

with the hard-iron offset V [µT] and the soft-iron matrix W. The locus of m_b over all attitudes is the
ellipsoid ``(m - V)ᵀ M (m - V) = 1``; its algebraic least-squares fit gives V and the symmetric
``W⁻¹ = B √M`` (B the field magnitude), so that ``m_cal = W⁻¹ (m - V)`` lies on a sphere of radius B.
W is determined only up to a rotation (the symmetric choice is returned). A full ellipsoid needs a wide spread
of attitudes (the phone waved in figure eights); a car drive rotating only about the vertical leaves it
ill-conditioned — then the ``sphere`` model (offset only) is the sensible fit and the condition number says so.

Heading (Groves 2013 eq. 6.7, body FRD, NED): level the calibrated vector with roll φ and pitch θ,
``m_h = R_y(θ) R_x(φ) m_b``; magnetic heading ``ψ_m = atan2(-m_h,y, m_h,x)``; true heading ``ψ = ψ_m + D``
(declination D, east positive).

:func:`magnetometer_quality` decides whether the magnetometer can aid the heading (the Moto-X magnetometer
could not: it followed the turns with a fraction of their amplitude).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.linalg import sqrtm

from ..rotations import wrap_pi

#: default acceptance limits of the quality test
FIELD_STD_REL_MAX = 0.05       # std of |m_cal| over its mean
FIELD_BIAS_REL_MAX = 0.10      # |mean |m_cal| - expected| over expected
FIT_RESIDUAL_REL_MAX = 0.05    # RMS ellipsoid-fit residual over B
HEADING_RMS_MAX_RAD = np.deg2rad(10.0)
SENSITIVITY_RANGE = (0.8, 1.2)  # regression slope of magnetic heading changes on reference changes
CORRELATION_MIN = 0.7
#: condition number of the normal matrix above which the ellipsoid is not observable from the data
ELLIPSOID_COND_MAX = 1e8


@dataclass(frozen=True)
class MagCalibration:
    """Hard/soft-iron calibration.

    offset_ut : (3,) hard-iron V [µT]; W_inv : (3, 3) soft-iron inverse (symmetric), ``m_cal = W_inv (m - V)``;
    field_ut : field magnitude B the calibrated vectors have [µT] (given, or ``det(M)^(-1/6)`` = the geometric
    mean radius of the ellipsoid); residual_rel : RMS of (|m_cal| - B)/B over the fit data;
    model : ``ellipsoid`` or ``sphere``; condition : condition number of the scaled design matrix
    """

    offset_ut: np.ndarray
    W_inv: np.ndarray
    field_ut: float
    residual_rel: float
    model: str
    condition: float

    def apply(self, mag_ut) -> np.ndarray:
        """Calibrated field (n, 3) [µT] of raw readings (n, 3) (body axes)."""
        m = np.asarray(mag_ut, float)
        return (m - self.offset_ut) @ self.W_inv.T


def fit_calibration(mag_ut, model: Literal["ellipsoid", "sphere"] = "ellipsoid",
                    field_ut: float | None = None) -> MagCalibration:
    """Hard/soft-iron calibration by an algebraic ellipsoid (or sphere) fit.

    Parameters
    ----------
    mag_ut : (n, 3) raw magnetometer readings [µT] over many attitudes
    model : ``ellipsoid`` (9 parameters: V and symmetric W⁻¹) or ``sphere`` (V and B only, W⁻¹ = I)
    field_ut : known local field magnitude (e.g. from the World Magnetic Model); None = from the fit

    The ellipsoid fit is the general quadric ``uᵀQu + 2bᵀu = 1`` solved by linear least squares on
    ``[x², y², z², 2xy, 2xz, 2yz, 2x, 2y, 2z] p = 1`` after centring and scaling the data (u); the sphere fit
    solves ``|u|² = 2cᵀu + (r² - |c|²)``.
    Raises ValueError when fewer than 10 (ellipsoid) / 4 (sphere) readings are given.
    """
    m = np.asarray(mag_ut, float)
    if m.ndim != 2 or m.shape[1] != 3:
        raise ValueError(f"mag_ut must have shape (n, 3), got {m.shape}")
    c0 = m.mean(axis=0)
    s0 = float(np.sqrt(np.mean(np.sum((m - c0) ** 2, axis=1))))
    u = (m - c0) / s0
    x, y, z = u.T
    if model == "sphere":
        if m.shape[0] < 4:
            raise ValueError("sphere fit needs >= 4 readings")
        A = np.column_stack([2 * x, 2 * y, 2 * z, np.ones_like(x)])
        rhs = x * x + y * y + z * z
        sol, *_ = np.linalg.lstsq(A, rhs, rcond=None)
        cen = sol[:3]
        r2 = sol[3] + cen @ cen
        M = np.eye(3) / r2
        cond = float(np.linalg.cond(A))
    elif model == "ellipsoid":
        if m.shape[0] < 10:
            raise ValueError("ellipsoid fit needs >= 10 readings")
        D = np.column_stack([x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z])
        cond = float(np.linalg.cond(D))
        p, *_ = np.linalg.lstsq(D, np.ones_like(x), rcond=None)
        Q = np.array([[p[0], p[3], p[4]], [p[3], p[1], p[5]], [p[4], p[5], p[2]]])
        b = p[6:9]
        # uᵀQu + 2bᵀu = 1  →  (u - c)ᵀ Q (u - c) = 1 + cᵀQc,  c = -Q⁻¹ b
        cen = -np.linalg.solve(Q, b)
        k = 1.0 + cen @ Q @ cen
        M = Q / k
        if np.any(np.linalg.eigvalsh(M) <= 0):
            raise ValueError("ellipsoid fit did not give an ellipsoid (attitudes too few or too similar); "
                             "use model='sphere'")
    else:
        raise ValueError(f"model must be 'ellipsoid' or 'sphere', got {model!r}")
    offset = c0 + s0 * cen
    M_ut = M / s0**2
    b_fit = float(np.linalg.det(M_ut) ** (-1.0 / 6.0))
    b_out = b_fit if field_ut is None else float(field_ut)
    W_inv = b_out * np.real(sqrtm(M_ut))
    W_inv = 0.5 * (W_inv + W_inv.T)
    cal = MagCalibration(offset, W_inv, b_out, 0.0, model, cond)
    mag = np.linalg.norm(cal.apply(m), axis=1)
    resid = float(np.sqrt(np.mean((mag - b_out) ** 2)) / b_out)
    return MagCalibration(offset, W_inv, b_out, resid, model, cond)


def tilt_compensated_heading(mag_b_ut, roll_rad, pitch_rad, declination_rad: float = 0.0) -> np.ndarray:
    """True heading [rad] in (-π, π] from calibrated body-FRD field vectors and roll/pitch (Groves eq. 6.7).

    Parameters
    ----------
    mag_b_ut : (n, 3) or (3,) calibrated magnetic field, body FRD [µT]
    roll_rad, pitch_rad : (n,) or scalar attitude
    declination_rad : magnetic declination D (east positive): ψ = ψ_m + D
    """
    m = np.atleast_2d(np.asarray(mag_b_ut, float))
    r = np.asarray(roll_rad, float)
    p = np.asarray(pitch_rad, float)
    cr, sr, cp, sp = np.cos(r), np.sin(r), np.cos(p), np.sin(p)
    mx, my, mz = m[:, 0], m[:, 1], m[:, 2]
    # m_h = R_y(θ) R_x(φ) m_b  (levelled field; heading about the vertical only remains)
    hx = mx * cp + my * sr * sp + mz * cr * sp
    hy = my * cr - mz * sr
    psi = wrap_pi(np.arctan2(-hy, hx) + declination_rad)
    return psi if np.ndim(mag_b_ut) > 1 else psi[0]


@dataclass(frozen=True)
class MagQuality:
    """Verdict of :func:`magnetometer_quality`.

    usable : True when every applicable test passed; reasons : the failed tests, human-readable;
    metrics : the measured figures (field_std_rel, field_bias_rel, fit_residual_rel, heading_rms_rad,
    sensitivity, correlation) — NaN for tests that could not be run
    """

    usable: bool
    reasons: list[str]
    metrics: dict = field(default_factory=dict)


def magnetometer_quality(mag_cal_ut, heading_mag_rad=None, t_s=None, reference_heading_rad=None,
                         yaw_rate_radps=None, expected_field_ut: float | None = None,
                         calibration: MagCalibration | None = None, min_turn_rad: float = np.deg2rad(30.0),
                         field_std_rel_max: float = FIELD_STD_REL_MAX, field_bias_rel_max: float = FIELD_BIAS_REL_MAX,
                         heading_rms_max_rad: float = HEADING_RMS_MAX_RAD,
                         sensitivity_range: tuple[float, float] = SENSITIVITY_RANGE,
                         correlation_min: float = CORRELATION_MIN) -> MagQuality:
    """Is the magnetometer trustworthy for heading aiding?

    Tests (each skipped when its inputs are missing):

    1. field magnitude consistency: std(|m_cal|)/mean ≤ ``field_std_rel_max`` (disturbances, bad calibration),
       and |mean - expected|/expected ≤ ``field_bias_rel_max`` when ``expected_field_ut`` is given;
    2. calibration residual ≤ ``FIT_RESIDUAL_REL_MAX`` (from ``calibration``);
    3. agreement with a reference heading (e.g. GNSS course at speed, or an INS): RMS of the wrapped difference
       after removing its circular mean (an unknown declination/mounting offset) ≤ ``heading_rms_max_rad``;
    4. sensitivity: the regression slope of magnetic heading changes on reference changes (from the reference
       heading, or the integrated ``yaw_rate_radps``) within ``sensitivity_range``, with correlation ≥
       ``correlation_min``; needs ≥ ``min_turn_rad`` of turning. This catches the Moto-X case: a heading that
       follows the turns with a fraction of their amplitude.

    Parameters
    ----------
    mag_cal_ut : (n, 3) calibrated field [µT]
    heading_mag_rad : (n,) magnetic (tilt-compensated, declination-corrected) heading
    t_s : (n,) time stamps (needed with ``yaw_rate_radps``)
    reference_heading_rad : (n,) reference heading on the same stamps
    yaw_rate_radps : (n,) heading rate (gyro about the vertical) on the same stamps
    """
    reasons = []
    met = {k: float("nan") for k in ("field_std_rel", "field_bias_rel", "fit_residual_rel", "heading_rms_rad",
                                      "sensitivity", "correlation")}
    mag = np.linalg.norm(np.asarray(mag_cal_ut, float), axis=1)
    met["field_std_rel"] = float(np.std(mag) / np.mean(mag))
    if met["field_std_rel"] > field_std_rel_max:
        reasons.append(f"field magnitude varies by {100 * met['field_std_rel']:.1f} % (limit "
                       f"{100 * field_std_rel_max:.1f} %): magnetic disturbances or a bad calibration")
    if expected_field_ut:
        met["field_bias_rel"] = float(abs(np.mean(mag) - expected_field_ut) / expected_field_ut)
        if met["field_bias_rel"] > field_bias_rel_max:
            reasons.append(f"mean field {np.mean(mag):.1f} µT differs from the expected {expected_field_ut:.1f} µT "
                           f"by {100 * met['field_bias_rel']:.1f} %")
    if calibration is not None:
        met["fit_residual_rel"] = calibration.residual_rel
        if calibration.residual_rel > FIT_RESIDUAL_REL_MAX:
            reasons.append(f"calibration residual {100 * calibration.residual_rel:.1f} % of the field "
                           f"(limit {100 * FIT_RESIDUAL_REL_MAX:.1f} %)")
    if heading_mag_rad is not None:
        hm = np.unwrap(np.asarray(heading_mag_rad, float))
        ref = None
        if reference_heading_rad is not None:
            ref = np.unwrap(np.asarray(reference_heading_rad, float))
            d = wrap_pi(hm - ref)
            mean_off = np.arctan2(np.mean(np.sin(d)), np.mean(np.cos(d)))
            met["heading_rms_rad"] = float(np.sqrt(np.mean(wrap_pi(d - mean_off) ** 2)))
            if met["heading_rms_rad"] > heading_rms_max_rad:
                reasons.append(f"heading differs from the reference by {np.rad2deg(met['heading_rms_rad']):.1f} deg "
                               f"RMS (limit {np.rad2deg(heading_rms_max_rad):.1f} deg)")
        elif yaw_rate_radps is not None and t_s is not None:
            t = np.asarray(t_s, float)
            wz = np.asarray(yaw_rate_radps, float)
            ref = np.concatenate([[0.0], np.cumsum(0.5 * (wz[1:] + wz[:-1]) * np.diff(t))])
        if ref is not None:
            if np.ptp(ref) < min_turn_rad:
                reasons.append(f"too little turning ({np.rad2deg(np.ptp(ref)):.0f} deg < "
                               f"{np.rad2deg(min_turn_rad):.0f} deg) to test the sensitivity")
            else:
                dr, dm = ref - ref.mean(), hm - hm.mean()
                met["sensitivity"] = float(np.dot(dr, dm) / np.dot(dr, dr))
                met["correlation"] = float(np.corrcoef(dr, dm)[0, 1])
                lo, hi = sensitivity_range
                if not lo <= met["sensitivity"] <= hi:
                    reasons.append(f"heading sensitivity {met['sensitivity']:.2f} outside [{lo}, {hi}]: the "
                                   f"magnetic heading does not follow the turns")
                if met["correlation"] < correlation_min:
                    reasons.append(f"heading correlation with the reference {met['correlation']:.2f} < "
                                   f"{correlation_min}")
    return MagQuality(not reasons, reasons, met)
