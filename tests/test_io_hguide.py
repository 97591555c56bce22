"""HGuide n380 reader on the real onavdata 0.2.5 drives: clock map, frames, rates and GNSS checked by physics.

Data: the zipped CSVs inside the installed ``onavdata`` package (read in place). The reference is the n380's
own INS solution (sigmas ≈ 0.02 deg roll/pitch, 0.15 deg heading, 0.4 m position).
"""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pandas as pd
import pytest

from fgnav import schema as S
from fgnav.frames import lla_to_ned, normal_gravity
from fgnav.io import hguide
from fgnav.io.common import gps_seconds
from fgnav.rotations import euler_to_R

onavdata = pytest.importorskip("onavdata")

CLOCK_RESIDUAL_MAX_S = 1e-4          # 0.1 ms: system clock vs GPS time after the straight-line fit
F_HORIZ_ATOL_MPS2 = 0.015            # ≈ 0.09 deg of tilt: measured vs truth-attitude-predicted gravity
F_VERT_ATOL_MPS2 = 0.04              # 4 mg accelerometer bias/scale on the vertical axis
GRAVITY_ATOL_MPS2 = 0.04             # |f| at rest vs normal gravity
YAW_RATE_CORR_MIN = 0.999
YAW_RATE_RMS_MAX_DEGPS = 0.1         # 1 Hz body yaw rate vs d(heading)/dt of the truth
GNSS_HORIZ_MEDIAN_MAX_M = 3.0        # antenna vs IMU-point truth (lever arm ≈ 1.5 m unknown) + SPS noise
GNSS_VEL_RMS_MAX_MPS = 0.3


def _load(drive):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", S.InputWarning)
        return hguide.read_hguide(drive)


@pytest.fixture(scope="module")
def hill():
    return _load("hill")


@pytest.fixture(scope="module")
def stoplight():
    return _load("stoplight")


def _window(df, t0, a, b):
    t = df[S.T].to_numpy()
    return df.loc[(t >= t0 + a) & (t < t0 + b)]


def test_both_drives_load_with_schemas(hill, stoplight):
    for d in (hill, stoplight):
        assert set(S.IMU_REQUIRED) <= set(d.imu.columns)
        assert set(S.GNSS_REQUIRED + S.VEL + S.VEL_SIGMA) <= set(d.gnss.columns)
        assert set(S.TRUTH_REQUIRED + S.VEL + S.ATT) <= set(d.truth.columns)
        for df in (d.imu, d.gnss, d.truth):
            assert np.all(np.diff(df[S.T].to_numpy()) > 0)
    # GPS weeks of the drives: 2021-04-27 is in week 2155, 2021-03-29 in week 2151
    assert hill.info["gps_week"] == 2155
    assert stoplight.info["gps_week"] == 2151


def test_clock_fit_residual_and_independent_pairs(hill):
    assert hill.clock.residual_max_s < CLOCK_RESIDUAL_MAX_S
    # the position file carries its own GpsTov, not used by the fit: the map must reproduce it
    raw = pd.read_csv(hguide.drive_dir("hill") / "n380-position.csv.zip", skipinitialspace=True)
    raw.columns = [c.strip() for c in raw.columns]
    ok = (raw["SystemTov"] != -1) & (raw["GpsTov"] != -1)
    t_gps = gps_seconds(hill.info["gps_week"], raw.loc[ok, "GpsTov"].to_numpy())
    err = hill.clock(raw.loc[ok, "SystemTov"].to_numpy()) - t_gps
    assert np.max(np.abs(err)) < CLOCK_RESIDUAL_MAX_S
    # t_display0_s is the GPS time of system time 0
    assert hill.t_display0_s == pytest.approx(hill.clock(0.0), abs=1e-6)


def test_imu_kept_from_power_on_and_truth_only_navigating(hill):
    t0 = hill.t_display0_s
    t_imu0 = hill.imu[S.T].iloc[0] - t0
    t_truth0 = hill.truth[S.T].iloc[0] - t0
    assert t_imu0 < 20.0                       # power-on standstill kept (system time ≈ 19.3 s)
    assert t_truth0 > t_imu0 + 15.0            # INS mode 4 only from ≈ 41 s
    assert (hill.imu["ins_mode"].iloc[:100] < hguide.INS_MODE_NAVIGATING).all()
    assert t_truth0 == pytest.approx(hill.info["t_ins_mode4_system_s"], abs=0.02)


def test_gravity_at_rest_matches_truth_attitude(hill):
    """Standstill 60-150 s system time: measured f_b = R_b_ned @ [0, 0, -γ] from the truth attitude (FRD)."""
    t0 = hill.t_display0_s
    imu = _window(hill.imu, t0, 60.0, 150.0)
    tru = _window(hill.truth, t0, 60.0, 150.0)
    assert np.hypot(tru["vel_north_mps"], tru["vel_east_mps"]).max() < 0.2     # really at rest
    f = imu[S.ACC].to_numpy().mean(axis=0)
    att = np.radians(tru[S.ATT].to_numpy().mean(axis=0))
    gamma = normal_gravity(np.radians(tru[S.LAT].mean()), tru[S.H].mean())
    f_pred = euler_to_R(*att).T @ np.array([0.0, 0.0, -gamma])
    np.testing.assert_allclose(f[:2], f_pred[:2], atol=F_HORIZ_ATOL_MPS2)
    np.testing.assert_allclose(f[2], f_pred[2], atol=F_VERT_ATOL_MPS2)
    assert np.linalg.norm(f) == pytest.approx(gamma, abs=GRAVITY_ATOL_MPS2)


def test_power_on_standstill_reads_minus_g_on_body_z(stoplight):
    imu = _window(stoplight.imu, stoplight.t_display0_s, 19.0, 35.0)
    f = imu[S.ACC].to_numpy().mean(axis=0)
    gamma = normal_gravity(np.radians(stoplight.gnss[S.LAT].iloc[0]), stoplight.gnss[S.H].iloc[0])
    assert f[2] == pytest.approx(-gamma, abs=GRAVITY_ATOL_MPS2)
    assert np.hypot(f[0], f[1]) < 0.3          # tilt < 2 deg


def test_lost_record_row_is_not_halved(hill):
    """After the one lost record the increment spans one cycle: dividing by 2 cycles would halve |f|."""
    t = hill.imu[S.T].to_numpy()
    k = np.flatnonzero(np.diff(t) > 1.5 * np.median(np.diff(t))) + 1
    assert k.size == 1
    f = np.linalg.norm(hill.imu[S.ACC].to_numpy()[k[0]])
    assert f == pytest.approx(9.81, abs=0.5)


@pytest.mark.parametrize("drive", ["hill", "stoplight"])
def test_yaw_rate_matches_truth_heading_rate(drive, hill, stoplight):
    d = hill if drive == "hill" else stoplight
    imu, tru = d.imu, d.truth
    t = imu[S.T].to_numpy()
    w = imu[S.GYRO].to_numpy()
    dt = np.diff(t, prepend=t[0])
    tt = tru[S.T].to_numpy()
    edges = np.arange(tt[0] + 1.0, tt[-1] - 1.0, 1.0)
    # 1 s means of the body rates from integrated gyro output
    wy = np.diff(np.interp(edges, t, np.cumsum(w[:, 1] * dt)))
    wz = np.diff(np.interp(edges, t, np.cumsum(w[:, 2] * dt)))
    mid = edges[:-1] + 0.5
    roll = np.interp(mid, tt, np.radians(tru["roll_deg"]))
    pitch = np.interp(mid, tt, np.radians(tru["pitch_deg"]))
    # Euler heading rate from body rates (Groves eq. 2.58, z-y-x): ψ' = (ω_y sin φ + ω_z cos φ) / cos θ
    psi_dot_gyro = (wy * np.sin(roll) + wz * np.cos(roll)) / np.cos(pitch)
    psi_dot_truth = np.diff(np.interp(edges, tt, np.unwrap(np.radians(tru["heading_deg"]))))
    assert np.degrees(np.sqrt(np.mean(psi_dot_truth**2))) > 1.0   # the drive turns
    assert np.corrcoef(psi_dot_gyro, psi_dot_truth)[0, 1] > YAW_RATE_CORR_MIN
    rms = np.degrees(np.sqrt(np.mean((psi_dot_gyro - psi_dot_truth) ** 2)))
    assert rms < YAW_RATE_RMS_MAX_DEGPS


@pytest.mark.parametrize("drive", ["hill", "stoplight"])
def test_gnss_against_truth(drive, hill, stoplight):
    d = hill if drive == "hill" else stoplight
    g, tru = d.gnss, d.truth
    tt = tru[S.T].to_numpy()
    g = g.loc[(g[S.T] > tt[0]) & (g[S.T] < tt[-1])]
    ref = (np.radians(tru[S.LAT].iloc[0]), np.radians(tru[S.LON].iloc[0]), tru[S.H].iloc[0])
    ned_g = lla_to_ned(np.radians(g[S.LAT]), np.radians(g[S.LON]), g[S.H].to_numpy(), ref)
    ned_t = lla_to_ned(np.radians(tru[S.LAT]), np.radians(tru[S.LON]), tru[S.H].to_numpy(), ref)
    ned_ti = np.column_stack([np.interp(g[S.T], tt, ned_t[:, k]) for k in range(3)])
    horiz = np.hypot(*(ned_g - ned_ti)[:, :2].T)
    assert np.median(horiz) < GNSS_HORIZ_MEDIAN_MAX_M
    for c in ("vel_north_mps", "vel_east_mps"):
        ref_v = np.interp(g[S.T], tt, tru[c])
        assert np.sqrt(np.mean((g[c] - ref_v) ** 2)) < GNSS_VEL_RMS_MAX_MPS
    # vertical velocity sign: GNSS up velocity correlates positively with the truth's
    vu = np.interp(g[S.T], tt, tru["vel_up_mps"])
    assert np.corrcoef(g["vel_up_mps"], vu)[0, 1] > 0.2


def test_truth_velocity_is_derivative_of_position(hill):
    tru = hill.truth
    tt = tru[S.T].to_numpy()
    ref = (np.radians(tru[S.LAT].iloc[0]), np.radians(tru[S.LON].iloc[0]), tru[S.H].iloc[0])
    ned = lla_to_ned(np.radians(tru[S.LAT]), np.radians(tru[S.LON]), tru[S.H].to_numpy(), ref)
    sl = slice(None, None, 100)               # 1 Hz finite differences
    v_fd = np.gradient(ned[sl], tt[sl], axis=0)
    v = tru[S.VEL].to_numpy()[sl] * np.array([1.0, 1.0, -1.0])
    assert np.sqrt(np.mean((v_fd - v) ** 2)) < 0.1


def test_outage_windows_of_issue_3_hold_gnss(hill):
    """System-time windows 189-249 s etc. contain 60 fixes each: t_display0_s makes 'system time' usable."""
    t = hill.gnss[S.T].to_numpy() - hill.t_display0_s
    for a in (189.0, 369.0, 549.0):
        assert np.count_nonzero((t >= a) & (t < a + 60.0)) == 60


def _copy_drive(tmp_path, drive="stoplight"):
    src = hguide.drive_dir(drive)
    dst = tmp_path / src.name
    dst.mkdir()
    for f in src.iterdir():
        shutil.copy(f, dst / f.name)
    shutil.copy(src.parent / "n380-meta.toml", tmp_path / "n380-meta.toml")
    return dst


def test_corrupted_imu_file_names_file_column_row(tmp_path):
    dst = _copy_drive(tmp_path)
    raw = pd.read_csv(dst / "n380-imu-nav.csv.zip", dtype=str)
    (dst / "n380-imu-nav.csv.zip").unlink()
    raw.loc[500, "DeltaTheta[1]"] = "abc"
    raw.to_csv(dst / "n380-imu-nav.csv", index=False)
    with pytest.raises(S.InputError, match=r"n380-imu-nav\.csv.*column 'DeltaTheta\[1\]'.*row 501.*non-numeric"):
        hguide.read_hguide(dst.name, root=tmp_path)


def test_truncated_gnss_file_names_file_row(tmp_path):
    dst = _copy_drive(tmp_path)
    text = pd.read_csv(dst / "n380-gnss-pvt.csv.zip", dtype=str).to_csv(index=False)
    (dst / "n380-gnss-pvt.csv.zip").unlink()
    lines = text.splitlines()
    n = len(lines)
    (dst / "n380-gnss-pvt.csv").write_text("\n".join(lines[:-1] + [lines[-1][:40]]) + "\n")
    with pytest.raises(S.InputError, match=rf"n380-gnss-pvt\.csv.*row {n - 1}"):
        hguide.read_hguide(dst.name, root=tmp_path)


def test_unknown_drive_is_an_error():
    with pytest.raises(ValueError, match="unknown HGuide drive 'mountain'"):
        hguide.drive_dir("mountain")
