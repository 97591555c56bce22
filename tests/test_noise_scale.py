"""The adaptive IMU noise scale (fgnav.aiding.noise_scale) and the drift re-admission of the aiding policy: the
scale grows only on innovations that are large, correlated in time and whose fix-to-fix displacement disagrees with
the INS (a wrong propagation), never on white over-large innovations (fix sigmas too small) or on a fix plateau."""

from __future__ import annotations

import numpy as np
import pytest

from fgnav.aiding.noise_scale import (GROWTH_MAX, RHO_HIGH, ImuNoiseScale, interval_nis,
                                      scaled_process_noise)
from fgnav.aiding.policy import AidingPolicy, chi2_quantile
from fgnav.config import AidingPolicyConfig
from fgnav.config.sensors import ImuNoiseConfig
from fgnav.ins.noise import to_si

#: GNSS position epochs per block in these tests
BLOCK = 10
#: fix sigma per axis [m]
SIGMA_M = 1.5
#: the policy's clock [s]
T0 = 100.0


def _feed(scale: ImuNoiseScale, nu: np.ndarray, s_sigma: float, r_sigma: float = SIGMA_M) -> bool:
    """Feed position innovations ``nu`` (n, 3) at 1 Hz, predicted sigma ``s_sigma`` per axis, with the interval test
    against fix noise ``r_sigma`` (the previous fix's post-fit residual = its innovation: no update in between)."""
    changed, prev = False, None
    R = np.eye(3) * r_sigma**2
    for k, v in enumerate(nu):
        t = T0 + k
        nis = float(v @ v) / s_sigma**2
        changed |= scale.observe(t, "gnss_pos", v / s_sigma, nis, 3, interval_nis(prev, t, v, R))
        prev = (t, v, R)
    return changed


def test_a_drifting_propagation_grows_the_scale_by_the_robust_nis_ratio():
    """ν_k = b k: innovations far too large, correlated, and growing faster than the fix noise between fixes."""
    s = ImuNoiseScale(BLOCK)
    b = np.array([6.0, -4.0, 2.0])                       # 7.5 m/s of drift against 1.5 m fixes
    nu = np.outer(np.arange(1, BLOCK + 1), b)
    assert _feed(s, nu, SIGMA_M)
    rho = np.median(np.sum(nu**2, axis=1) / SIGMA_M**2 / chi2_quantile(0.5, 3))
    assert rho > RHO_HIGH
    assert s.scale == pytest.approx(min(rho, GROWTH_MAX))
    assert s.history == [(T0 + BLOCK - 1, s.scale)]


def test_white_overlarge_innovations_do_not_grow_it():
    """Fix sigmas 3x too small: NIS ratio ≈ 9 but no correlation in time: the fixes are wrong, not the IMU."""
    rng = np.random.default_rng(1)
    s = ImuNoiseScale(BLOCK)
    for _ in range(5):
        _feed(s, rng.normal(0.0, 3 * SIGMA_M, (BLOCK, 3)), SIGMA_M)
    assert s.scale == 1.0


def test_a_fix_plateau_does_not_grow_it():
    """A multipath plateau: every innovation ≈ the same 20 m offset (large, perfectly correlated), but the fixes
    move with the INS: the interval test sees only the fix noise."""
    rng = np.random.default_rng(2)
    s = ImuNoiseScale(BLOCK)
    for _ in range(5):
        _feed(s, np.array([20.0, -10.0, 5.0]) + rng.normal(0.0, SIGMA_M, (BLOCK, 3)), SIGMA_M)
    assert s.scale == 1.0


#: largest share of 10-s fix plateaus (exactly stated fix sigmas) on which the scale may grow: the three tests'
#: joint false-alarm rate (measured 1.8 % over 400; the module docstring states it)
PLATEAU_FALSE_ALARM_MAX = 0.04


def test_plateau_false_alarms_are_rare():
    rng = np.random.default_rng(5)
    n_trials, grown = 400, 0
    for _ in range(n_trials):
        s = ImuNoiseScale(BLOCK)
        _feed(s, rng.normal(0.0, 20.0, 3) + rng.normal(0.0, SIGMA_M, (BLOCK, 3)), SIGMA_M)
        grown += s.scale > 1.0
    assert grown / n_trials <= PLATEAU_FALSE_ALARM_MAX


def test_it_relaxes_to_the_stated_noise_and_never_below():
    s = ImuNoiseScale(BLOCK)
    _feed(s, np.outer(np.arange(1, BLOCK + 1), [6.0, -4.0, 2.0]), SIGMA_M)
    grown = s.scale
    rng = np.random.default_rng(3)
    for _ in range(10):               # consistent-or-smaller innovations: NIS ratio well under RHO_LOW
        _feed(s, rng.normal(0.0, 0.3 * SIGMA_M, (BLOCK, 3)), SIGMA_M)
    assert 1.0 == s.scale < grown
    assert s.summary()["max"] == grown


def test_off_with_block_zero():
    s = ImuNoiseScale(0)
    assert not _feed(s, np.outer(np.arange(1, 30), [6.0, -4.0, 2.0]), SIGMA_M)
    assert s.scale == 1.0


def test_interval_nis_is_the_displacement_disagreement_over_the_fix_noise():
    R = np.diag([1.0, 4.0, 9.0])
    prev = (10.0, np.array([1.0, 1.0, 1.0]), R)
    nu = np.array([3.0, 1.0, -2.0])
    d = nu - prev[1]
    assert interval_nis(prev, 11.0, nu, R) == pytest.approx(float(d @ np.linalg.solve(2 * R, d)))
    assert interval_nis(prev, 13.0, nu, R) is None          # beyond MAX_INTERVAL_S
    assert interval_nis(None, 11.0, nu, R) is None


def test_scaled_process_noise_multiplies_the_densities_squared_by_the_scale():
    n = to_si(ImuNoiseConfig())
    m = scaled_process_noise(n, 100.0)
    assert m.gyro_wn_radps_rthz == pytest.approx(10 * n.gyro_wn_radps_rthz)
    assert m.acc_wn_mps2_rthz == pytest.approx(10 * n.acc_wn_mps2_rthz)
    assert m.gyro_bias_sigma_radps == pytest.approx(10 * n.gyro_bias_sigma_radps)
    assert m.gyro_turn_on_sigma_radps == n.gyro_turn_on_sigma_radps     # the initial uncertainty is not noise
    assert scaled_process_noise(n, 1.0) is n


def _rejected_run(policy: AidingPolicy, nu: np.ndarray) -> list[bool]:
    """Decide each innovation of ``nu`` (n, 3) with a NIS far outside the gate; which were re-admitted."""
    R = np.eye(3) * SIGMA_M**2
    return [policy.decide("gnss_pos", 1e4, 3, T0 + k, innovation=(v, R)).readmitted for k, v in enumerate(nu)]


def _policy(**kw) -> AidingPolicy:
    return AidingPolicy(AidingPolicyConfig(readmit_after=10, readmit_drift_after=3, **kw), T0)


def test_a_drifting_rejected_run_is_readmitted_early_once_the_imu_is_suspect():
    p = _policy()
    p.noise_scale.scale = 10.0
    nu = np.array([30.0, 0.0, 0.0]) + np.outer(np.arange(10), [4.0, -3.0, 0.0])
    out = _rejected_run(p, nu)
    assert out == [False, False, True] * 3 + [False]       # each re-admission starts a new run
    assert p.counts["gnss_pos_readmitted_drift"] == 3


def test_a_plateau_run_waits_for_readmit_after():
    rng = np.random.default_rng(4)
    p = _policy()
    p.noise_scale.scale = 10.0
    out = _rejected_run(p, np.array([30.0, -20.0, 5.0]) + rng.normal(0.0, SIGMA_M, (11, 3)))
    assert out == [False] * 10 + [True]


def test_a_drift_back_towards_the_estimate_is_not_a_drift():
    p = _policy()
    p.noise_scale.scale = 10.0
    out = _rejected_run(p, np.outer(np.arange(10, 0, -1), [4.0, -3.0, 0.0]))
    assert not any(out[:10])


def test_no_drift_readmission_while_the_imu_noise_is_as_stated():
    """Without evidence that the IMU is worse than stated, a drifting run of fixes is the fixes' fault (urban
    multipath that moves with the car): only ``readmit_after`` re-admits."""
    p = _policy()
    out = _rejected_run(p, np.outer(np.arange(11), [4.0, -3.0, 0.0]))
    assert out == [False] * 10 + [True]


def test_the_run_says_when_the_imu_looked_noisier_than_stated():
    from fgnav.evaluation.innovations import imu_noise_message

    assert imu_noise_message(1.0, 1.0) is None
    assert imu_noise_message(1.0, 7.5) is None          # relaxed back to the stated noise: a transient
    msg = imu_noise_message(16.0, 100.0)
    assert "10× too small" in msg and "noise_inflation 4" in msg


#: a phone-grade IMU (the simulator's MOTOX) declared industrial-grade (ARW 860x, VRW 20x too small), 600 s car
#: drive with single-point fixes, seed 21 (never used while designing the scale): converged horizontal RMS bound
#: with the adaptive noise [m] (measured 5.2 m and 2 re-initialisations; without it 151 m and 16)
WRONG_GRADE_RMS_MAX_M = 12.0
#: ... and the bound of the run without it, below which the case would not show anything [m]
WRONG_GRADE_OFF_RMS_MIN_M = 30.0


def _wrong_grade_run(block: int, truth_grade: str = "motox"):
    import warnings

    from fgnav.config import config_from_dict
    from fgnav.pipeline import run

    cfg = config_from_dict({
        "backend": "ekf", "profile": {"platform": "car"},
        "dataset": {"name": "sim-phone", "kind": "sim",
                    "options": {"seed": 21, "duration_s": 600.0, "imu_grade": truth_grade,
                                "gnss_model": "spp"}},
        "imu": {"grade": "industrial"}, "aiding": {"policy": {"adapt_imu_noise_block": block}}})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run(cfg, None, progress=False, figures=False)


def test_a_phone_imu_declared_industrial_is_rescued_by_the_adaptive_noise():
    on, off = _wrong_grade_run(BLOCK), _wrong_grade_run(0)
    rms = {k: r.metrics["errors"]["converged"]["horizontal_m"]["rms"] for k, r in (("on", on), ("off", off))}
    assert rms["off"] >= WRONG_GRADE_OFF_RMS_MIN_M
    assert rms["on"] <= WRONG_GRADE_RMS_MAX_M
    assert on.solution.run_info.imu_noise_scale.max >= 1e4          # ~ARW ratio² of the two grades, capped
    assert on.solution.run_info.reinitialisations < off.solution.run_info.reinitialisations


def test_the_right_grade_keeps_the_stated_noise():
    """The same drive with an HG4930 (the industrial preset's own datasheet values): the scale stays 1."""
    assert _wrong_grade_run(BLOCK, "hg4930").solution.run_info.imu_noise_scale.max == 1.0
