"""Phone fixes -> velocity (course made good × speed, v_U = 0) and sigmas as the thesis derived them."""

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.constants import DEG
from fgnav.frames import ecef_to_lla, ned_to_ecef
from fgnav.preprocess import phone_gnss as P

ATOL_VEL_MPS = 1e-3  # the course made good of exact positions on a straight line
COURSE_DEG = 30.0
SPEED_MPS = 12.0
HACC_M = 4.0


def _straight_fixes(n=20, course_deg=COURSE_DEG, speed=SPEED_MPS, dt=1.0):
    ref = (np.deg2rad(51.0), np.deg2rad(-114.0), 1100.0)
    t = np.arange(n) * dt
    d = speed * t
    ned = np.column_stack([d * np.cos(course_deg * DEG), d * np.sin(course_deg * DEG), np.zeros(n)])
    lat, lon, h = ecef_to_lla(ned_to_ecef(ned, ref))
    return pd.DataFrame({S.T: 1000.0 + t, S.LAT: np.rad2deg(lat), S.LON: np.rad2deg(lon), S.H: h,
                         S.HACC: HACC_M, S.SPEED: speed})


def test_velocity_from_course_made_good():
    gnss, rep = P.phone_fixes_to_gnss(_straight_fixes())
    np.testing.assert_allclose(gnss[S.VEL[0]], SPEED_MPS * np.cos(COURSE_DEG * DEG), atol=ATOL_VEL_MPS)
    np.testing.assert_allclose(gnss[S.VEL[1]], SPEED_MPS * np.sin(COURSE_DEG * DEG), atol=ATOL_VEL_MPS)
    np.testing.assert_array_equal(gnss[S.VEL[2]], 0.0)
    assert rep.course_source == {"made_good": 20, "reported": 0}
    S.validate_gnss(gnss)


def test_thesis_sigmas():
    gnss, _ = P.phone_fixes_to_gnss(_straight_fixes(), pos_sigma_model="thesis")
    c = COURSE_DEG * DEG
    np.testing.assert_allclose(gnss[S.POS_SIGMA[2]], 2.0 * HACC_M)           # σ_U = 2 × horizontal accuracy
    np.testing.assert_allclose(gnss[S.POS_SIGMA[0]], HACC_M * abs(np.cos(c)), rtol=1e-6)
    np.testing.assert_allclose(gnss[S.POS_SIGMA[1]], HACC_M * abs(np.sin(c)), rtol=1e-6)
    # central difference at an inner epoch: Δt = 2 s, |Δr| = 2 s · v; per-axis σ_h = hacc / 1.5096
    sh = HACC_M / np.sqrt(-2 * np.log(0.32))
    sig_perp = np.sqrt(2.0) * sh
    sig_s = sig_perp / 2.0
    sig_c = sig_perp / (2.0 * SPEED_MPS)
    s_vn = np.sqrt(np.cos(c) ** 2 * sig_s**2 + SPEED_MPS**2 * np.sin(c) ** 2 * sig_c**2)
    s_ve = np.sqrt(np.sin(c) ** 2 * sig_s**2 + SPEED_MPS**2 * np.cos(c) ** 2 * sig_c**2)
    assert gnss[S.VEL_SIGMA[0]].iloc[5] == pytest.approx(s_vn, rel=1e-3)
    assert gnss[S.VEL_SIGMA[1]].iloc[5] == pytest.approx(s_ve, rel=1e-3)
    # vertical velocity: differenced heights, sqrt(2) · 2 hacc / 2 s
    assert gnss[S.VEL_SIGMA[2]].iloc[5] == pytest.approx(np.sqrt(2.0) * 2.0 * HACC_M / 2.0, rel=1e-9)


def test_thesis_split_is_floored_and_isotropic_model():
    gnss, _ = P.phone_fixes_to_gnss(_straight_fixes(course_deg=90.0), pos_sigma_model="thesis")
    np.testing.assert_allclose(gnss[S.POS_SIGMA[0]], 0.1 * HACC_M)  # across a due-east course: the floor
    iso, _ = P.phone_fixes_to_gnss(_straight_fixes(), pos_sigma_model="isotropic")
    np.testing.assert_allclose(iso[S.POS_SIGMA[0]], HACC_M / np.sqrt(-2 * np.log(0.32)))


def test_reported_bearing_and_accuracies_are_used():
    fx = _straight_fixes()
    fx[S.COURSE] = COURSE_DEG + 5.0  # a reported bearing that differs from the made-good course
    fx[P.SIGMA_SPEED] = 0.2
    fx[P.SIGMA_COURSE] = 1.0
    gnss, rep = P.phone_fixes_to_gnss(fx, course="auto")
    c = (COURSE_DEG + 5.0) * DEG
    assert rep.course_source["reported"] == 20
    np.testing.assert_allclose(gnss[S.VEL[1]], SPEED_MPS * np.sin(c), atol=1e-9)
    s_vn = np.sqrt(np.cos(c) ** 2 * 0.2**2 + SPEED_MPS**2 * np.sin(c) ** 2 * (1.0 * DEG) ** 2)
    np.testing.assert_allclose(gnss[S.VEL_SIGMA[0]], s_vn, rtol=1e-9)
    made, _ = P.phone_fixes_to_gnss(fx, course="made_good")
    np.testing.assert_allclose(made[S.VEL[1]], SPEED_MPS * np.sin(COURSE_DEG * DEG), atol=ATOL_VEL_MPS)


def test_low_speed_course_is_uninformative_and_errors():
    fx = _straight_fixes(speed=0.1)
    gnss, rep = P.phone_fixes_to_gnss(fx)
    assert rep.n_low_speed == 20
    assert gnss[S.VEL_SIGMA[0]].iloc[5] >= 0.1 * np.pi / np.sqrt(3) * abs(np.sin(COURSE_DEG * DEG))
    with pytest.raises(S.InputError, match="horiz_acc_m"):
        P.phone_fixes_to_gnss(fx.drop(columns=[S.HACC]), source="phone.csv")
    with pytest.raises(S.InputError, match="course_deg"):
        P.phone_fixes_to_gnss(fx, course="reported")


#: the white-noise sigma of a Doppler speed series recovered from its second differences: relative tolerance
#: for 600 samples (the MAD's standard error is ~1.65/√n ≈ 7 % of σ; the smooth speed profile adds < 1 %)
RTOL_SPEED_SIGMA = 0.15
SPEED_NOISE_MPS = 0.2


def _noisy_speed_fixes(seed=4, n=600):
    rng = np.random.default_rng(seed)
    fixes = _straight_fixes(n=n)
    t = fixes[S.T].to_numpy() - fixes[S.T].iloc[0]
    true_speed = SPEED_MPS + 3.0 * np.sin(2 * np.pi * t / 120.0)     # ± 3 m/s over 2 min: a car's speed changes
    fixes[S.SPEED] = true_speed + rng.standard_normal(n) * SPEED_NOISE_MPS
    fixes[S.COURSE] = COURSE_DEG
    return fixes


def test_speed_noise_from_its_second_differences():
    fixes = _noisy_speed_fixes()
    sig = P.speed_noise_sigma(fixes[S.T].to_numpy(), fixes[S.SPEED].to_numpy())
    assert sig == pytest.approx(SPEED_NOISE_MPS, rel=RTOL_SPEED_SIGMA)
    assert np.isnan(P.speed_noise_sigma(fixes[S.T].to_numpy()[:4], fixes[S.SPEED].to_numpy()[:4]))
    # at rest (below min_speed) the rectified |v| carries no usable noise figure
    assert np.isnan(P.speed_noise_sigma(fixes[S.T].to_numpy(), np.full(len(fixes), 0.1)))


#: the thesis's propagated speed sigma from differenced fixes (4 m accuracy: sqrt(2) 2.65 m / 1 s = 3.7 m/s) is far
#: above the Doppler speed's own noise (0.2 m/s, ratio 18): at least this ratio
PROPAGATED_OVER_DOPPLER_MIN = 5.0


def test_estimated_speed_sigma_replaces_the_propagated_one():
    fixes = _noisy_speed_fixes()
    prop, _ = P.phone_fixes_to_gnss(fixes, course="reported", pos_sigma_model="isotropic")
    est, rep = P.phone_fixes_to_gnss(fixes, course="reported", pos_sigma_model="isotropic", speed_sigma="estimated")
    sig = rep.sigma_speed_estimated_mps
    assert sig == pytest.approx(SPEED_NOISE_MPS, rel=RTOL_SPEED_SIGMA)
    # isotropic Doppler velocity noise: σ_s along the track, s σ_c = σ_s across it, so σ_vN = σ_vE = σ_s
    np.testing.assert_allclose(est[S.VEL_SIGMA[0]], sig, rtol=1e-9)
    np.testing.assert_allclose(est[S.VEL_SIGMA[1]], sig, rtol=1e-9)
    assert np.all(prop[S.VEL_SIGMA[0]] > PROPAGATED_OVER_DOPPLER_MIN * sig)
    with pytest.raises(ValueError, match="speed_sigma"):
        P.phone_fixes_to_gnss(fixes, speed_sigma="guess")


#: fix-error correlation fitted from the fixes and their Doppler velocity on a 2-h record with a known error
#: process (first-order Gauss-Markov τ = 60 s, 90 % of the variance, + white): relative tolerances on τ and on the
#: equivalent white-noise factor k (the variogram of one 2-h record scatters: error seeds 5, 6, 7 give τ = 48, 51,
#: 80 s and k = 9.2, 9.7, 11.7 for the true 10.4)
TAU_TRUE_S, FRAC_TRUE, SIGMA_FIX_M = 60.0, 0.9, 5.0
RTOL_TAU, RTOL_K = 0.4, 0.2
#: relative tolerance on the fitted white and Gauss-Markov sigmas (true 1.58 m / 4.74 m; error seeds 5, 6, 7 give
#: 1.60 / 4.25, 1.49 / 4.80, 1.95 / 4.64 m)
RTOL_SIGMA = 0.3
#: independent fixes have k = 1; a spurious fitted correlated share of the white variogram's scatter may raise it to
#: this (k 1.3: f (1 + φ)/(1 − φ) ≤ 0.69, e.g. f ≤ 0.6 % at τ = 60 s)
ATOL_K_WHITE = 0.3


def _correlated_fix_errors(seed, n, dt=1.0):
    rng = np.random.default_rng(seed)
    phi = np.exp(-dt / TAU_TRUE_S)
    gm = np.zeros((n, 2))
    gm[0] = rng.standard_normal(2)
    for k in range(1, n):
        gm[k] = phi * gm[k - 1] + np.sqrt(1 - phi**2) * rng.standard_normal(2)
    return SIGMA_FIX_M * (np.sqrt(FRAC_TRUE) * gm + np.sqrt(1 - FRAC_TRUE) * rng.standard_normal((n, 2)))


def test_fix_error_correlation_recovers_a_gauss_markov_process():
    n, dt, sig_v = 7200, 1.0, 0.2
    rng = np.random.default_rng(11)
    t = np.arange(n) * dt
    vel = np.column_stack([8.0 * np.cos(t / 300.0), 8.0 * np.sin(t / 300.0)])     # a slow circle
    pos = np.vstack([np.zeros((1, 2)), np.cumsum(0.5 * (vel[1:] + vel[:-1]) * dt, axis=0)])
    fixes = pos + _correlated_fix_errors(5, n, dt)
    vel_meas = vel + rng.standard_normal((n, 2)) * sig_v
    c = P.fix_error_correlation(t, fixes, vel_meas, sig_v)
    assert c.ok
    assert c.tau_s == pytest.approx(TAU_TRUE_S, rel=RTOL_TAU)
    phi = np.exp(-dt / TAU_TRUE_S)
    k_true = np.sqrt((1 - FRAC_TRUE) + FRAC_TRUE * (1 + phi) / (1 - phi))     # AR(1): sum of φ^|j|
    assert c.sigma_factor == pytest.approx(k_true, rel=RTOL_K)
    assert c.sigma_white_m == pytest.approx(SIGMA_FIX_M * np.sqrt(1 - FRAC_TRUE), rel=RTOL_SIGMA)
    assert c.sigma_corr_m == pytest.approx(SIGMA_FIX_M * np.sqrt(FRAC_TRUE), rel=RTOL_SIGMA)
    # independent fixes: no inflation
    white = pos + rng.standard_normal((n, 2)) * SIGMA_FIX_M
    cw = P.fix_error_correlation(t, white, vel_meas, sig_v)
    assert cw.sigma_factor == pytest.approx(1.0, abs=ATOL_K_WHITE)
    # too short a record for the lags: flagged, no inflation
    short = P.fix_error_correlation(t[:100], fixes[:100], vel_meas[:100], sig_v)
    assert not short.ok and short.sigma_factor == 1.0


def test_white_part_sigma_is_the_isotropic_one_without_a_correlation_fit():
    """``white_part`` = isotropic × √(1 − f); a record too short for the fit (f unknown) keeps the isotropic sigma."""
    fixes = _straight_fixes()
    iso, _ = P.phone_fixes_to_gnss(fixes, pos_sigma_model="isotropic")
    wp, rep = P.phone_fixes_to_gnss(fixes, pos_sigma_model="white_part")
    assert not rep.correlation.ok
    np.testing.assert_allclose(wp[S.POS_SIGMA[0]], HACC_M / P.R68_PER_SIGMA, rtol=1e-12)
    np.testing.assert_allclose(wp[list(S.POS_SIGMA)].to_numpy(), iso[list(S.POS_SIGMA)].to_numpy(), rtol=1e-12)
