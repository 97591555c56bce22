"""prepare(dataset, cfg): every [preprocess] step on synthetic phone data with known content."""

from __future__ import annotations

import warnings
from dataclasses import replace

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.config import Config
from fgnav.config.preprocess import (ClockConfig, DenoiseConfig, MagnetometerConfig, PhoneGnssConfig,
                                     PreprocessConfig, StaticConfig)
from fgnav.constants import DEG, OMEGA_IE_RADPS
from fgnav.preprocess.apply import prepare
from fgnav.preprocess.wavelet import CausalWaveletFilter
from fgnav.sim import imu as simimu

from phone_synth import (DECLINATION_DEG, FIELD_UT, HARD_IRON_UT, INCLINATION_DEG, add_magnetometer, phone_sim,
                         truth_attitude_at)

MOTOX = simimu.MOTOX
#: a Gaussian estimate is accepted within this many standard deviations
N_SIGMA = 4.0
#: the sim drive starts with this standstill [s] (fgnav.sim.trajectory.car_drive)
STANDSTILL_S = 120.0
#: an IMU–GNSS clock offset put into the data [s] (IMU stamps late) and the accepted estimation error [s]
#: (a quarter of it: the horizontal-acceleration correlation at 1 Hz fixes resolves a few hundredths)
CLOCK_SHIFT_S = 0.2
ATOL_CLOCK_S = 0.05


def _cfg(**sections) -> Config:
    return Config(preprocess=PreprocessConfig(**sections))


@pytest.fixture(scope="module")
def sim():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return phone_sim()


def test_all_steps_off_by_default_return_the_input(sim):
    out, info = prepare(sim, Config())
    assert out is sim
    assert info == {}


def test_prepare_does_not_modify_its_input_and_is_not_applied_twice(sim):
    imu0, gnss0 = sim.imu.copy(), sim.gnss.copy()
    cfg = _cfg(phone_gnss=PhoneGnssConfig(derive_velocity=True),
               static=StaticConfig(seed_biases=True, gnss_speed_mps=0.5))
    out, info = prepare(sim, cfg)
    assert sim.imu.equals(imu0) and sim.gnss.equals(gnss0)
    assert "preprocess" not in sim.meta and out.meta["preprocess"] is info
    again, info2 = prepare(out, cfg)
    assert again is out and info2 is info


def test_static_seeding_recovers_the_turn_on_gyro_bias(sim):
    cfg = _cfg(phone_gnss=PhoneGnssConfig(derive_velocity=True),
               static=StaticConfig(seed_biases=True, gnss_speed_mps=0.5))
    out, info = prepare(sim, cfg)
    st = info["static"]
    assert st["applied"]
    t0 = float(sim.imu[S.T].iloc[0])
    assert st["period_s"][1] - t0 <= STANDSTILL_S + cfg.preprocess.static.window_s
    n = st["n_samples"]
    fs = sim.imu_rate_hz
    # sigma of the static mean of white noise (N √fs per sample) and the in-run Gauss-Markov bias present at start
    sig = np.hypot(MOTOX.gyro_wn_radps_rthz * np.sqrt(fs) / np.sqrt(n), MOTOX.gyro_bias_instability_radps)
    lat = float(sim.gnss[S.LAT].iloc[0]) * DEG
    tol = N_SIGMA * sig + OMEGA_IE_RADPS * np.cos(lat)  # + the north Earth rate, unobservable without heading
    true_bg = np.asarray(sim.meta["imu_errors"]["gyro_turn_on"])
    np.testing.assert_allclose(st["gyro_bias_radps"], true_bg, atol=tol)
    # the bias is removed from every row: the static mean of the prepared gyro is only what is left
    t = out.imu[S.T].to_numpy()
    sel = (t >= st["period_s"][0]) & (t <= st["period_s"][1])
    assert np.all(np.abs(out.imu.loc[sel, S.GYRO].to_numpy().mean(axis=0)) < tol)
    # white-noise density from the static data matches the grade's (1-s variance method), 10 % (n ≈ 3000)
    np.testing.assert_allclose(np.asarray(st["gyro_white_deg_rthr"]) * DEG / 60.0, MOTOX.gyro_wn_radps_rthz,
                               rtol=0.1)


def test_phone_velocity_from_speed_and_course(sim):
    assert S.VEL[0] not in sim.gnss.columns
    out, info = prepare(sim, _cfg(phone_gnss=PhoneGnssConfig(derive_velocity=True, pos_sigma="isotropic")))
    assert info["phone_gnss"]["applied"]
    g = out.gnss
    assert np.all(np.isfinite(g[S.VEL + S.VEL_SIGMA].to_numpy()))
    assert np.all(g[S.VEL[2]] == 0.0)
    # isotropic position sigma = 68 % radius / 1.5096
    np.testing.assert_allclose(g[S.POS_SIGMA[0]], sim.gnss[S.HACC] / 1.5096, rtol=1e-3)
    tt = sim.truth[S.T].to_numpy()
    tg = g[S.T].to_numpy()
    v_true = np.column_stack([np.interp(tg, tt, sim.truth[c].to_numpy()) for c in S.VEL[:2]])
    fast = np.hypot(v_true[:, 0], v_true[:, 1]) > 2.0
    err = g[S.VEL[:2]].to_numpy()[fast] - v_true[fast]
    sig = g[S.VEL_SIGMA[:2]].to_numpy()[fast]
    # the propagated sigmas are not overconfident: normalised RMS error below 1 + a 4-sigma sampling margin
    nrms = np.sqrt(np.mean((err / sig) ** 2))
    assert nrms < 1.0 + N_SIGMA / np.sqrt(err.size)


def test_phone_velocity_not_derived_when_fixes_have_one(sim):
    with_vel, _ = prepare(sim, _cfg(phone_gnss=PhoneGnssConfig(derive_velocity=True)))
    again, info = prepare(replace(with_vel, meta={}), _cfg(phone_gnss=PhoneGnssConfig(derive_velocity=True)))
    assert not info["phone_gnss"]["applied"]
    assert again.gnss[S.VEL].equals(with_vel.gnss[S.VEL])


@pytest.mark.parametrize("mode", ["estimate", "correct"])
def test_clock_offset_estimated_and_corrected(sim, mode):
    late = sim.imu.copy()
    late[S.T] = late[S.T] + CLOCK_SHIFT_S
    data = replace(sim, imu=late)
    out, info = prepare(data, _cfg(phone_gnss=PhoneGnssConfig(derive_velocity=True),
                                   clock=ClockConfig(mode=mode, signal="acc_h")))
    c = info["clock"]
    assert c["offset_s"] == pytest.approx(-CLOCK_SHIFT_S, abs=ATOL_CLOCK_S)
    assert c["applied"] == (mode == "correct")
    shift = out.imu[S.T].to_numpy() - late[S.T].to_numpy()
    np.testing.assert_allclose(shift, c["offset_s"] if mode == "correct" else 0.0, atol=1e-9)


def test_clock_correction_refused_below_the_correlation_threshold(sim):
    out, info = prepare(sim, _cfg(phone_gnss=PhoneGnssConfig(derive_velocity=True),
                                  clock=ClockConfig(mode="correct", signal="acc_h", min_correlation=1.0)))
    assert not info["clock"]["applied"] and "correlation" in info["clock"]["reason"]
    assert out.imu[S.T].equals(sim.imu[S.T])


def _white_only(sim, seed=11):
    """The sim's IMU replaced by its perfect signal plus white noise of the Moto-X densities: (data, perfect)."""
    perfect_model = simimu.grade("perfect").replace(rate_hz=MOTOX.rate_hz)
    from fgnav.sim import trajectory as simtraj  # noqa: PLC0415
    from fgnav.datasets.synthetic import SIM_ANCHOR_LLA, SIM_T0_S  # noqa: PLC0415

    traj = simtraj.car_drive((SIM_ANCHOR_LLA[0] * DEG, SIM_ANCHOR_LLA[1] * DEG, SIM_ANCHOR_LLA[2]),
                             t_start_s=SIM_T0_S, duration_s=sim.duration_s)
    perfect, _ = simimu.simulate_imu(traj, perfect_model, seed)
    rng = np.random.default_rng(seed)
    noisy = perfect.copy()
    dt = 1.0 / MOTOX.rate_hz
    n = len(perfect)
    noisy[S.GYRO] = perfect[S.GYRO].to_numpy() + rng.standard_normal((n, 3)) * MOTOX.gyro_wn_radps_rthz / np.sqrt(dt)
    noisy[S.ACC] = perfect[S.ACC].to_numpy() + rng.standard_normal((n, 3)) * MOTOX.acc_wn_mps2_rthz / np.sqrt(dt)
    return replace(sim, imu=noisy), perfect


def test_offline_denoising_reports_levels_and_keeps_the_motion(sim):
    data, perfect = _white_only(sim)
    out, info = prepare(data, _cfg(denoise=DenoiseConfig(enabled=True)))
    d = info["denoise"]
    assert set(d["levels"]) == set(S.GYRO + S.ACC) and all(lv >= 1 for lv in d["levels"].values())
    for col in S.GYRO + S.ACC:
        raw_err = np.std(data.imu[col].to_numpy() - perfect[col].to_numpy())
        den_err = np.std(out.imu[col].to_numpy() - perfect[col].to_numpy())
        assert den_err < raw_err, col
    # the yaw rate and the forward acceleration carry the motion: the approximation keeps it while the noise
    # above its band (at most 1/4 of the Nyquist band for level >= 2) is removed: error at most half the noise
    for col in ("gyro_z_radps", "acc_x_mps2"):
        if d["levels"][col] >= 2:
            raw_err = np.std(data.imu[col].to_numpy() - perfect[col].to_numpy())
            assert np.std(out.imu[col].to_numpy() - perfect[col].to_numpy()) < 0.5 * raw_err, col


def test_fixed_level_and_causal_variant_state_their_delay(sim):
    data, perfect = _white_only(sim)
    out, info = prepare(data, _cfg(denoise=DenoiseConfig(enabled=True, variant="causal", level=3)))
    d = info["denoise"]
    expect = CausalWaveletFilter(3, d["fs_hz"], 1).delay_s
    assert d["level"] == 3 and d["delay_s"] == pytest.approx(expect)
    np.testing.assert_allclose(out.imu[S.T].to_numpy(), data.imu[S.T].to_numpy() - expect, atol=1e-9)
    # after re-stamping by the delay the causal output follows the motion better than the raw samples
    t_new = out.imu[S.T].to_numpy()
    tp = perfect[S.T].to_numpy()
    warm = t_new > t_new[0] + 10.0
    for col in ("gyro_z_radps", "acc_x_mps2"):
        ref = np.interp(t_new, tp, perfect[col].to_numpy())
        raw_err = np.std(data.imu[col].to_numpy() - perfect[col].to_numpy())
        assert np.std((out.imu[col].to_numpy() - ref)[warm]) < raw_err, col


def _mag_cfg(**kw) -> Config:
    base = dict(heading=True, declination_deg=DECLINATION_DEG, expected_field_ut=FIELD_UT,
                inclination_deg=INCLINATION_DEG)
    return _cfg(phone_gnss=PhoneGnssConfig(derive_velocity=True), magnetometer=MagnetometerConfig(**{**base, **kw}))


def test_magnetic_heading_attached_when_the_magnetometer_is_good(sim):
    data = add_magnetometer(replace(sim, imu=sim.imu.copy()))
    out, info = prepare(data, _mag_cfg())
    m = info["magnetometer"]
    assert m["usable"] and m["applied"], m.get("reasons")
    # the vertical hard iron, unobservable from a drive turning about the vertical, follows from B sin I
    assert m["offset_ut"][2] == pytest.approx(HARD_IRON_UT[2], abs=0.1 * FIELD_UT)
    g = out.gnss
    ok = np.isfinite(g["heading_deg"].to_numpy())
    tg = g[S.T].to_numpy()[ok]
    err = np.angle(np.exp(1j * (g["heading_deg"].to_numpy()[ok] * DEG - truth_attitude_at(sim, tg)[:, 2]))) / DEG
    # the attached sigma covers the actual error; the declination is applied (without it the mean would be -D)
    assert np.sqrt(np.mean(err**2)) <= g["sigma_heading_deg"].to_numpy()[ok][0]
    assert abs(np.mean(err)) < DECLINATION_DEG / 4.0


def test_magnetometer_that_does_not_follow_the_turns_is_rejected(sim):
    data = add_magnetometer(replace(sim, imu=sim.imu.copy()), heading_gain=0.3)
    out, info = prepare(data, _mag_cfg())
    m = info["magnetometer"]
    assert not m["usable"] and not m["applied"]
    assert any("sensitivity" in r for r in m["reasons"])
    assert "heading_deg" not in out.gnss.columns


def test_no_magnetometer_columns_recorded(sim):
    out, info = prepare(sim, _mag_cfg())
    assert info["magnetometer"] == {"usable": False, "applied": False,
                                    "reasons": ["the IMU has no magnetometer columns"]}
    assert "heading_deg" not in out.gnss.columns
