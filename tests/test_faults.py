"""Fault-injection matrix (issue 8, "Faults while running"): every backend under every fault of
:mod:`fgnav.sim.faults` on a simulated drive, with the expected outcome asserted.

The drive (built once per module): 266 s at 100 Hz, industrial-MEMS IMU (``hg4930`` preset: turn-on biases 10 deg/h
and 1 mg drawn per seed), 1 Hz GNSS at the antenna with white errors σ_h = 0.5 m, σ_u = 1.0 m, Doppler velocity
σ_h = 0.05 m/s (the reported sigmas are the true ones), lever arm (0.5, 0, -1.2) m known. 30 s standstill, then
turns, a hill, a stop and speeds up to 14 m/s. A second drive of 13.5 min carries the 10-minute outage.

Every bound is stated where it is used with its reasoning; the reference "no-fault run" is the same backend on the
same drive without the fault. Outcomes every run must satisfy (``_check_output``): no exception other than the
documented ones, no NaN in any output row, strictly increasing time, finite sigmas.

Known failures (bugs in the backends found by this matrix and not fixed yet) are marked ``xfail(strict=True)``
with the observed behaviour, so the suite passes today and a fix turns them into failures that ask for the marker
to go. Fixed during this work (see the git log): EKF IMU checks, gap handling, divergence re-initialisation and
valid-row marking; graph IMU checks; batch marginals (E).
"""

from __future__ import annotations

import re
import warnings
from dataclasses import dataclass, field

import numpy as np
import pytest

from fgnav import schema as S
from fgnav.backends import NAVIGATION_BACKENDS, get_backend
from fgnav.config import Config, replace
from fgnav.constants import DEG, STANDARD_GRAVITY_MPS2
from fgnav.frames import R_ned_ecef, lla_to_ecef
from fgnav.sim import faults as F
from fgnav.sim import gnss as simg
from fgnav.sim import imu as simi
from fgnav.sim import trajectory as simt
from fgnav.types import Dataset

BACKENDS = list(NAVIGATION_BACKENDS)  # the catalogue: every backend but the raw fixes
T0_S = 1000.0
ANCHOR = (51.0 * DEG, -114.0 * DEG, 1100.0)
LEVER_B_M = np.array([0.5, 0.0, -1.2])
IMU_GRADE = simi.grade("hg4930")
SIGMA_H_M = 0.5            # GNSS horizontal white error per axis (and reported sigma)
SIGMA_U_M = 1.0
SIGMA_VEL_H_MPS = 0.05
GNSS_MODEL = simg.GnssErrorModel(name="white", white_sigma_h_m=SIGMA_H_M, white_sigma_u_m=SIGMA_U_M,
                                 vel_sigma_h_mps=SIGMA_VEL_H_MPS, vel_sigma_u_mps=2 * SIGMA_VEL_H_MPS)
#: errors are scored from this long after the alignment (initial heading convergence excluded) [s]
SCORE_AFTER_ALIGN_S = 30.0
#: GNSS-level horizontal error: 3 σ of the 2-D white fix error (per-axis σ_h; 3σ per axis bounds the norm at
#: the 99 % level within a factor √2 — a fused solution is better than one fix)
GNSS_LEVEL_H_M = 3.0 * SIGMA_H_M
#: free-inertial drift model of the grade, 3 σ with the UNCALIBRATED turn-on biases (the filter estimates them
#: while GNSS is present, so a working backend stays well inside): ½ 3b_a τ² + ⅙ g 3b_g τ³ + 3σ_v τ [m]
ACC_BIAS_3SIGMA_MPS2 = 3.0 * float(np.max(IMU_GRADE.acc_turn_on_sigma_mps2))
GYRO_BIAS_3SIGMA_RADPS = 3.0 * float(np.max(IMU_GRADE.gyro_turn_on_sigma_radps))


def free_inertial_bound_m(tau_s: np.ndarray, e0_m: float) -> np.ndarray:
    """Horizontal position error bound after ``tau_s`` without GNSS, from an initial error ``e0_m`` (Groves 2013
    §14.1.2: δr ≈ δr0 + δv0 τ + ½ δa τ² + ⅙ g δω τ³ for an accelerometer bias δa and a gyro bias δω)."""
    tau = np.asarray(tau_s, float)
    return (e0_m + 3.0 * SIGMA_VEL_H_MPS * tau + 0.5 * ACC_BIAS_3SIGMA_MPS2 * tau**2
            + STANDARD_GRAVITY_MPS2 * GYRO_BIAS_3SIGMA_RADPS * tau**3 / 6.0)


# --- the drives ----------------------------------------------------------------------------------------------

def _segments(n_blocks: int):
    segs = [simt.Stop(30.0), simt.Straight(15.0, 12.0), simt.Straight(20.0), simt.Turn(90.0, 10.0),
            simt.Straight(20.0), simt.Climb(15.0, 20.0), simt.Turn(-120.0, 15.0), simt.Straight(15.0),
            simt.Stop(10.0), simt.Straight(10.0, 10.0), simt.Turn(60.0, 8.0), simt.Straight(20.0)]
    block = [simt.Turn(-45.0, 8.0), simt.Straight(20.0, 14.0), simt.Turn(90.0, 12.0), simt.Straight(20.0)]
    return segs + block * n_blocks


@dataclass
class Drive:
    traj: simt.Trajectory
    data: Dataset
    cfg: Config
    baseline: dict = field(default_factory=dict)     # backend -> Run on the fault-free data
    max_speed_mps: float = 0.0


def make_drive(n_blocks: int, seed: int) -> Drive:
    traj = simt.from_segments(_segments(n_blocks), ANCHOR, t_start_s=T0_S, heading0_deg=30.0)
    imu, _ = simi.simulate_imu(traj, IMU_GRADE, seed)
    t_fix = np.arange(np.ceil(traj.t_start_s + 0.5), traj.t_end_s - 0.5, 1.0)
    gnss = simg.simulate_fixes(traj, t_fix, GNSS_MODEL, seed + 1000, lever_arm_b_m=LEVER_B_M)
    t = imu[S.T].to_numpy()
    data = Dataset("fault-matrix", imu, gnss, traj.truth(t[::10]), lever_arm_b_m=LEVER_B_M.copy(),
                   meta={"source": f"fgnav.sim fault-matrix drive, seed {seed}"})
    speed = np.linalg.norm(traj.vel_ecef(t[::10]), axis=1)
    return Drive(traj, data, Config(imu=IMU_GRADE.to_noise_config()), max_speed_mps=float(speed.max()))


# --- running and scoring -------------------------------------------------------------------------------------

@dataclass
class Run:
    backend: str
    sol: object = None
    exc: Exception | None = None
    warnings: list = field(default_factory=list)

    def warned(self, pattern: str, category=Warning) -> bool:
        return any(issubclass(w.category, category) and re.search(pattern, str(w.message), re.I)
                   for w in self.warnings)


def run_backend(backend: str, data: Dataset, cfg: Config) -> Run:
    """Run ``backend``; the result, or the exception it raised, and every warning."""
    out = Run(backend)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        try:
            out.sol = get_backend(backend)(data, replace(cfg, backend=backend), False)
        except Exception as e:  # noqa: BLE001 (the matrix records every failure; tests assert on the type)
            out.exc = e
    out.warnings = list(w)
    return out


def _check_output(run: Run) -> None:
    """The outcome every run must have: a solution, no NaN outside rows marked ``valid = False``, increasing time,
    finite sigmas."""
    if run.exc is not None:
        raise AssertionError(f"{run.backend} raised {type(run.exc).__name__}: {str(run.exc)[:300]}")
    sols = [run.sol] + ([run.sol.smoothed] if run.sol.smoothed is not None else [])
    for sol in sols:
        df = sol.traj
        if "valid" in df:
            df = df.loc[df["valid"].to_numpy(bool)]
        vals = df[[S.LAT, S.LON, S.H, *S.VEL, *S.ATT]].to_numpy()
        assert np.isfinite(vals).all(), f"{sol.backend}: NaN/inf in {int((~np.isfinite(vals)).any(1).sum())} rows"
        sig = df[S.POS_SIGMA + S.VEL_SIGMA].to_numpy()
        assert np.isfinite(sig).all(), f"{sol.backend}: non-finite sigmas"
        assert np.all(np.diff(sol.traj[S.T].to_numpy()) > 0), f"{sol.backend}: time not strictly increasing"


def errors_h(traj: simt.Trajectory, df) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(t, horizontal error norm [m], along-track error [m], horizontal sigma [m]) against the exact truth."""
    t = df[S.T].to_numpy()
    tr = traj.truth(t)
    lat, lon = tr[S.LAT].to_numpy() * DEG, tr[S.LON].to_numpy() * DEG
    d = lla_to_ecef(df[S.LAT].to_numpy() * DEG, df[S.LON].to_numpy() * DEG, df[S.H].to_numpy()) - \
        lla_to_ecef(lat, lon, tr[S.H].to_numpy())
    e = np.einsum("nij,nj->ni", R_ned_ecef(lat, lon), d)
    v = tr[S.VEL].to_numpy()[:, :2]
    u = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-9)
    sig = np.hypot(df[S.POS_SIGMA[0]].to_numpy(), df[S.POS_SIGMA[1]].to_numpy())
    return t, np.hypot(e[:, 0], e[:, 1]), np.sum(e[:, :2] * u, axis=1), sig


def _scored(drive: Drive, run: Run):
    t, eh, ea, sig = errors_h(drive.traj, run.sol.traj)
    keep = t >= run.sol.alignment_time_s + SCORE_AFTER_ALIGN_S
    return t[keep], eh[keep], ea[keep], sig[keep]


def _position_difference_h(a, b) -> float:
    """Largest horizontal distance [m] between two solutions at their common epochs."""
    ta, tb = np.round(a[S.T].to_numpy(), 6), np.round(b[S.T].to_numpy(), 6)
    _, ia, ib = np.intersect1d(ta, tb, return_indices=True)
    assert ia.size > 100
    pa = lla_to_ecef(a[S.LAT].to_numpy()[ia] * DEG, a[S.LON].to_numpy()[ia] * DEG, a[S.H].to_numpy()[ia])
    pb = lla_to_ecef(b[S.LAT].to_numpy()[ib] * DEG, b[S.LON].to_numpy()[ib] * DEG, b[S.H].to_numpy()[ib])
    e = np.einsum("nij,nj->ni", R_ned_ecef(a[S.LAT].to_numpy()[ia] * DEG, a[S.LON].to_numpy()[ia] * DEG), pa - pb)
    return float(np.hypot(e[:, 0], e[:, 1]).max())


def gnss_pos_rejections(sol) -> int:
    """Rejected GNSS positions (one name for every backend: ``run_info.counts.rejected``)."""
    return sol.run_info.counts.rejected.get("gnss_pos", 0)


#: a row still marked valid during a lockout has drifted free-inertially for at most ~11 fixes (the gate gives up
#: after 2 × ekf.gate_reset_after = 20 rejected measurements, pos + vel per fix) [s]
LOCKOUT_S = 11.0


def assert_garbage_marked_invalid(drive: Drive, run: Run, backend: str) -> None:
    """"Never a trajectory that looks fine but is not": every row whose horizontal error exceeds what a valid
    state can have (free-inertial drift over a lockout from the GNSS level) is marked ``valid = False``."""
    t, eh, _, _ = errors_h(drive.traj, run.sol.traj)
    valid = run.sol.traj["valid"].to_numpy(bool) if "valid" in run.sol.traj else np.ones(t.size, bool)
    after_align = t >= run.sol.alignment_time_s + SCORE_AFTER_ALIGN_S
    limit = float(free_inertial_bound_m(LOCKOUT_S, GNSS_LEVEL_H_M))
    bad = valid & after_align & (eh > limit)
    assert not bad.any(), (f"{backend}: {int(bad.sum())} rows marked valid with errors up to {eh[bad].max():.1f} m "
                           f"(> {limit:.1f} m), first at t = {t[bad][0]:.1f} s")


def reinit_count(sol) -> int:
    """Re-initialisations after a detected divergence (``run_info.reinitialisations``)."""
    return sol.run_info.reinitialisations


def xfail(reason: str, strict: bool = True):
    return pytest.mark.xfail(strict=strict, reason=reason)


def backends_marked(known: dict, backends=BACKENDS) -> list:
    """``backends`` as pytest params, those in ``known`` (backend -> mark) carrying their known-failure mark."""
    return [pytest.param(b, marks=known[b]) if b in known else b for b in backends]


# --- fixtures ------------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def drive() -> Drive:
    d = make_drive(n_blocks=1, seed=3)
    for b in BACKENDS:
        d.baseline[b] = run_backend(b, d.data, d.cfg)
    return d


@pytest.fixture(scope="module")
def long_drive() -> Drive:
    """13.5 min: 30 s standstill, 160 s of driving, then the 10-minute outage and 50 s after it. No no-fault runs
    (time): its no-fault level is taken as the GNSS level, which the short drive's reference test asserts."""
    return make_drive(n_blocks=11, seed=4)


def _nofault(drive: Drive, backend: str):
    """(t, horizontal error, along-track error, σ_h) of the no-fault run (without one: the GNSS level)."""
    if backend not in drive.baseline:
        return np.zeros(1), np.full(1, GNSS_LEVEL_H_M), np.zeros(1), np.full(1, SIGMA_H_M)
    base = drive.baseline[backend]
    _check_output(base)
    return _scored(drive, base)


# --- the fault-free reference --------------------------------------------------------------------------------

#: a fault-free run stays at GNSS level: fused errors below 3σ of a single fix
@pytest.mark.parametrize("backend", BACKENDS)
def test_no_fault_reference_is_at_gnss_level(drive, backend):
    _, eh, _, _ = _nofault(drive, backend)
    assert eh.max() < GNSS_LEVEL_H_M, f"{backend}: {eh.max():.2f} m"
    assert gnss_pos_rejections(drive.baseline[backend].sol) <= 2


# --- GNSS outages --------------------------------------------------------------------------------------------

OUTAGE_START_S = T0_S + 100.0                # moving (12 m/s) after the first turn
#: after GNSS returns the horizontal error is back to the no-fault level within this time: position is
#: observed directly by the first fix after an outage (P_pos ≫ R, gain ≈ 1), velocity within a few fixes
RECOVER_S = 10.0


def _outage_checks(drive: Drive, run: Run, fault: F.Fault, backend: str) -> None:
    _check_output(run)
    t, eh, _, sig = _scored(drive, run)
    _, eh0, _, _ = _nofault(drive, backend)
    inside = (t >= fault.t_start_s) & (t < fault.t_end_s)
    assert inside.sum() >= 0.5 * min(fault.duration_s, t[-1] - fault.t_start_s), "no output inside the outage"
    tau = t[inside] - fault.t_start_s
    # the drift starts from the GNSS level (3 σ_h of a fix) or the no-fault error, whichever is larger
    bound = free_inertial_bound_m(tau, max(eh0.max(), GNSS_LEVEL_H_M))
    worst = int(np.argmax(eh[inside] - bound))
    assert np.all(eh[inside] <= bound), \
        f"{backend}: {eh[inside][worst]:.1f} m after {tau[worst]:.0f} s > free-inertial bound {bound[worst]:.1f} m"
    # the reported sigma grows with the error: rms(error / σ_h) inside the outage below 3 (not over-confident)
    z = eh[inside] / sig[inside]
    assert np.sqrt(np.mean(z**2)) < 3.0, f"{backend}: rms(err/σ) in outage {np.sqrt(np.mean(z**2)):.1f}"
    if not fault.params["never_returns"]:
        after = t >= fault.t_end_s + RECOVER_S
        assert after.sum() > 20
        assert eh[after].max() <= eh0.max() + GNSS_LEVEL_H_M, \
            f"{backend}: {eh[after].max():.2f} m {RECOVER_S:.0f} s after GNSS returned"


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("duration_s", [10.0, 60.0], ids=["10s", "60s"])
def test_gnss_outage(drive, backend, duration_s):
    data, fault = F.gnss_outage(drive.data, OUTAGE_START_S, duration_s)
    assert fault.n == int(duration_s)            # 1 Hz fixes
    _outage_checks(drive, run_backend(backend, data, drive.cfg), fault, backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_gnss_never_returns(drive, backend):
    data, fault = F.gnss_outage(drive.data, T0_S + 150.0, None)
    assert fault.params["never_returns"] and len(data.gnss) == 150 - 1
    _outage_checks(drive, run_backend(backend, data, drive.cfg), fault, backend)


@pytest.mark.parametrize("backend", BACKENDS)
def test_gnss_outage_10_minutes(long_drive, backend):
    data, fault = F.gnss_outage(long_drive.data, T0_S + 190.0, 600.0)
    assert long_drive.traj.t_end_s > fault.t_end_s + 40.0
    _outage_checks(long_drive, run_backend(backend, data, long_drive.cfg), fault, backend)


def test_gnss_baseline_under_outage(drive):
    """The raw-GNSS backend has no rows inside the outage and nothing invented around it."""
    data, fault = F.gnss_outage(drive.data, OUTAGE_START_S, 60.0)
    run = run_backend("gnss", data, drive.cfg)
    assert run.exc is None
    t = run.sol.traj[S.T].to_numpy()
    assert not np.any((t >= fault.t_start_s) & (t < fault.t_end_s))
    assert len(t) == len(drive.data.gnss) - fault.n
    assert np.isfinite(run.sol.traj[[S.LAT, S.LON, S.H]].to_numpy()).all()


# --- GNSS outliers -------------------------------------------------------------------------------------------

OUTLIER_FRACTION = 0.1


@pytest.mark.parametrize("backend", BACKENDS)
def test_gnss_outliers_rejected_and_counted(drive, backend):
    """10 % of the fixes (after the alignment) displaced by 10-200 m in a random direction.

    The smallest outlier, 10 m, is ≥ 10 σ_u of the fix: its normalised innovation squared is ≥ 100 against the
    0.9999 chi-square gate of 21.1 (3 dof), so every outlier must be rejected; we require ≥ 95 % (an outlier
    arriving while the state covariance is inflated may pass). Injected fixes are isolated (2 rows apart), so no
    gate reset should let one in. Positions: a rejected fix is a missing fix — the solution stays within the
    GNSS level (3 σ_h) of the no-fault run.
    """
    data, fault = F.gnss_outliers(drive.data, OUTLIER_FRACTION, seed=7, t_from_s=T0_S + 60.0)
    assert fault.n >= 15 and fault.params["magnitude_m"].min() >= 10.0 and fault.params["magnitude_m"].max() <= 200
    run = run_backend(backend, data, drive.cfg)
    _check_output(run)
    n_base = gnss_pos_rejections(drive.baseline[backend].sol)
    n_rej = gnss_pos_rejections(run.sol)
    assert n_rej >= 0.95 * fault.n, f"{backend}: {n_rej} of {fault.n} outliers rejected"
    assert n_rej <= fault.n + n_base + 2, f"{backend}: {n_rej} rejections for {fault.n} outliers"
    d = _position_difference_h(run.sol.traj, drive.baseline[backend].sol.traj)
    assert d < GNSS_LEVEL_H_M, f"{backend}: {d:.2f} m from the no-fault run"


def test_gnss_baseline_shows_outliers_unchanged(drive):
    """The raw-GNSS row reports what the receiver gave: the injected offsets appear in full (1 mm)."""
    data, fault = F.gnss_outliers(drive.data, OUTLIER_FRACTION, seed=7, t_from_s=T0_S + 60.0)
    run = run_backend("gnss", data, drive.cfg)
    clean = run_backend("gnss", drive.data, drive.cfg)
    a, b = run.sol.traj.iloc[fault.rows], clean.sol.traj.iloc[fault.rows]
    lat = b[S.LAT].to_numpy() * DEG
    d = lla_to_ecef(a[S.LAT].to_numpy() * DEG, a[S.LON].to_numpy() * DEG, a[S.H].to_numpy()) - \
        lla_to_ecef(lat, b[S.LON].to_numpy() * DEG, b[S.H].to_numpy())
    d_ned = np.einsum("nij,nj->ni", R_ned_ecef(lat, b[S.LON].to_numpy() * DEG), d)
    np.testing.assert_allclose(d_ned, fault.params["offsets_ned_m"], atol=1e-3)


# --- GNSS time offset ----------------------------------------------------------------------------------------

TIME_OFFSET_S = 0.2


@pytest.mark.parametrize("backend", BACKENDS)
def test_gnss_time_offset_bounded_and_explained(drive, backend):
    """Fixes stamped 0.2 s late. A fix then shows where the antenna was 0.2 s before its stamp, so the solution
    lags along track by about speed × 0.2 s (≤ 14 m/s × 0.2 s = 2.8 m), and the Doppler velocity lags by
    acceleration × 0.2 s; integrated over a speed change Δv that velocity lag displaces the solution by at most
    Δv δt ≤ v_max δt more (a gated filter may coast on it while it rejects the lagging fixes).

    Asserted: the run completes; max horizontal error ≤ no-fault max + 2 v_max δt; the lag is explained: the
    regression of the along-track error on speed (moving epochs) has slope −δt within ±50 %.
    """
    data, fault = F.gnss_time_offset(drive.data, TIME_OFFSET_S)
    run = run_backend(backend, data, drive.cfg)
    _check_output(run)
    t, eh, ea, _ = _scored(drive, run)
    _, eh0, _, _ = _nofault(drive, backend)
    bound = eh0.max() + 2.0 * drive.max_speed_mps * TIME_OFFSET_S
    assert eh.max() <= bound, f"{backend}: {eh.max():.2f} m > {bound:.2f} m"
    speed = np.linalg.norm(drive.traj.vel_ecef(t), axis=1)
    moving = speed > 3.0
    slope = float(np.sum(ea[moving] * speed[moving]) / np.sum(speed[moving] ** 2))
    assert -1.5 * TIME_OFFSET_S <= slope <= -0.5 * TIME_OFFSET_S, f"{backend}: along-track lag {slope:.3f} s"


def test_gnss_baseline_lag_is_exactly_the_offset(drive):
    """The raw fixes lag by exactly the offset: along-track error / speed = −0.2 s (white fix noise averages
    out over ~200 moving fixes: σ ≈ 0.5 m / (10 m/s √200) ≈ 0.004 s; tolerance 0.02 s)."""
    data, _ = F.gnss_time_offset(drive.data, TIME_OFFSET_S)
    sol = run_backend("gnss", data, drive.cfg).sol
    # the raw fixes are at the antenna: compare with the antenna truth
    t = sol.traj[S.T].to_numpy()
    tr = drive.traj.truth(t, lever_arm_b_m=LEVER_B_M)
    lat, lon = tr[S.LAT].to_numpy() * DEG, tr[S.LON].to_numpy() * DEG
    d = lla_to_ecef(sol.traj[S.LAT].to_numpy() * DEG, sol.traj[S.LON].to_numpy() * DEG, sol.traj[S.H].to_numpy()) \
        - lla_to_ecef(lat, lon, tr[S.H].to_numpy())
    e = np.einsum("nij,nj->ni", R_ned_ecef(lat, lon), d)[:, :2]
    v = tr[S.VEL].to_numpy()[:, :2]
    speed = np.linalg.norm(v, axis=1)
    moving = speed > 3.0
    ea = np.sum(e[moving] * v[moving], axis=1) / speed[moving]
    slope = float(np.sum(ea * speed[moving]) / np.sum(speed[moving] ** 2))
    assert abs(slope + TIME_OFFSET_S) < 0.02, slope


def test_clock_offset_estimator_recovers_the_offset(drive):
    """:func:`fgnav.preprocess.timebase.estimate_clock_offset` finds the injected 0.2 s (turn rates; five turns)
    to 10 ms (one IMU sample), measured against its estimate on the clean data.

    Why the difference: the antenna sits 0.5 m ahead of the IMU, so its course leads the heading in a turn
    (course = heading + atan(l_x ω / v)): the course rate leads the yaw rate by ≈ l_x / v ≈ 0.5 / 11 = 0.045 s,
    which the estimator reports as a clock offset on the clean data (observed −0.047 s).
    """
    from fgnav.preprocess.timebase import estimate_clock_offset

    data, _ = F.gnss_time_offset(drive.data, TIME_OFFSET_S)
    est = estimate_clock_offset(data.imu, data.gnss, signal="turn_rate").offset_s
    clean = estimate_clock_offset(drive.data.imu, drive.data.gnss, signal="turn_rate").offset_s
    assert abs(clean) < LEVER_B_M[0] / 5.0 + 0.01   # the lever-arm lead at ≥ 5 m/s, plus one sample
    assert abs((est - clean) - TIME_OFFSET_S) < 0.01, (est, clean)


# --- IMU dropouts --------------------------------------------------------------------------------------------

DROPOUT_START_S = T0_S + 100.005
#: a 3-sample dropout (40 ms interval) bridged with the next sample's mean rate: the held rate differs from the
#: true one by (jerk × gap) and the missing noise; even a held value off by a full 3 m/s² would give
#: 3 × 0.04 = 0.12 m/s, i.e. ≤ 0.12 m before the next fix corrects it
SHORT_DROPOUT_TOL_M = 0.2


@pytest.mark.parametrize("backend", BACKENDS)
def test_imu_short_dropout_is_bridged(drive, backend):
    data, fault = F.imu_dropout(drive.data, DROPOUT_START_S, n_samples=3)
    assert fault.n == 3 and abs(fault.params["gap_s"] - 0.04) < 1e-6
    run = run_backend(backend, data, drive.cfg)
    _check_output(run)
    d = _position_difference_h(run.sol.traj, drive.baseline[backend].sol.traj)
    assert d < SHORT_DROPOUT_TOL_M, f"{backend}: {d:.3f} m from the no-fault run"


LONG_GAP_LOCKOUT = ("the single row after the gap is held over the whole gap (tens of metres off at 12 m/s); "
                    "the backend must widen its uncertainty or re-initialise")
#: after a long IMU gap the backend must be back at GNSS level this long after the gap (GNSS never stopped)
RECOVER_AFTER_IMU_GAP_S = 20.0


@pytest.mark.parametrize("gap_s, backend", [
    pytest.param(g, b, id=f"{g:.0f}s-{b}")
    for g in (2.0, 10.0) for b in BACKENDS])
def test_imu_long_dropout_warns_and_continues(drive, backend, gap_s):
    data, fault = F.imu_dropout(drive.data, DROPOUT_START_S, duration_s=gap_s)
    run = run_backend(backend, data, drive.cfg)
    assert run.warned(r"IMU.*gap|gap.*IMU"), f"{backend}: no warning about the {gap_s:.0f} s IMU gap"
    _check_output(run)
    t, eh, _, _ = _scored(drive, run)
    _, eh0, _, _ = _nofault(drive, backend)
    after = t >= fault.t_end_s + RECOVER_AFTER_IMU_GAP_S
    assert eh[after].max() <= eh0.max() + GNSS_LEVEL_H_M, \
        f"{backend}: {eh[after].max():.1f} m {RECOVER_AFTER_IMU_GAP_S:.0f} s after the IMU gap ({LONG_GAP_LOCKOUT})"
    assert_garbage_marked_invalid(drive, run, backend)


# --- divergence triggers -------------------------------------------------------------------------------------

DIVERGENCE_T_S = T0_S + 110.0
#: after a detected divergence the backend re-aligns from the next GNSS fixes (moving at 12 m/s: kinematic
#: heading available at once) and is back at GNSS level within this time of the fault's end
RECOVER_AFTER_DIVERGENCE_S = 30.0


def _divergence_case(name: str, data: Dataset):
    if name == "spike_burst":
        return F.imu_spike_burst(data, DIVERGENCE_T_S, 0.5, seed=3)
    return F.imu_saturation(data, DIVERGENCE_T_S, 1.0)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("trigger", ["spike_burst", "saturation"])
def test_divergence_detected_warned_reinitialised(drive, backend, trigger):
    data, fault = _divergence_case(trigger, drive.data)
    assert fault.n >= 50
    run = run_backend(backend, data, drive.cfg)
    _check_output(run)
    assert run.warned(r"diverg"), f"{backend}: no divergence warning"
    assert reinit_count(run.sol) >= 1, f"{backend}: no re-initialisation counted in info"
    assert_garbage_marked_invalid(drive, run, backend)
    t, eh, _, _ = _scored(drive, run)
    _, eh0, _, _ = _nofault(drive, backend)
    after = t >= fault.t_end_s + RECOVER_AFTER_DIVERGENCE_S
    assert eh[after].max() <= eh0.max() + GNSS_LEVEL_H_M, f"{backend}: {eh[after].max():.1f} m after the fault"


@pytest.mark.parametrize("backend", BACKENDS)
def test_corrupted_imu_segment_clear_error_or_bridged(drive, backend):
    """A NaN segment (0.2 s): either a clear error naming the IMU column and row (``InputError``) or a warning
    with the segment bridged (then the no-NaN and recovery rules apply)."""
    data, fault = F.imu_corrupt_segment(drive.data, DIVERGENCE_T_S, 0.2)
    run = run_backend(backend, data, drive.cfg)
    if run.exc is not None:
        assert isinstance(run.exc, S.InputError), f"{type(run.exc).__name__}: {str(run.exc)[:200]}"
        assert run.exc.row is not None and int(run.exc.row) in set(fault.rows.tolist())
        return
    assert run.warned(r"IMU"), "bridged without a warning"
    _check_output(run)


def test_ekf_imu_rate_output_marks_the_diverged_samples(drive):
    """With ``ekf.output = 'imu'`` (a row per IMU sample) the same rules hold: divergence re-initialised, no NaN,
    the samples between the fault and the detection marked invalid."""
    data, fault = _divergence_case("spike_burst", drive.data)
    cfg = replace(drive.cfg, ekf=replace(drive.cfg.ekf, output="imu"))
    run = run_backend("ekf", data, cfg)
    _check_output(run)
    assert run.warned(r"diverg") and reinit_count(run.sol) >= 1
    assert len(run.sol.traj) > 100 * 200                     # IMU rate (100 Hz) over most of the drive
    assert_garbage_marked_invalid(drive, run, "ekf output=imu")


# --- solver-failure triggers (degenerate segments) -----------------------------------------------------------

#: near-duplicate stamps add no information and must change nothing beyond the integration of a 1 ns step
ZERO_INTERVAL_TOL_M = 0.01


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("stream", ["gnss", "imu"])
def test_zero_length_intervals(drive, backend, stream):
    times = [T0_S + 100.0, T0_S + 150.0, T0_S + 200.0]
    if stream == "gnss":
        data, fault = F.gnss_zero_intervals(drive.data, times, copies=2, spacing_s=1e-9)
    else:
        data, fault = F.imu_zero_intervals(drive.data, times, spacing_s=1e-9)
    assert fault.n == 3
    run = run_backend(backend, data, drive.cfg)
    _check_output(run)
    d = _position_difference_h(run.sol.traj, drive.baseline[backend].sol.traj)
    assert d < ZERO_INTERVAL_TOL_M + (GNSS_LEVEL_H_M if stream == "gnss" else 0.0), f"{backend}: {d:.3f} m"


@pytest.mark.parametrize("backend", BACKENDS)
def test_information_void(drive, backend):
    """30 s with neither IMU nor GNSS (the logger stopped): warned; then either a clear
    :class:`GraphSolverError` naming the variable and a time inside the void, or a solution that is back at
    GNSS level within 30 s of the data returning."""
    data, fault = F.information_void(drive.data, T0_S + 120.0, 30.0)
    run = run_backend(backend, data, drive.cfg)
    assert run.warned(r"IMU.*gap|gap.*IMU"), f"{backend}: no warning about the 30 s IMU gap"
    if run.exc is not None:
        from fgnav.backends.graph import GraphSolverError

        assert isinstance(run.exc, GraphSolverError), f"{type(run.exc).__name__}: {run.exc}"
        m = re.search(r"\b[xvb]\d+ \(\w[\w ]* at t = ([\d.]+) s\)", str(run.exc))
        assert m and fault.t_start_s - 1.0 <= float(m.group(1)) <= fault.t_end_s + 1.0, str(run.exc)
        return
    _check_output(run)
    t, eh, _, _ = _scored(drive, run)
    _, eh0, _, _ = _nofault(drive, backend)
    after = t >= fault.t_end_s + 30.0
    assert eh[after].max() <= eh0.max() + GNSS_LEVEL_H_M, f"{backend}: {eh[after].max():.1f} m after the void"
    assert_garbage_marked_invalid(drive, run, backend)
