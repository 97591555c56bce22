"""Static calibration: static detection, turn-on biases, 1-s variance and Allan noise densities, Gauss-Markov fit."""

import numpy as np
import pandas as pd
import pytest
from scipy.signal import lfilter

from fgnav import schema as S
from fgnav.constants import OMEGA_IE_RADPS
from fgnav.frames import normal_gravity
from fgnav.preprocess import static_calibration as C
from fgnav.rotations import euler_to_R

FS_HZ = 25.0
LAT_RAD = np.deg2rad(51.08)
H_M = 1100.0
ACC_BIAS = np.array([0.617, -0.383, 0.057])   # thesis's Moto-X open-sky turn-on biases
GYRO_BIAS = np.array([0.016, 0.072, 0.010])
ACC_SIGMA = 0.05   # per-sample white noise [m/s²]
GYRO_SIGMA = 0.005  # [rad/s]


def _static_imu(rng, n, roll, pitch, heading, acc_bias=ACC_BIAS, gyro_bias=GYRO_BIAS, t0=0.0):
    R_ned_b = euler_to_R(roll, pitch, heading)
    g = float(normal_gravity(LAT_RAD, H_M))
    f_b = R_ned_b.T @ np.array([0.0, 0.0, -g])
    w_b = R_ned_b.T @ (OMEGA_IE_RADPS * np.array([np.cos(LAT_RAD), 0.0, -np.sin(LAT_RAD)]))
    f = f_b + acc_bias + rng.normal(0, ACC_SIGMA, (n, 3))
    w = w_b + gyro_bias + rng.normal(0, GYRO_SIGMA, (n, 3))
    t = t0 + np.arange(1, n + 1) / FS_HZ
    return pd.DataFrame({S.T: t, **{c: w[:, j] for j, c in enumerate(S.GYRO)},
                         **{c: f[:, j] for j, c in enumerate(S.ACC)}})


def test_turn_on_biases_with_known_attitude():
    rng = np.random.default_rng(10)
    n = int(30 * FS_HZ)  # thesis: ~30 s static after power-on
    roll, pitch, heading = 0.03, -0.02, 1.2
    imu = _static_imu(rng, n, roll, pitch, heading)
    b = C.turn_on_biases(imu, LAT_RAD, H_M, roll_rad=roll, pitch_rad=pitch, heading_rad=heading)
    assert b.attitude_source == "given" and b.earth_rate_removed
    # standard error of a mean of n samples, 4 sigma
    np.testing.assert_allclose(b.acc_bias_mps2, ACC_BIAS, atol=4 * ACC_SIGMA / np.sqrt(n))
    np.testing.assert_allclose(b.gyro_bias_radps, GYRO_BIAS, atol=4 * GYRO_SIGMA / np.sqrt(n))
    np.testing.assert_allclose(b.acc_bias_sigma_mps2, ACC_SIGMA / np.sqrt(n), rtol=0.2)


def test_coarse_attitude_sees_only_the_vertical_bias():
    rng = np.random.default_rng(11)
    n = int(30 * FS_HZ)
    imu = _static_imu(rng, n, 0.0, 0.0, 0.0)
    b = C.turn_on_biases(imu, LAT_RAD, H_M)
    assert b.attitude_source == "coarse" and not b.earth_rate_removed
    g = float(normal_gravity(LAT_RAD, H_M))
    f_mean = np.array([0.0, 0.0, -g]) + ACC_BIAS
    up = f_mean / np.linalg.norm(f_mean)
    # the estimate is the bias component along the measured gravity direction: |f̄| - γ
    np.testing.assert_allclose(b.acc_bias_mps2, (np.linalg.norm(f_mean) - g) * up, atol=4 * ACC_SIGMA / np.sqrt(n))
    # and the horizontal bias went into roll/pitch: roll = atan2(-f_y, -f_z)
    assert b.roll_rad == pytest.approx(np.arctan2(-ACC_BIAS[1], g - ACC_BIAS[2]), abs=1e-3)


def test_multi_position_accel_bias():
    rng = np.random.default_rng(12)
    g = float(normal_gravity(LAT_RAD, H_M))
    n = int(20 * FS_HZ)
    poses = [(0, 0, 0), (np.pi, 0, 0), (np.pi / 2, 0, 0), (-np.pi / 2, 0, 0), (0, np.pi / 2 - 0.01, 0),
             (0, -np.pi / 2 + 0.01, 0)]
    means = [_static_imu(rng, n, *p)[S.ACC].to_numpy().mean(axis=0) for p in poses]
    b, rms = C.acc_bias_multi_position(means, g)
    np.testing.assert_allclose(b, ACC_BIAS, atol=6 * ACC_SIGMA / np.sqrt(n))
    assert rms < 4 * ACC_SIGMA / np.sqrt(n)
    with pytest.raises(ValueError, match=">= 4 poses"):
        C.acc_bias_multi_position(means[:3], g)


def test_detect_static_periods():
    rng = np.random.default_rng(13)
    a = _static_imu(rng, int(30 * FS_HZ), 0, 0, 0)
    moving = _static_imu(rng, int(60 * FS_HZ), 0, 0, 0, t0=a[S.T].iloc[-1])
    tm = moving[S.T].to_numpy()
    moving["gyro_z_radps"] += 0.3 * np.sin(2 * np.pi * tm / 7.0) ** 2
    moving["acc_x_mps2"] += 1.0 * np.sin(2 * np.pi * tm / 5.0) + rng.normal(0, 0.3, tm.size)
    b = _static_imu(rng, int(20 * FS_HZ), 0, 0, 0, t0=tm[-1])
    imu = pd.concat([a, moving, b], ignore_index=True)
    det = C.detect_static(imu)
    assert len(det.intervals) == 2
    (s0, e0), (s1, e1) = det.intervals
    # within one moving window of the true edges (30 s and 90 s)
    assert s0 == pytest.approx(a[S.T].iloc[0], abs=0.1) and e0 == pytest.approx(30.0, abs=1.0)
    assert s1 == pytest.approx(90.0, abs=1.0) and e1 == pytest.approx(110.0, abs=0.1)
    # a GNSS speed above the ZUPT threshold vetoes the IMU's verdict (e.g. smooth cruising on a highway)
    tg = np.arange(0.0, 111.0, 1.0)
    gnss = pd.DataFrame({S.T: tg, S.SPEED: np.where(tg > 95.0, 5.0, 0.0)})
    det_g = C.detect_static(imu, gnss=gnss)
    assert len(det_g.intervals) == 1 and det_g.intervals[0][1] <= 30.0 + 1.0


def test_noise_density_1s_and_allan_on_white_noise():
    rng = np.random.default_rng(14)
    density = 0.01  # [unit/√Hz]
    n = int(3600 * FS_HZ)
    x = rng.normal(0.0, density * np.sqrt(FS_HZ), n)  # per-sample σ = N / √Δt
    nd = C.noise_density_1s(x, FS_HZ)
    # mean of 3600 block variances with 24 dof each: relative std of σ² ≈ sqrt(2 / 86400) ≈ 0.5 % -> 2 % on N
    assert nd.density[0] == pytest.approx(density, rel=0.02)
    assert nd.n_blocks == 3600
    an = C.allan_noise(x, FS_HZ)
    assert an.white_slope == pytest.approx(-0.5, abs=0.03)
    assert an.white_density == pytest.approx(density, rel=0.03)


def test_allan_bias_instability_of_a_random_walk_plateau():
    # white noise + a bias following a random walk: the Allan curve bends up after its minimum; the
    # bias-instability figure is the minimum / 0.664 and sits at a τ between the two regimes
    # 6 h: τ* ≈ 170 s gets ~120 independent clusters, the minimum is then good to ~5-10 %
    rng = np.random.default_rng(15)
    n = int(6 * 3600 * FS_HZ)
    wn, rw = 0.01, 1e-4
    x = rng.normal(0, wn * np.sqrt(FS_HZ), n) + np.cumsum(rng.normal(0, rw / np.sqrt(FS_HZ), n))
    an = C.allan_noise(x, FS_HZ)
    # σ_A² = N²/τ + K² τ / 3 has its minimum at τ* = √3 N / K with σ_min = √(2 N K / √3)
    tau_star = np.sqrt(3.0) * wn / rw
    assert an.tau_min_s == pytest.approx(tau_star, rel=0.5)
    assert an.bias_instability * 0.664 == pytest.approx(np.sqrt(2 * wn * rw / np.sqrt(3.0)), rel=0.15)


def test_gauss_markov_fit():
    # Nassar (2003) / thesis: 200 correlation times of data for ~10 % (1σ); the error falls as 1/√T,
    # so 2000 τ_c gives ~3 % — tolerances are ~3σ of that with room for the fit's own bias (τ 25 %, σ 10 %)
    rng = np.random.default_rng(16)
    tau, sig, white = 2.0, 0.2, 0.2
    n = int(2000 * tau * FS_HZ)
    phi = np.exp(-1.0 / (FS_HZ * tau))
    drive = rng.normal(0.0, sig * np.sqrt(1 - phi**2), n)
    gm = lfilter([1.0], [1.0, -phi], drive, zi=[phi * rng.normal(0, sig)])[0]
    fit = C.fit_gauss_markov(gm + rng.normal(0.0, white, n), FS_HZ)
    assert fit.tau_s == pytest.approx(tau, rel=0.25)
    assert fit.sigma == pytest.approx(sig, rel=0.10)
    assert fit.q == pytest.approx(2 * fit.sigma**2 * fit.beta_per_s)
    assert fit.level >= 1


def test_hold_static_replaces_the_period_by_its_mean():
    rng = np.random.default_rng(21)
    imu = _static_imu(rng, 1000, 0.02, -0.01, 1.0)
    t = imu[S.T].to_numpy()
    margin = 1.0
    iv = (t[200], t[700])
    held, used = C.hold_static(imu, [iv], margin)
    assert used == [[iv[0] + margin, iv[1] - margin]]
    inside = (t >= iv[0] + margin) & (t <= iv[1] - margin)
    cols = S.GYRO + S.ACC
    x, y = imu[cols].to_numpy(), held[cols].to_numpy()
    np.testing.assert_allclose(y[inside], np.broadcast_to(x[inside].mean(axis=0), y[inside].shape), atol=1e-12)
    np.testing.assert_array_equal(y[~inside], x[~inside])
    np.testing.assert_array_equal(imu[cols].to_numpy(), x)          # the input is not modified
    # the integrated rotation over the held period is the mean rate × its length: the sample noise is gone
    assert np.ptp(y[inside, 0]) == 0.0 and np.std(x[inside, 0]) > GYRO_SIGMA / 2
    # an interval shorter than twice the margin is left alone
    _, none = C.hold_static(imu, [(t[10], t[30])], margin)
    assert none == []
