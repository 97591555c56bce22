"""Preprocessing figures on the real rtklib_car drive (100 Hz MEMS IMU + 4 Hz RTK): prints, asserts nothing.

- IMU–GNSS clock offset by cross-correlation, with the IMU read WITHOUT the README's logging delay: the
  estimate should come out near the README's -0.125 s.
- time-base regularisation (jitter, drops), static periods, turn-on biases, 1-s / Allan noise densities of the
  first static period vs the upstream figures (gyro 0.0038 deg/s/√Hz, accel 70 µg/√Hz).
- wavelet level choices per IMU axis (spectrum rule) and the Δt series (std rule).
- phone-style velocities: the RTK fixes degraded to phone fixes (hacc = 3 m noise, 1 Hz), velocity via the thesis's
  course made good × speed, compared with the RTK velocity.

Run: ``python bench/bench_preprocess.py`` (reads ``data/rtklib_car``).
"""

from __future__ import annotations

import sys
import time

import numpy as np

from fgnav import schema as S
from fgnav.constants import DEG
from fgnav.datasets import data_dir
from fgnav.io import rtklib_car
from fgnav.preprocess import phone_gnss, static_calibration, timebase, wavelet


def main() -> int:
    folder = data_dir() / "rtklib_car"
    if not folder.is_dir():
        print(f"skip: {folder} not found")
        return 0
    t0 = time.perf_counter()
    imu = rtklib_car.read_rtklib_car_imu(folder / rtklib_car.IMU_FILE, time_offset_s=0.0)
    gnss = rtklib_car.read_rtklib_car_gnss(folder / "gnss_1934_sf.pos")
    print(f"rtklib_car: {len(imu)} IMU rows, {len(gnss)} GNSS epochs (read {time.perf_counter() - t0:.1f} s)")

    for sig in ("turn_rate", "acc_h"):
        for use_vel in (True, False):
            t1 = time.perf_counter()
            est = timebase.estimate_clock_offset(imu, gnss, signal=sig, use_velocity=use_vel)
            print(f"clock offset [{sig:9s}, GNSS {'velocity' if use_vel else 'positions'}]: {est.offset_s:+.4f} s "
                  f"(README: -0.125 s), peak correlation {est.correlation:.3f}, {est.n_samples} epochs, "
                  f"{time.perf_counter() - t1:.1f} s")

    _, rep = timebase.regularize_imu(imu)
    print(f"time base (fit): dt {rep.dt_s * 1e3:.4f} ms, jitter RMS {rep.jitter_rms_s * 1e3:.3f} ms, max "
          f"{rep.jitter_max_s * 1e3:.3f} ms, dropped {rep.n_dropped}, duplicates {rep.n_duplicate}")
    dt_c, lvl = timebase.constant_dt(imu[S.T].to_numpy())
    print(f"time base (thesis constant): dt {dt_c * 1e3:.4f} ms at wavelet level {lvl}")

    det = static_calibration.detect_static(imu, gnss=gnss)
    print(f"static periods: {len(det.intervals)}, total {sum(b - a for a, b in det.intervals):.1f} s; first "
          f"{det.intervals[0] if det.intervals else None}; thresholds gyro {det.gyro_std_threshold_radps:.4f} rad/s, "
          f"accel {det.acc_std_threshold_mps2:.4f} m/s²")
    if det.intervals:
        a, b = max(det.intervals, key=lambda ab: ab[1] - ab[0])
        lat = float(gnss[S.LAT].iloc[0]) * DEG
        h = float(gnss[S.H].iloc[0])
        bias = static_calibration.turn_on_biases(imu, lat, h, interval=(a, b))
        print(f"longest static {a:.1f}..{b:.1f} s ({b - a:.1f} s): acc bias along g {np.round(bias.acc_bias_mps2, 4)} "
              f"m/s², gyro bias {np.round(bias.gyro_bias_radps / DEG * 3600, 1)} deg/h, "
              f"roll {bias.roll_rad / DEG:.2f} pitch {bias.pitch_rad / DEG:.2f} deg")
        sel = (imu[S.T] >= a) & (imu[S.T] <= b)
        fs = 1.0 / rep.dt_s
        nd_g = static_calibration.noise_density_1s(imu.loc[sel, S.GYRO].to_numpy(), fs)
        nd_a = static_calibration.noise_density_1s(imu.loc[sel, S.ACC].to_numpy(), fs)
        print(f"1-s variance densities: gyro {np.round(nd_g.density / DEG, 5)} deg/s/√Hz (upstream 0.0038), "
              f"accel {np.round(nd_a.density / 9.80665e-6, 1)} µg/√Hz (upstream 70)")
        an = [static_calibration.allan_noise(imu.loc[sel, c].to_numpy(), fs) for c in S.GYRO + S.ACC]
        print("Allan white densities: gyro " + " ".join(f"{x.white_density / DEG:.5f}" for x in an[:3])
              + " deg/s/√Hz; accel " + " ".join(f"{x.white_density / 9.80665e-6:.1f}" for x in an[3:])
              + " µg/√Hz; slopes " + " ".join(f"{x.white_slope:+.2f}" for x in an))

    fs = 1.0 / rep.dt_s
    for c in S.GYRO + S.ACC:
        ch = wavelet.select_level_spectrum(imu[c].to_numpy(), fs)
        print(f"wavelet {c:13s}: threshold {ch.threshold_hz:6.3f} Hz -> level {ch.level} "
              f"(band edge {ch.cutoff_hz:.3f} Hz)")
    ch = wavelet.select_level_std(np.diff(imu[S.T].to_numpy()), fs)
    print(f"wavelet dt series: std-rule level {ch.level}")

    rng = np.random.default_rng(0)
    g1 = gnss.iloc[::4].reset_index(drop=True)
    hacc = 3.0
    lat0 = float(g1[S.LAT].iloc[0]) * DEG
    noise_n = rng.normal(0, hacc / phone_gnss.R68_PER_SIGMA, len(g1))
    noise_e = rng.normal(0, hacc / phone_gnss.R68_PER_SIGMA, len(g1))
    fixes = g1[[S.T, S.LAT, S.LON, S.H]].copy()
    fixes[S.LAT] += noise_n / 6.36e6 / DEG
    fixes[S.LON] += noise_e / (6.39e6 * np.cos(lat0)) / DEG
    fixes[S.HACC] = hacc
    fixes[S.SPEED] = np.hypot(g1[S.VEL[0]], g1[S.VEL[1]]).to_numpy()
    out, prep = phone_gnss.phone_fixes_to_gnss(fixes, course="made_good")
    moving = fixes[S.SPEED].to_numpy() > 2.0
    err = np.hypot(out[S.VEL[0]] - g1[S.VEL[0]], out[S.VEL[1]] - g1[S.VEL[1]]).to_numpy()[moving]
    sig = np.hypot(out[S.VEL_SIGMA[0]], out[S.VEL_SIGMA[1]]).to_numpy()[moving]
    print(f"phone-style velocity (3 m fixes, 1 Hz, speed > 2 m/s): horizontal error RMS {np.sqrt(np.mean(err**2)):.2f}"
          f" m/s, median sigma {np.median(sig):.2f} m/s, RMS(err/sigma) {np.sqrt(np.mean((err / sig) ** 2)):.2f}")
    print(f"total {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
