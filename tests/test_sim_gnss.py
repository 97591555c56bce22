"""GNSS synthesis: antenna geometry, error statistics, phone mode, outages, and the transplant of the real
Nagoya urban errors (which must reproduce the Nagoya statistics)."""

import numpy as np
import pytest

from fgnav import frames
from fgnav import schema as S
from fgnav.constants import DEG
from fgnav.datasets import data_dir
from fgnav.sim import gnss as simgnss
from fgnav.sim import trajectory as simtraj

ANCHOR = (35.0 * DEG, 137.0 * DEG, 50.0)
LEVER_B_M = np.array([1.2, -0.3, -1.5])
ATOL_POS_M = 1e-6  # 1 µm
ATOL_VEL_FD_MPS = 1e-5  # central difference of the antenna position, h = 1 ms
NAGOYA = data_dir() / "nagoya_urban"


def _drive(duration_s=600.0):
    return simtraj.car_drive(ANCHOR, t_start_s=1000.0, duration_s=duration_s)


def _errors_enu(fixes, traj, lever):
    pos, _, (lat, lon, _) = simgnss.antenna_truth(traj, fixes[S.T].to_numpy(), lever)
    p = frames.lla_to_ecef(fixes[S.LAT].to_numpy() * DEG, fixes[S.LON].to_numpy() * DEG, fixes[S.H].to_numpy())
    ned = np.einsum("nij,nj->ni", frames.R_ned_ecef(lat, lon), p - pos)
    return ned[:, [1, 0]] * 1.0, -ned[:, 2]


def test_perfect_fixes_are_at_the_antenna_with_its_velocity():
    traj = _drive(300.0)
    t = np.arange(1001.0, traj.t_end_s, 1.0)
    fx = simgnss.simulate_fixes(traj, t, simgnss.PERFECT, 1, lever_arm_b_m=LEVER_B_M)
    ant = traj.truth(t, lever_arm_b_m=LEVER_B_M)
    p_fix = frames.lla_to_ecef(fx[S.LAT].to_numpy() * DEG, fx[S.LON].to_numpy() * DEG, fx[S.H].to_numpy())
    p_ant = frames.lla_to_ecef(ant[S.LAT].to_numpy() * DEG, ant[S.LON].to_numpy() * DEG, ant[S.H].to_numpy())
    np.testing.assert_allclose(p_fix, p_ant, atol=ATOL_POS_M, rtol=0)
    # lever arm: the antenna sits at r + R_e_b l
    R = traj.R_ecef_b(t)
    np.testing.assert_allclose(p_ant - traj.pos_ecef(t), R @ LEVER_B_M, atol=ATOL_POS_M, rtol=0)
    # velocity = time derivative of the antenna position (checks the ω_eb × l term), in NED
    h = 1e-3
    pa = lambda tt: traj.pos_ecef(tt) + traj.R_ecef_b(tt) @ LEVER_B_M  # noqa: E731
    v_fd_e = (pa(t + h) - pa(t - h)) / (2 * h)
    lat, lon, _ = frames.ecef_to_lla(p_ant)
    v_fd = np.einsum("nij,nj->ni", frames.R_ned_ecef(lat, lon), v_fd_e) * np.array([1.0, 1.0, -1.0])
    np.testing.assert_allclose(fx[S.VEL].to_numpy(), v_fd, atol=ATOL_VEL_FD_MPS, rtol=0)
    assert np.all(fx[S.POS_SIGMA].to_numpy() == 0.01) and np.all(fx[S.VEL_SIGMA].to_numpy() == 0.01)


def test_receiver_model_error_statistics_and_outages():
    traj = _drive(1800.0)
    t = np.arange(1001.0, traj.t_end_s, 1.0)
    model = simgnss.GnssErrorModel(name="t", white_sigma_h_m=0.5, white_sigma_u_m=1.0, gm_sigma_h_m=1.0,
                                   gm_sigma_u_m=2.0, gm_tau_s=10.0, vel_sigma_h_mps=0.05, vel_sigma_u_mps=0.1)
    outages = [(1200.0, 1260.0), (1500.0, 1530.5)]
    fx = simgnss.simulate_fixes(traj, t, model, 4, lever_arm_b_m=LEVER_B_M, outages=outages)
    tf = fx[S.T].to_numpy()
    for a, b in outages:
        assert not np.any((tf >= a) & (tf < b))
    assert len(fx) == len(t) - 60 - 31
    e_h, e_u = _errors_enu(fx, traj, LEVER_B_M)
    # 1800 s / 10 s = 180 correlation times: the sample std is within ~10 % (2σ)
    assert np.std(e_h) == pytest.approx(np.hypot(0.5, 1.0), rel=0.12)
    assert np.std(e_u) == pytest.approx(np.hypot(1.0, 2.0), rel=0.12)
    assert fx[S.POS_SIGMA[0]].iloc[0] == pytest.approx(np.hypot(0.5, 1.0))
    ant = traj.truth(tf, lever_arm_b_m=LEVER_B_M)
    dv = fx[S.VEL].to_numpy() - ant[S.VEL].to_numpy()
    np.testing.assert_allclose(dv.std(axis=0), [0.05, 0.05, 0.1], rtol=0.1)
    # time correlation: the lag-10 s autocorrelation of the north error is about (1²·e⁻¹)/(1² + 0.5²)
    n = e_h[:, 1]
    lag = np.corrcoef(n[:-10], n[10:])[0, 1]
    assert lag == pytest.approx(np.exp(-1.0) / 1.25, abs=0.12)


def test_multipath_outlier_episodes():
    traj = _drive(1800.0)
    t = np.arange(1001.0, traj.t_end_s, 1.0)
    model = simgnss.GnssErrorModel(name="mp", outlier_probability=0.02, outlier_sigma_h_m=20.0,
                                   outlier_sigma_u_m=40.0, outlier_mean_epochs=3.0)
    fx = simgnss.simulate_fixes(traj, t, model, 5)
    e_h, _ = _errors_enu(fx, traj, None)
    hit = np.linalg.norm(e_h, axis=1) > 1e-6
    # about p·L = 6 % of the epochs (episodes may overlap): between 3 % and 9 %
    assert 0.03 < hit.mean() < 0.09
    assert np.max(np.linalg.norm(e_h, axis=1)) > 20.0


def test_phone_mode_reports_accuracy_speed_and_course_only():
    traj = _drive(1800.0)
    t = np.arange(1001.0, traj.t_end_s, 1.0)
    model = simgnss.PHONE.replace(gm_tau_s=5.0, hacc_tau_s=20.0)
    fx = simgnss.simulate_fixes(traj, t, model, 6)
    assert not any(c in fx.columns for c in S.VEL)
    hacc = fx[S.HACC].to_numpy()
    assert hacc.min() >= 6.0 and hacc.max() <= 10.0
    np.testing.assert_allclose(fx[S.POS_SIGMA[0]], hacc)
    np.testing.assert_allclose(fx[S.POS_SIGMA[1]], hacc)
    np.testing.assert_allclose(fx[S.POS_SIGMA[2]], 2.0 * hacc)
    e_h, _ = _errors_enu(fx, traj, None)
    r = np.linalg.norm(e_h, axis=1) / hacc
    # the reported accuracy is the 68 % radius: about 68 % of the horizontal errors fall inside it
    assert np.mean(r < 1.0) == pytest.approx(0.68, abs=0.06)
    truth = traj.truth(fx[S.T].to_numpy())
    vh = np.hypot(truth[S.VEL[0]], truth[S.VEL[1]]).to_numpy()
    assert np.std(fx[S.SPEED].to_numpy()[vh > 2.0] - vh[vh > 2.0]) == pytest.approx(0.2, rel=0.1)
    course = fx[S.COURSE].to_numpy()
    assert np.all(np.isnan(course[vh < simgnss.PHONE_COURSE_MIN_SPEED_MPS]))
    assert np.all((course[vh > 2.0] >= 0) & (course[vh > 2.0] < 360.0))


def test_same_seed_same_fixes():
    traj = _drive(300.0)
    t = np.arange(1001.0, traj.t_end_s, 1.0)
    a = simgnss.simulate_fixes(traj, t, simgnss.SPP, 9)
    b = simgnss.simulate_fixes(traj, t, simgnss.SPP, 9)
    c = simgnss.simulate_fixes(traj, t, simgnss.SPP, 10)
    assert a.equals(b)
    assert not np.allclose(a[S.LAT], c[S.LAT], atol=0, rtol=0)


def test_transplanted_urban_errors_reproduce_the_nagoya_statistics():
    from fgnav.io.nagoya import read_nagoya_fixes, read_nagoya_reference

    ref = read_nagoya_reference(NAGOYA / "reference.csv")
    fixes = read_nagoya_fixes(NAGOYA / "rover_1Hz_spp.pos")
    real = simgnss.fix_error_stats(fixes, ref)
    # the figures measured independently in data/nagoya_urban/README.md (rounded there)
    assert real.horiz_rms_m == pytest.approx(9.8, abs=0.05)
    assert real.horiz_p50_m == pytest.approx(1.9, abs=0.05)
    assert real.horiz_p95_m == pytest.approx(13.9, abs=0.05)
    assert real.horiz_max_m == pytest.approx(184.0, abs=0.5)
    assert real.vert_rms_m == pytest.approx(17.7, abs=0.05)
    assert len(real.gaps_s) == 6 and max(real.gaps_s) == pytest.approx(17.0)
    # transplant onto a simulated drive with a lever arm
    traj = _drive(1200.0)
    series = simgnss.error_series(fixes, ref)
    fx = simgnss.transplant_errors(traj, series, 1005.0, lever_arm_b_m=LEVER_B_M)
    truth_ant = traj.truth(np.arange(traj.t_start_s, traj.t_end_s, 0.05), lever_arm_b_m=LEVER_B_M)
    st = simgnss.fix_error_stats(fx, truth_ant)
    assert st.n == real.n
    assert st.horiz_rms_m == pytest.approx(real.horiz_rms_m, abs=0.01)
    assert st.horiz_p50_m == pytest.approx(real.horiz_p50_m, abs=0.01)
    assert st.horiz_p95_m == pytest.approx(real.horiz_p95_m, abs=0.01)
    assert st.vert_rms_m == pytest.approx(real.vert_rms_m, abs=0.01)
    assert st.gaps_s == pytest.approx(real.gaps_s, abs=1e-6)
    np.testing.assert_allclose(fx[S.POS_SIGMA].to_numpy(), series[S.POS_SIGMA].to_numpy())


def test_degrade_fixes_adds_the_model_errors():
    traj = _drive(1800.0)
    t = np.arange(1001.0, traj.t_end_s, 1.0)
    exact = simgnss.simulate_fixes(traj, t, simgnss.PERFECT, 1)
    model = simgnss.SPP.replace(gm_tau_s=10.0, outlier_probability=0.0)
    bad = simgnss.degrade_fixes(exact, model, 2)
    e_h, e_u = _errors_enu(bad, traj, None)
    assert np.std(e_h) == pytest.approx(np.hypot(0.4, 1.0), rel=0.12)
    assert np.std(e_u) == pytest.approx(np.hypot(0.8, 2.0), rel=0.12)
    np.testing.assert_allclose(bad[S.POS_SIGMA[2]].to_numpy(), model.pos_sigma_u_m, rtol=1e-12)
    with pytest.raises(ValueError, match="phone mode"):
        simgnss.degrade_fixes(exact, simgnss.PHONE, 1)
