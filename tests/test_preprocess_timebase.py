"""Time base: Δt regularisation (thesis constant Δt and robust fit), dropped samples, IMU-GNSS clock offset."""

import numpy as np
import pandas as pd
import pytest
from scipy.integrate import cumulative_trapezoid

from fgnav import schema as S
from fgnav.frames import ecef_to_lla, ned_to_ecef
from fgnav.preprocess import timebase as T

FS_HZ = 25.5
JITTER_S = 0.003
RATE_ERROR = 2e-4  # phone sampling clock runs 200 ppm slow
N = 6000
N_DROP = 30


def _imu_from_stamps(t, rng):
    data = {S.T: t}
    for j, c in enumerate(S.GYRO + S.ACC):
        data[c] = np.sin(0.1 * t + j) + 0.01 * rng.normal(size=t.size)
    return pd.DataFrame(data)


def _jittered(seed, drops=True):
    rng = np.random.default_rng(seed)
    dt = (1.0 / FS_HZ) * (1.0 + RATE_ERROR)
    idx = np.arange(N)
    drop = np.sort(rng.choice(np.arange(10, N - 10), N_DROP, replace=False)) if drops else np.zeros(0, int)
    keep = np.setdiff1d(idx, drop)
    t = 500.0 + dt * keep + rng.normal(0.0, JITTER_S, keep.size)
    return _imu_from_stamps(t, rng), dt, drop


def test_fit_recovers_interval_drops_and_jitter():
    imu, dt, drop = _jittered(0)
    out, rep = T.regularize_imu(imu, method="fit")
    # LS slope sigma ≈ jitter · sqrt(12) / (N^1.5 dt) ≈ 4e-9 s here; 1e-7 s is > 20 sigma
    assert rep.dt_s == pytest.approx(dt, abs=1e-7)
    assert rep.n_dropped == N_DROP
    np.testing.assert_array_equal(np.sort(rep.drop_rows), drop)
    assert rep.n_out == N
    assert rep.jitter_rms_s == pytest.approx(JITTER_S, rel=0.05)  # chi-square with ~6000 dof: ±2 % at 3 sigma
    np.testing.assert_allclose(np.diff(out[S.T].to_numpy()), rep.dt_s, rtol=1e-9)
    S.validate_imu(out, report_gaps=False)


def test_thesis_constant_dt_vs_fit():
    imu, dt, _ = _jittered(1, drops=False)
    _, rep = T.regularize_imu(imu, method="constant")
    assert rep.method == "constant" and rep.wavelet_level >= 1
    # without drops, the mean of the denoised Δt is the true interval within a few jitter/N
    assert rep.dt_s == pytest.approx(dt, abs=10 * JITTER_S / N)
    # with drops, the constant-Δt approach is biased by the drop fraction; the fit is not
    imu_d, dt_d, _ = _jittered(2)
    _, rep_c = T.regularize_imu(imu_d, method="constant")
    _, rep_f = T.regularize_imu(imu_d, method="fit")
    assert rep_c.dt_s - dt_d == pytest.approx(dt_d * N_DROP / (N - N_DROP - 1), rel=0.1)
    assert abs(rep_f.dt_s - dt_d) < 1e-3 * abs(rep_c.dt_s - dt_d)


def test_robust_line_ignores_outliers():
    rng = np.random.default_rng(3)
    x = np.arange(1000.0)
    y = 2.0 + 0.5 * x + rng.normal(0, 0.01, x.size)
    y[::50] += 5.0
    a, b, _ = T.robust_line(x, y)
    assert a == pytest.approx(2.0, abs=0.01)
    assert b == pytest.approx(0.5, abs=1e-4)


def test_resample_preserves_increments():
    rng = np.random.default_rng(4)
    t = np.cumsum(rng.uniform(0.03, 0.05, 3000))
    imu = _imu_from_stamps(t, rng)
    t_new = np.arange(t[0], t[-1], 0.04)
    out = T.resample_imu(imu, t_new)
    # exact integral of the piecewise-constant rate (row k holds the rate on (t[k-1], t[k]]) over the new span
    overlap = np.clip(np.minimum(t[1:], t_new[-1]) - np.maximum(t[:-1], t_new[0]), 0.0, None)
    for c in S.GYRO + S.ACC:
        expected = np.sum(imu[c].to_numpy()[1:] * overlap)
        total_out = np.sum(out[c].to_numpy()[1:] * np.diff(t_new))
        assert total_out == pytest.approx(expected, abs=1e-9)


def _turning_drive(seed, imu_late_s):
    rng = np.random.default_rng(seed)
    fs = 25.0
    tt = np.arange(0.0, 600.0, 1.0 / fs)
    yaw_rate = 0.2 * np.sin(2 * np.pi * tt / 40.0) * np.sin(2 * np.pi * tt / 97.0)
    yaw = np.cumsum(yaw_rate) / fs
    speed = 10.0 + 2.0 * np.sin(2 * np.pi * tt / 60.0)
    acc_fwd = np.gradient(speed, tt)
    acc_lat = speed * yaw_rate
    imu = pd.DataFrame({S.T: tt + imu_late_s,
                        "gyro_x_radps": rng.normal(0, 0.01, tt.size), "gyro_y_radps": rng.normal(0, 0.01, tt.size),
                        "gyro_z_radps": yaw_rate + rng.normal(0, 0.02, tt.size),
                        "acc_x_mps2": acc_fwd + rng.normal(0, 0.05, tt.size),
                        "acc_y_mps2": acc_lat + rng.normal(0, 0.05, tt.size),
                        "acc_z_mps2": -9.8 + rng.normal(0, 0.05, tt.size)})
    tg = np.arange(5.0, 595.0, 1.0)
    yg, sg = np.interp(tg, tt, yaw), np.interp(tg, tt, speed)
    pos_n = cumulative_trapezoid(speed * np.cos(yaw), tt, initial=0.0)
    pos_e = cumulative_trapezoid(speed * np.sin(yaw), tt, initial=0.0)
    ned = np.column_stack([np.interp(tg, tt, pos_n), np.interp(tg, tt, pos_e), np.zeros(tg.size)])
    lat, lon, h = ecef_to_lla(ned_to_ecef(ned, (0.7, -1.8, 1000.0)))
    gnss = pd.DataFrame({S.T: tg, S.LAT: np.rad2deg(lat), S.LON: np.rad2deg(lon), S.H: h, "sigma_north_m": 1.0, "sigma_east_m": 1.0,
                         "sigma_up_m": 1.0, "vel_north_mps": sg * np.cos(yg) + rng.normal(0, 0.05, tg.size),
                         "vel_east_mps": sg * np.sin(yg) + rng.normal(0, 0.05, tg.size), "vel_up_mps": 0.0})
    return imu, gnss


@pytest.mark.parametrize("signal, atol_s", [("turn_rate", 0.010), ("acc_h", 0.030)])
def test_clock_offset_recovered(signal, atol_s):
    # 10 ms at 10 m/s is 10 cm of along-track error; acc_h correlates a weaker, noisier signal
    late = 0.137
    imu, gnss = _turning_drive(5, late)
    est = T.estimate_clock_offset(imu, gnss, signal=signal)
    assert est.offset_s == pytest.approx(-late, abs=atol_s)
    assert est.correlation > 0.8
    with pytest.raises(ValueError, match="signal must be"):
        T.estimate_clock_offset(imu, gnss, signal="speed")


def test_clock_offset_from_positions_only():
    # course from differenced 1 Hz positions: central differences of a curved path, 20 ms tolerance
    late = -0.08
    imu, gnss = _turning_drive(6, late)
    est = T.estimate_clock_offset(imu, gnss.drop(columns=S.VEL), use_velocity=False)
    assert est.offset_s == pytest.approx(-late, abs=0.020)
