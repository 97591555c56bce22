"""IMU error model: the statistics of the synthesized errors match the model's parameters; the presets fill the
filter's noise configuration consistently."""

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.config import load_config
from fgnav.constants import DEG
from fgnav.ins.noise import to_si
from fgnav.pipeline import REPO_CONFIGS
from fgnav.sim import imu as simimu
from fgnav.sim import trajectory as simtraj

RATE_HZ = 100.0
N_STATIC = 120_000  # 20 min at 100 Hz
RTOL_ALLAN = 0.06  # Allan deviation at τ = 1 s from 20 min (≈1200 averaging windows): ~3 % (1σ)
ATOL_SLOPE = 0.05
RTOL_SPREAD = 0.15  # sample std over 300 seeds: 1σ relative error 4 %


G_B = np.array([0.0, 0.0, -9.80665])  # m/s²: specific force of a level IMU at rest (FRD)


def _static_imu(n=N_STATIC, rate_hz=RATE_HZ):
    """An error-free level IMU at rest, no Earth rate (the error model is additive: subtracting this isolates
    the errors; scale factors are zero in these tests)."""
    t = np.arange(1, n + 1) / rate_hz
    return simimu.imu_frame(t, np.zeros((n, 3)), np.tile(G_B, (n, 1)))


def _allan_dev(x, rate_hz, m):
    """Overlapping Allan deviation of a rate series x (n,) at cluster size m (τ = m / rate)."""
    theta = np.concatenate([[0.0], np.cumsum(x)]) / rate_hz
    tau = m / rate_hz
    d = theta[2 * m:] - 2.0 * theta[m:-m] + theta[:-2 * m]
    return np.sqrt(np.mean(d**2) / (2.0 * tau**2))


def test_white_noise_allan_slope_and_level():
    n_g, n_a = 0.1 * DEG / 60.0, 0.05 / 60.0  # 0.1 deg/√h, 0.05 m/s/√h
    model = simimu.ImuErrorModel(name="wn", rate_hz=RATE_HZ, gyro_wn_radps_rthz=n_g, acc_wn_mps2_rthz=n_a)
    imu, _ = simimu.corrupt_imu(_static_imu(), model, 11)
    imu[S.ACC] = imu[S.ACC].to_numpy() - G_B
    taus = np.array([0.1, 1.0, 10.0])
    for cols, density in ((S.GYRO, n_g), (S.ACC, n_a)):
        for c in cols:
            x = imu[c].to_numpy()
            adev = np.array([_allan_dev(x, RATE_HZ, int(tau * RATE_HZ)) for tau in taus])
            slope = np.polyfit(np.log10(taus), np.log10(adev), 1)[0]
            assert slope == pytest.approx(-0.5, abs=ATOL_SLOPE)
            # white noise of density N: σ_A(τ) = N / √τ (IEEE Std 952), so σ_A(1 s) = N
            assert adev[1] == pytest.approx(density, rel=RTOL_ALLAN)


def test_gauss_markov_bias_variance_and_correlation_time():
    sigma, tau = 0.01, 5.0
    model = simimu.ImuErrorModel(name="gm", rate_hz=RATE_HZ, gyro_bias_instability_radps=sigma, bias_tau_s=tau)
    imu, _ = simimu.corrupt_imu(_static_imu(), model, 12)
    lag = int(tau * RATE_HZ)
    for c in S.GYRO:
        b = imu[c].to_numpy()
        # 1200 s / 5 s = 240 correlation times: std to ~5 %, lag-τ autocorrelation e^-1 to ~0.07
        assert np.std(b) == pytest.approx(sigma, rel=0.15)
        rho = np.corrcoef(b[:-lag], b[lag:])[0, 1]
        assert rho == pytest.approx(np.exp(-1.0), abs=0.12)
    assert np.all(imu[S.ACC].to_numpy() == G_B)


def test_turn_on_bias_and_scale_factor_spread_over_seeds():
    on_g, on_a = np.array([1e-3, 2e-3, 3e-3]), 0.05
    mean_a = np.array([0.6, -0.4, 0.05])
    sf_g = 0.01
    model = simimu.ImuErrorModel(name="on", rate_hz=RATE_HZ, gyro_turn_on_sigma_radps=tuple(on_g),
                                 acc_turn_on_sigma_mps2=on_a, acc_turn_on_mean_mps2=tuple(mean_a),
                                 gyro_sf_sigma=sf_g)
    w = np.array([0.3, -0.2, 0.5])  # constant true rate, so the scale factor shows as a bias of s·ω
    base = simimu.imu_frame(np.arange(1, 11) / RATE_HZ, np.tile(w, (10, 1)), np.tile(G_B, (10, 1)))
    bias_g, bias_a, sfs = [], [], []
    for seed in range(300):
        imu, info = simimu.corrupt_imu(base, model, seed)
        A = info["gyro_error_matrix"]
        sfs.append(np.diag(A) - 1.0)
        bias_g.append(imu[S.GYRO].to_numpy()[0] - w @ A.T)
        bias_a.append(imu[S.ACC].to_numpy()[0] - G_B)
    bias_g, bias_a, sfs = np.array(bias_g), np.array(bias_a), np.array(sfs)
    np.testing.assert_allclose(bias_g.std(axis=0), on_g, rtol=RTOL_SPREAD)
    np.testing.assert_allclose(bias_a.std(axis=0), on_a, rtol=RTOL_SPREAD)
    np.testing.assert_allclose(bias_a.mean(axis=0), mean_a, atol=4 * on_a / np.sqrt(300))
    np.testing.assert_allclose(sfs.std(axis=0), sf_g, rtol=RTOL_SPREAD)
    # the same seed gives the same draw
    a, _ = simimu.corrupt_imu(base, model, 7)
    b, _ = simimu.corrupt_imu(base, model, 7)
    pd.testing.assert_frame_equal(a, b)


def test_increment_quantization_carries_the_residual():
    lsb = 2.0**-19
    model = simimu.ImuErrorModel(name="q", rate_hz=RATE_HZ, gyro_quant_rad=lsb)
    rng = np.random.default_rng(5)
    w = 0.01 + 1e-3 * rng.standard_normal((5000, 3))
    base = simimu.imu_frame(np.arange(1, 5001) / RATE_HZ, w, np.tile(G_B, (5000, 1)))
    imu, _ = simimu.corrupt_imu(base, model, 1)
    inc = imu[S.GYRO].to_numpy() / RATE_HZ
    np.testing.assert_allclose(inc / lsb, np.round(inc / lsb), atol=1e-6)  # whole LSBs
    drift = np.cumsum(inc, axis=0) - np.cumsum(w / RATE_HZ, axis=0)
    assert np.max(np.abs(drift)) <= 0.5 * lsb + 1e-12  # the running sum never drifts by more than half an LSB


def test_phone_time_base_jitter_stamps_and_drops():
    model = simimu.MOTOX.replace(drop_probability=0.01)
    traj = simtraj.from_segments([simtraj.Stop(200.0)], (51.0 * DEG, -114.0 * DEG, 1100.0))
    with pytest.warns(S.InputWarning, match="gap"):  # dropped samples are gaps for the schema check
        imu, info = simimu.simulate_imu(traj, model, 3)
    t = imu[S.T].to_numpy()
    n_expected = 200.0 / 0.0392
    assert np.all(np.diff(t) > 0)
    assert info["dropped_samples"] == pytest.approx(0.01 * n_expected, abs=4 * np.sqrt(0.01 * n_expected))
    d = np.diff(t)
    single = d[d < 1.5 * 0.0392]
    assert np.median(single) == pytest.approx(0.0392, abs=5e-4)
    # interval std: jitter of both ends plus stamp noise of both ends, √2·√(σ_j² + σ_s²)
    expect = np.sqrt(2.0 * (model.dt_jitter_s**2 + model.stamp_noise_s**2))
    assert np.std(single) == pytest.approx(expect, rel=0.1)


@pytest.mark.parametrize("name", sorted(simimu.GRADES))
def test_preset_noise_config_round_trips_to_the_model(name):
    model = simimu.grade(name)
    si = to_si(model.to_noise_config())
    if model.gyro_wn_radps_rthz > 0:
        assert si.gyro_wn_radps_rthz == pytest.approx(model.gyro_wn_radps_rthz, rel=1e-12)
        assert si.acc_wn_mps2_rthz == pytest.approx(model.acc_wn_mps2_rthz, rel=1e-12)
        assert si.gyro_bias_sigma_radps == pytest.approx(model.gyro_bias_instability_radps, rel=1e-12)
        assert si.bias_tau_s == model.bias_tau_s
    assert model.source


def test_presets_carry_the_thesis_figures():
    ln = simimu.LN200.to_noise_config()
    assert (ln.gyro_arw_deg_rthr, ln.gyro_turn_on_sigma_deg_per_h, ln.acc_turn_on_sigma_mg) == (0.07, 1.0, 0.3)
    assert (ln.gyro_sf_sigma_ppm, ln.acc_sf_sigma_ppm) == pytest.approx((100.0, 300.0))
    m = simimu.MOTOX
    assert 1.0 / m.rate_hz == pytest.approx(0.0392)
    # thesis Table 6-2 open sky, phone frame (x right, y forward, z up) -> FRD (y, x, -z)
    np.testing.assert_allclose(m.acc_turn_on_mean_mps2, [-0.383, 0.617, -0.057])
    np.testing.assert_allclose(m.gyro_turn_on_mean_radps, [0.072, 0.016, -0.010])
    with pytest.raises(ValueError, match="unknown IMU grade"):
        simimu.grade("adis")


@pytest.mark.parametrize("config, grade", [("sim-noise-free", "perfect"), ("nagoya-ln200", "ln200"),
                                           ("nagoya-motox", "motox"), ("hguide-motox", "motox")])
def test_benchmark_configs_use_the_preset_model(config, grade):
    cfg = load_config(REPO_CONFIGS / f"{config}.toml")
    assert cfg.dataset.options.get("imu_grade") == grade
    expect = simimu.grade(grade).to_noise_config()
    for field in ("gyro_arw_deg_rthr", "acc_vrw_mps_rthr", "gyro_bias_sigma_deg_per_h", "acc_bias_sigma_mg",
                  "bias_tau_s", "gyro_turn_on_sigma_deg_per_h", "acc_turn_on_sigma_mg", "gyro_sf_sigma_ppm",
                  "acc_sf_sigma_ppm", "rate_hz"):
        assert getattr(cfg.imu, field) == pytest.approx(getattr(expect, field), rel=1e-4), field
