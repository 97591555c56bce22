"""Wavelet denoising: level selection on signals of known content, motion kept, causal delay as stated."""

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.preprocess import wavelet as W

FS_PHONE_HZ = 25.5  # Moto-X "UI" rate (thesis §6.2.1)
MOTION_HZ = (0.05, 0.12, 0.2)
MOTION_AMP = (0.8, 0.5, 0.3)
NOISE_SIGMA = 0.5
#: kept white-noise variance fraction at level 5 is 2 · cutoff / fs = 1/32 → RMS reduction √32 ≈ 5.7;
#: 4 leaves room for db8's non-ideal transition band and the motion's own small distortion
MIN_RMS_REDUCTION = 4.0
#: motion amplitudes at ≤ half the level-5 band edge: db8's passband ripple is well below this
AMP_RTOL = 0.05


def _motion_signal(seed, duration_s=600.0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(duration_s * FS_PHONE_HZ)) / FS_PHONE_HZ
    clean = sum(a * np.sin(2 * np.pi * f * t + i) for i, (f, a) in enumerate(zip(MOTION_HZ, MOTION_AMP)))
    return t, clean, clean + rng.normal(0.0, NOISE_SIGMA, t.size)


def test_thesis_threshold_gives_lod5():
    # thesis: 0.5 Hz threshold at 25.5 Hz -> LOD 5 (band edge 25.5 / 64 = 0.398 Hz <= 0.5 Hz < 25.5 / 32)
    _, _, x = _motion_signal(0)
    choice = W.select_level_spectrum(x, FS_PHONE_HZ, threshold_hz=0.5)
    assert choice.level == 5
    assert choice.threshold_source == "given"
    assert choice.cutoff_hz == pytest.approx(FS_PHONE_HZ / 64)


def test_auto_level_keeps_motion_and_removes_noise():
    t, clean, x = _motion_signal(1)
    res = W.denoise(x, FS_PHONE_HZ)
    # motion ends at 0.2 Hz: the deepest dyadic band still reaching it is level 5 (0.398 Hz >= 0.2 > 0.199 Hz)
    assert res.choice.level == 5
    assert res.choice.threshold_source == "auto"
    assert max(MOTION_HZ) <= res.choice.threshold_hz <= W.cutoff_hz(5, FS_PHONE_HZ)
    rms_raw = np.sqrt(np.mean((x - clean) ** 2))
    rms_den = np.sqrt(np.mean((res.signal - clean) ** 2))
    assert rms_raw / rms_den >= MIN_RMS_REDUCTION
    basis = np.column_stack([np.sin(2 * np.pi * f * t + i) for i, f in enumerate(MOTION_HZ)]
                            + [np.cos(2 * np.pi * f * t + i) for i, f in enumerate(MOTION_HZ)])
    coef = np.linalg.lstsq(basis, res.signal, rcond=None)[0]
    amp = np.hypot(coef[:3], coef[3:])
    np.testing.assert_allclose(amp, MOTION_AMP, rtol=AMP_RTOL)


def test_std_rule_levels_off_where_noise_is_gone():
    # slow sinusoid (variance A²/2 = 0.5) + white noise σ² = 0.6: at level L the approximation keeps ≈ σ²/2^L
    # of the noise, so std_L = sqrt(0.5 + 0.6/2^L). One more level lowers the std by < 5 % once
    # sqrt((1 + x/2)/(1 + x)) >= 0.95, x = noise/signal variance ratio <= 0.242: x(L=2) = 0.3, x(L=3) = 0.15
    rng = np.random.default_rng(2)
    fs = 25.0
    t = np.arange(40000) / fs
    x = np.sin(2 * np.pi * 0.05 * t) + rng.normal(0.0, np.sqrt(0.6), t.size)
    choice = W.select_level_std(x, fs)
    assert choice.level == 3
    assert choice.method == "std"
    assert np.all(np.diff(choice.std_by_level[:3]) < 0)


def test_rule_variants_and_errors():
    _, _, x = _motion_signal(3)
    # a threshold between dyadic edges: thesis rule goes below it, keep_motion stays above
    thesis = W.select_level_spectrum(x, FS_PHONE_HZ, threshold_hz=0.3, rule="thesis")
    keep = W.select_level_spectrum(x, FS_PHONE_HZ, threshold_hz=0.3, rule="keep_motion")
    assert thesis.cutoff_hz <= 0.3 < keep.cutoff_hz
    assert keep.level == thesis.level - 1
    with pytest.raises(ValueError, match="rule must be"):
        W.select_level_spectrum(x, FS_PHONE_HZ, threshold_hz=0.3, rule="bogus")
    with pytest.raises(ValueError, match="kind must be"):
        W.denoise(x, FS_PHONE_HZ, kind="dynamic")


def test_denoise_frame_reports_levels_per_column():
    t, clean, x = _motion_signal(4, duration_s=200.0)
    df = pd.DataFrame({S.T: t, "acc_x_mps2": x, "acc_y_mps2": clean})
    out, choices = W.denoise_frame(df, ["acc_x_mps2", "acc_y_mps2"], levels={"acc_y_mps2": 2})
    assert choices["acc_x_mps2"].method == "spectrum"
    assert choices["acc_y_mps2"].level == 2 and choices["acc_y_mps2"].method == "fixed"
    assert out.shape == df.shape
    np.testing.assert_array_equal(out[S.T].to_numpy(), t)


@pytest.mark.parametrize("phase", ["minimum", "linear"])
def test_causal_filter_delay_matches_statement(phase):
    fs = FS_PHONE_HZ
    level = 5
    filt = W.CausalWaveletFilter(level, fs, phase=phase)
    n_warm = filt.taps.size
    t = np.arange(n_warm + 3000) / fs
    ramp = 0.3 * t
    y = np.concatenate([filt.process(ramp[:700]), filt.process(ramp[700:])])  # chunked = streaming
    # unit-DC-gain FIR on a ramp: y = x(t - delay) exactly after the warm-up
    np.testing.assert_allclose(y[n_warm:], 0.3 * (t[n_warm:] - filt.delay_s), atol=1e-9)
    if phase == "linear":
        assert filt.delay_samples == pytest.approx((filt.taps.size - 1) / 2)
    # a slow sinusoid well inside the passband comes out delayed by the stated delay (±1.5 samples)
    filt.reset()
    s = np.sin(2 * np.pi * 0.05 * t)
    ys = filt.process(s)
    lags = np.arange(0, int(2 * filt.delay_samples) + 5)
    err = [np.mean((ys[n_warm + k:] - s[n_warm: s.size - k]) ** 2) for k in lags]
    assert abs(lags[int(np.argmin(err))] - filt.delay_samples) <= 1.5


def test_causal_filter_is_causal():
    rng = np.random.default_rng(5)
    x = rng.normal(size=2000)
    x2 = x.copy()
    x2[1500:] += 10.0
    f1, f2 = W.CausalWaveletFilter(4, 25.0), W.CausalWaveletFilter(4, 25.0)
    np.testing.assert_array_equal(f1.process(x)[:1500], f2.process(x2)[:1500])


def test_threshold_ignores_vibration_peak_and_falls_back_to_motion_bandwidth():
    t, clean, x = _motion_signal(6)
    vib = 2.0 * np.sin(2 * np.pi * 9.0 * t)  # engine-like narrow-band vibration, far above the motion
    thr = W.motion_threshold_hz(x + vib, FS_PHONE_HZ)
    assert max(MOTION_HZ) <= thr <= W.cutoff_hz(5, FS_PHONE_HZ)
    assert W.select_level_spectrum(x + vib, FS_PHONE_HZ).level == 5
    # pure noise: nothing stands out, the vehicle-dynamics bound is returned (cuts no possible motion)
    rng = np.random.default_rng(7)
    noise = rng.normal(size=t.size)
    assert W.motion_threshold_hz(noise, FS_PHONE_HZ) == pytest.approx(min(W.MAX_MOTION_HZ, FS_PHONE_HZ / 4))
