"""Safe recovery and gating without lock-out (issue 13), on the fault-matrix drive of :mod:`test_faults`:
fix runs that jump to another continent or 5 km up never enter the solution (both backends), the EKF's
re-admission inflates its navigation covariance until the innovation is plausible, and after a 10 s IMU gap the
re-initialised heading is inside its 3σ with a message giving the real gap length.
"""

from __future__ import annotations

import warnings
from dataclasses import replace as replace_dc

import numpy as np
import pytest
from test_faults import DROPOUT_START_S, GNSS_LEVEL_H_M, SCORE_AFTER_ALIGN_S, T0_S, errors_h, make_drive, \
    run_backend

from fgnav import schema as S
from fgnav.aiding.fix_screen import implausible_fixes
from fgnav.aiding.policy import INFLATE_MAX, AidingPolicy, nis_matching_scale
from fgnav.backends import get_backend
from fgnav.config import AidingPolicyConfig, Config, DatasetConfig
from fgnav.datasets import load_dataset
from fgnav.sim import faults as F

RECOVERY_BACKENDS = ["ekf", "isam2"]
#: the displaced run: 20 consecutive fixes from this long after the start
RUN_START_S = T0_S + 120.0
RUN_N = 20


@pytest.fixture(scope="module")
def fault_drive():
    return make_drive(n_blocks=1, seed=3)


def _displaced(drive, offset_ned_m):
    g = drive.data.gnss
    t = g[S.T].to_numpy()
    rows = np.flatnonzero(t > RUN_START_S)[:RUN_N]
    gnss = F.displace_fixes(g, rows, np.tile(offset_ned_m, (rows.size, 1)))
    return replace_dc(drive.data, gnss=gnss), (float(t[rows[0]]), float(t[rows[-1]]))


@pytest.mark.parametrize("backend", RECOVERY_BACKENDS)
@pytest.mark.parametrize("case, offset", [("continent", (3.0e6, 4.0e6, 0.0)), ("up-5km", (0.0, 0.0, -5000.0))])
def test_jumped_fix_run_never_enters_the_solution(fault_drive, backend, case, offset):
    """Every output row stays at GNSS level (no row on the other continent or 5 km up), no re-initialisation,
    and one warning names the run's time span."""
    data, (t_a, t_b) = _displaced(fault_drive, offset)
    run = run_backend(backend, data, fault_drive.cfg)
    assert run.exc is None, run.exc
    t, eh, _, _ = errors_h(fault_drive.traj, run.sol.traj)
    keep = t >= run.sol.alignment_time_s + SCORE_AFTER_ALIGN_S
    assert eh[keep].max() < GNSS_LEVEL_H_M, f"{backend}/{case}: {eh[keep].max():.1f} m"
    up = np.abs(run.sol.traj[S.H].to_numpy() - fault_drive.traj.truth(t)[S.H].to_numpy())
    assert up[keep].max() < 3.0 * GNSS_LEVEL_H_M
    assert run.sol.run_info.reinitialisations == 0
    span = [str(w.message) for w in run.warnings if f"t = {t_a:.3f} s to {t_b:.3f} s" in str(w.message)]
    assert len(span) == 1, [str(w.message)[:160] for w in run.warnings]
    assert run.sol.info["implausible_fixes"] == RUN_N


def test_persistent_30m_step_is_reachable_by_the_screen(fault_drive):
    """A 30 m step of every later fix (a real datum change) passes the screen: it is followed, not rejected."""
    g = fault_drive.data.gnss
    rows = np.flatnonzero(g[S.T].to_numpy() > RUN_START_S)
    gnss = F.displace_fixes(g, rows, np.tile((30.0, 0.0, 0.0), (rows.size, 1)))
    bad, spans = implausible_fixes(gnss, AidingPolicyConfig())
    assert not bad.any(), spans


@pytest.mark.parametrize("backend", RECOVERY_BACKENDS)
def test_isolated_outlier_still_rejected(fault_drive, backend):
    """One fix 15 m off (σ_h 0.5 m: 30σ; a single fix is left to the gate by the screen): the χ² gate rejects
    it, nothing is re-admitted and the solution stays at GNSS level."""
    g = fault_drive.data.gnss
    row = np.flatnonzero(g[S.T].to_numpy() > RUN_START_S)[:1]
    gnss = F.displace_fixes(g, row, np.array([[15.0, 0.0, 0.0]]))
    assert not implausible_fixes(gnss, AidingPolicyConfig())[0].any()
    run = run_backend(backend, replace_dc(fault_drive.data, gnss=gnss), fault_drive.cfg)
    assert run.exc is None, run.exc
    counts = run.sol.run_info.counts
    assert counts.rejected.get("gnss_pos", 0) >= 1
    assert counts.gate_resets.get("gnss_pos", 0) == 0
    t, eh, _, _ = errors_h(fault_drive.traj, run.sol.traj)
    assert eh[t >= run.sol.alignment_time_s + SCORE_AFTER_ALIGN_S].max() < GNSS_LEVEL_H_M


@pytest.mark.parametrize("backend", RECOVERY_BACKENDS)
def test_heading_inside_3_sigma_after_a_10s_imu_gap(fault_drive, backend):
    """After a 10 s IMU gap the re-initialised heading error stays inside 3σ (valid rows after the gap), the
    re-initialisation is counted and its message gives the gap's real length."""
    data, fault = F.imu_dropout(fault_drive.data, DROPOUT_START_S, duration_s=10.0)
    run = run_backend(backend, data, fault_drive.cfg)
    assert run.exc is None, run.exc
    df = run.sol.traj
    t = df[S.T].to_numpy()
    err = (df[S.ATT[2]].to_numpy() - fault_drive.traj.truth(t)[S.ATT[2]].to_numpy() + 180.0) % 360.0 - 180.0
    valid = df["valid"].to_numpy(bool) if "valid" in df else np.ones(t.size, bool)
    after = valid & (t > fault.t_end_s)
    assert after.sum() > 100
    ratio = np.abs(err[after]) / df[S.ATT_SIGMA[2]].to_numpy()[after]
    assert ratio.max() < 3.0, f"{backend}: heading error {ratio.max():.2f} sigma after the gap"
    assert run.sol.run_info.reinitialisations == 1
    gap = f"{fault.params['gap_s']:.2f} s"
    assert any(f"IMU gap of {gap}" in str(w.message) for w in run.warnings), \
        [str(w.message)[:160] for w in run.warnings]


#: the filled dropout: this long, placed where the drive turns fastest after the alignment has settled [s]
FILLED_S = 1.5


@pytest.mark.parametrize("backend", RECOVERY_BACKENDS)
def test_a_dropout_filled_by_interpolation_in_a_turn_is_a_gap(fault_drive, backend):
    """1.5 s of the sharpest turn replaced by the straight line between its end samples (a logger's fill, as in
    KITTI's OXTS file): warned, no re-initialisation, the heading sigma grows across it (a gap of its length) and
    the heading error stays inside 3σ after it."""
    imu = fault_drive.data.imu
    t_imu = imu[S.T].to_numpy()
    late = t_imu > T0_S + 100.0
    t_turn = float(t_imu[late][np.argmax(np.abs(imu[S.GYRO[2]].to_numpy()[late]))])
    data, fault = F.imu_interpolated(fault_drive.data, t_turn - 0.5 * FILLED_S, FILLED_S)
    run = run_backend(backend, data, fault_drive.cfg)
    assert run.exc is None, run.exc
    assert any("linearly interpolated" in str(w.message) for w in run.warnings)
    assert run.sol.run_info.reinitialisations == 0
    df = run.sol.traj
    t = df[S.T].to_numpy()
    sig = df[S.ATT_SIGMA[2]].to_numpy()
    before = sig[(t > fault.t_start_s - 3.0) & (t <= fault.t_start_s)].max()
    across = sig[(t > fault.t_end_s) & (t <= fault.t_end_s + 1.5)].max()
    assert across > 2.0 * before, (before, across)
    err = (df[S.ATT[2]].to_numpy() - fault_drive.traj.truth(t)[S.ATT[2]].to_numpy() + 180.0) % 360.0 - 180.0
    after = t > fault.t_end_s
    ratio = np.abs(err[after]) / sig[after]
    assert ratio.max() < 3.0, f"{backend}: heading error {ratio.max():.2f} sigma after the filled dropout"


# --- the policy's scaling and lock-out rules (unit level) ------------------------------------------------------

def test_nis_matching_scale_makes_the_innovation_plausible():
    """λ from the bisection gives NIS = dim within the bisection's tolerance; a plausible innovation needs
    λ = 1; one beyond INFLATE_MAX gives None (inconsistent)."""
    P, R = np.diag([1.0, 4.0, 9.0]), np.eye(3) * 0.25
    r = np.array([30.0, -20.0, 10.0])
    lam = nis_matching_scale(r, P, R)
    assert lam is not None and lam > 1.0
    np.testing.assert_allclose(r @ np.linalg.solve(lam * P + R, r), 3.0, rtol=1e-6)
    assert nis_matching_scale(np.array([0.5, 0.5, 0.5]), P, R) == 1.0
    assert nis_matching_scale(r * 1e3, P, R) is None and INFLATE_MAX < (r[0] * 1e3) ** 2 / 3


def test_explained_readmissions_never_lock_out_unexplained_do_at_once():
    pol = AidingPolicy(AidingPolicyConfig(), 0.0)
    invalid: list = []
    for t in (10.0, 20.0, 30.0):
        pol.book_reset(t, invalid, explained=True)
    assert not pol.lockout and len(invalid) == 3
    pol.book_reset(40.0, invalid, explained=False)
    assert pol.lockout
    legacy = AidingPolicy(AidingPolicyConfig(), 0.0)
    legacy.book_reset(10.0, [])
    assert not legacy.lockout
    legacy.book_reset(20.0, [])
    assert legacy.lockout       # no scaling possible: the second within 60 s is a divergence


@pytest.mark.parametrize("backend", RECOVERY_BACKENDS)
def test_persistent_30m_jump_is_followed_without_reinitialisation(fault_drive, backend):
    """Every fix after RUN_START_S moved 30 m north (a datum change): the run of rejections re-admits the fixes
    with the covariance scaled (EKF: P, graph: the weakened link), the solution follows them (error ≈ 30 m north)
    and nothing is re-initialised."""
    g = fault_drive.data.gnss
    rows = np.flatnonzero(g[S.T].to_numpy() > RUN_START_S)
    gnss = F.displace_fixes(g, rows, np.tile((30.0, 0.0, 0.0), (rows.size, 1)))
    run = run_backend(backend, replace_dc(fault_drive.data, gnss=gnss), fault_drive.cfg)
    assert run.exc is None, run.exc
    assert run.sol.run_info.reinitialisations == 0
    assert run.sol.run_info.counts.gate_resets.get("gnss_pos", 0) >= 1
    df = run.sol.traj
    t = df[S.T].to_numpy()
    late = t > RUN_START_S + 60.0
    _, eh, _, _ = errors_h(fault_drive.traj, df)
    np.testing.assert_allclose(np.median(eh[late]), 30.0, atol=GNSS_LEVEL_H_M)


#: the issue's target for the filters on configs/kitti.toml (seed 1) [m]: measured 0.95 (ekf) and 1.00 (isam2),
#: 0.94-1.15 over seeds 1-5 (2.0-2.8 while the file's interpolated dropouts were integrated as data)
KITTI_FILTER_RMS_MAX_M = 1.5


@pytest.mark.parametrize("backend", RECOVERY_BACKENDS)
def test_kitti_config_meets_the_filter_target_with_the_stated_noise(backend):
    """configs/kitti.toml (kitti kind + car profile + the metadata's stated noise): its IMU file's dropouts filled
    by linear interpolation (where the yaw rate misses ~10 deg of a sharp turn) are warned about and bridged as
    gaps; then the stated noise is consistent (the adaptive scale stays 1), nothing is re-initialised and the
    filter meets the issue's 1.5 m."""
    from fgnav.pipeline import get_config, run

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        res = run(get_config("kitti", backend), None, progress=False, figures=False)
    assert any("linearly interpolated" in str(w.message) for w in caught)
    assert res.solution.info["imu_noise_scale"]["max"] == 1.0
    assert res.metrics["run"]["reinitialisations"] == 0
    assert res.metrics["errors"]["converged"]["horizontal_m"]["rms"] <= KITTI_FILTER_RMS_MAX_M


@pytest.mark.parametrize("backend", RECOVERY_BACKENDS)
def test_noisy_kitti_without_reinitialisation(backend):
    """KITTI (gtsam wheel) with σ = 1.5 m white noise on the fixes, out of the box: no re-initialisation (it was
    9-15 from gate-run lock-outs) with the default config (no profile)."""
    cfg = Config(backend=backend, dataset=DatasetConfig(name="kitti", kind="kitti",
                                                        options={"position_noise_m": 1.5, "seed": 1}))
    data = load_dataset(cfg.dataset)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = get_backend(backend)(data, cfg, False)
    assert sol.run_info.reinitialisations == 0
