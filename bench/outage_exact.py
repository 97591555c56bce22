"""Drift of the EKF over 60 s GNSS outages on error-free data (issue 13), and its parts (``bench_ekf.py outage-exact``).

Drives (error-free 200 Hz IMU: exact increments of the continuous trajectory, :mod:`fgnav.sim.imu`; perfect 1 Hz
GNSS, reported sigmas 0.01 m, 0.01 m/s):

- ``hguide-hill, perfect IMU``: real dynamics: the trajectory is the quintic-spline fit of the HGuide n380 hill
  drive's reference (dataset kind ``hguide-motox`` with ``imu_grade = "perfect"``, ``gnss_model = "perfect"``);
  60 s outages every 90 s from 150 s after the first fix (6 outages). The reference is not at rest in the first
  standstill (its height changes by 0.56 m and its pitch by 0.7 deg over the first 120 s), so a static alignment or a
  ZUPT on these data is wrong by construction of the data: the filter starts from the true attitude at the first
  fix + 5 s (``alignment.mode = "given"``, as an outside EKF is started from the truth), constraints off.
- ``sim-noise-free``: the segment car drive of ``configs/sim-noise-free.toml`` (automatic alignment), 60 s outages
  every 180 s from 150 s after the first fix (9 outages), constraints off (as the ``exact`` case's outage); and the
  same from the true attitude at the first fix + 5 s (the difference is the automatic alignment's initial error
  still left at the outages).

Per outage [t0, t1) (data clock), the maximum horizontal error [mm] of:

- ``ekf``: the EKF (output at every IMU sample) against the exact trajectory at every solution epoch in the outage;
- ``eval``: the same solution through :func:`fgnav.evaluation.evaluate` (truth table interpolated to the epochs);
- ``ins/truth``: a free INS (:func:`fgnav.ins.mechanization.mechanize`, zero biases) from the TRUE state at the EKF's
  last GNSS epoch before t0: the mechanization and the simulator alone;
- ``ins/ekf``: the same free INS from the EKF's state at that epoch: ``ins/ekf - ins/truth`` is the part of the
  filter's state error at the start of the outage, ``ekf - ins/ekf`` the part of its bias estimates;
plus the EKF's velocity [mm/s] (north, east, up) and attitude [arcsec] (roll, pitch, heading) errors at that epoch.
"""

from __future__ import annotations

import warnings

import numpy as np
from common import ROOT

from fgnav import schema as S
from fgnav.backends.ekf import run
from fgnav.config import DatasetConfig, load_config, replace
from fgnav.config.dataset import OutageProtocol
from fgnav.constants import DEG
from fgnav.datasets import load_dataset
from fgnav.evaluation import evaluate
from fgnav.frames import R_ecef_ned, R_ned_ecef, ecef_to_lla, lla_to_ecef
from fgnav.ins.mechanization import mechanize
from fgnav.io import hguide
from fgnav.rotations import R_to_quat, euler_to_R, wrap_180
from fgnav.sim import imu as simi
from fgnav.sim import trajectory as simt

SIM_CONFIG = ROOT / "configs" / "sim-noise-free.toml"
MM = 1e3
ARCSEC = 3600.0
#: outage protocol of the issue: 60 s outages
OUTAGE_S = 60.0
#: first fix + this = the epoch of a given (true) initial attitude, in the first standstill [s]
ALIGN_AFTER_FIX_S = 5.0


def _horizontal_mm(pos_ecef: np.ndarray, pos_true_ecef: np.ndarray) -> np.ndarray:
    """Horizontal distance [mm] of ECEF positions (n, 3) from the true ones, in the local NED of the truth."""
    lat, lon, _ = ecef_to_lla(pos_true_ecef)
    e = np.einsum("nij,nj->ni", R_ned_ecef(lat, lon), pos_ecef - pos_true_ecef)
    return np.hypot(e[:, 0], e[:, 1]) * MM


def _sol_state(row) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ECEF position [m], velocity [m/s] and q_e_b of one solution row (lat/lon deg, NEU velocity, rpy deg)."""
    lat, lon = row[S.LAT] * DEG, row[S.LON] * DEG
    R_e_n = R_ecef_ned(lat, lon)
    v_ned = np.array([row[S.VEL[0]], row[S.VEL[1]], -row[S.VEL[2]]])
    R_n_b = euler_to_R(row[S.ATT[0]] * DEG, row[S.ATT[1]] * DEG, row[S.ATT[2]] * DEG)
    return lla_to_ecef(lat, lon, row[S.H]), R_e_n @ v_ned, R_to_quat(R_e_n @ R_n_b)


def _free_ins_mm(ds, traj, k: int, j: int, state) -> float:
    """Max horizontal error [mm] of a free INS from ``state`` (r, v, q) at IMU row k over rows k+1..j."""
    t = ds.imu[S.T].to_numpy()
    r, _, _ = mechanize(*state, np.diff(t[k:j + 1]), ds.imu[S.GYRO].to_numpy()[k + 1:j + 1],
                        ds.imu[S.ACC].to_numpy()[k + 1:j + 1])
    return float(_horizontal_mm(r, traj.pos_ecef(t[k + 1:j + 1])).max())


def _outage_row(ds, traj, sol, t0: float, t1: float) -> dict:
    """The figures of one outage [t0, t1) (see the module docstring)."""
    t_imu = ds.imu[S.T].to_numpy()
    t_fix = ds.gnss[S.T].to_numpy()
    df = sol.traj
    t_sol = df[S.T].to_numpy()
    # the EKF's last GNSS epoch before the outage, as an IMU row and a solution row
    k = int(np.argmin(np.abs(t_imu - t_fix[t_fix < t0][-1])))
    row = df.iloc[int(np.argmin(np.abs(t_sol - t_imu[k])))]
    j = int(np.searchsorted(t_imu, t1)) - 1
    inside = df.loc[(t_sol >= t0) & (t_sol < t1)]
    pos = lla_to_ecef(inside[S.LAT].to_numpy() * DEG, inside[S.LON].to_numpy() * DEG, inside[S.H].to_numpy())
    t_k = np.array([t_imu[k]])
    truth_state = (traj.pos_ecef(t_k)[0], traj.vel_ecef(t_k)[0], R_to_quat(traj.R_ecef_b(t_k)[0]))
    tr = traj.truth(t_k).iloc[0]
    return {"ekf": float(_horizontal_mm(pos, traj.pos_ecef(inside[S.T].to_numpy())).max()),
            "ins/truth": _free_ins_mm(ds, traj, k, j, truth_state),
            "ins/ekf": _free_ins_mm(ds, traj, k, j, _sol_state(row)),
            "vel0_mm_s": (np.array([row[c] - tr[c] for c in S.VEL]) * MM).round(4).tolist(),
            "att0_arcsec": (wrap_180(np.array([row[c] - tr[c] for c in S.ATT])) * ARCSEC).round(3).tolist()}


def _report(label: str, ds, traj, cfg) -> None:
    sol = run(ds, cfg, progress=False)
    m = evaluate(sol, ds, cfg.evaluation)
    t_first = float(ds.gnss[S.T].iloc[0])
    rows = []
    for (t0, t1), ev in zip(ds.outages, m["outages"]["per_outage"]):
        r = _outage_row(ds, traj, sol, t0, t1)
        r["eval"] = ev["max_horizontal_m"] * MM
        rows.append(r)
        print(f"  {t0 - t_first:.0f}-{t1 - t_first:.0f} s: ekf {r['ekf']:.3f} (eval {r['eval']:.3f}), ins/truth "
              f"{r['ins/truth']:.3f}, ins/ekf {r['ins/ekf']:.3f} mm; at start vel err {r['vel0_mm_s']} mm/s, att "
              f"err {r['att0_arcsec']} arcsec")
    summary = ", ".join(f"{c} {np.mean([r[c] for r in rows]):.3f} / {np.max([r[c] for r in rows]):.3f}"
                        for c in ("ekf", "eval", "ins/truth", "ins/ekf"))
    print(f"{label}: mean / worst per-outage max horizontal [mm]: {summary}")
    parts = (("mechanization + simulator (ins/truth)", lambda r: r["ins/truth"]),
             ("filter state at outage start (ins/ekf - ins/truth)", lambda r: r["ins/ekf"] - r["ins/truth"]),
             ("filter vs free INS: bias estimates (ekf - ins/ekf)", lambda r: r["ekf"] - r["ins/ekf"]),
             ("truth interpolation of evaluate (eval - ekf)", lambda r: r["eval"] - r["ekf"]))
    print("  parts, mean / largest |.| over outages [mm]: " + "; ".join(
        f"{name} {np.mean([f(r) for r in rows]):+.3f} / {np.max([abs(f(r)) for r in rows]):.3f}"
        for name, f in parts))


def _off(cfg):
    """Constraints off, output at every IMU sample."""
    ac = replace(cfg.aiding.constraints, policy="off", zupt=False)
    return replace(cfg, aiding=replace(cfg.aiding, constraints=ac), ekf=replace(cfg.ekf, output="imu"))


def _given_truth(cfg, traj, ds):
    """``cfg`` started from the true attitude at the first fix + :data:`ALIGN_AFTER_FIX_S` (no static bias)."""
    t_a = float(ds.gnss[S.T].iloc[0]) + ALIGN_AFTER_FIX_S
    tr = traj.truth(np.array([t_a])).iloc[0]
    ac = replace(cfg.alignment, mode="given", t_start_s=t_a, roll_deg=float(tr[S.ATT[0]]),
                 pitch_deg=float(tr[S.ATT[1]]), heading_deg=float(tr[S.ATT[2]]), estimate_gyro_bias_from_static=False)
    return replace(cfg, alignment=ac)


def hguide_case():
    """(dataset, trajectory, config) of the real-dynamics drive (module docstring)."""
    dcfg = DatasetConfig(name="hguide-hill-perfect", kind="hguide-motox",
                         options={"drive": "hill", "imu_grade": "perfect", "imu_rate_hz": 200.0,
                                  "gnss_model": "perfect", "seed": 1},
                         outages=OutageProtocol(start_after_first_fix_s=150.0, duration_s=OUTAGE_S, period_s=90.0))
    ds = load_dataset(dcfg)
    # the trajectory the loader synthesized the IMU from (same reference, same default knot spacing)
    traj = simt.from_reference(hguide.read_hguide("hill", None).truth)
    # the sim-noise-free config for its perfect-IMU noise and 0.01 m / 0.01 m/s fix sigma floors
    cfg = _off(replace(load_config(SIM_CONFIG), dataset=dcfg, imu=simi.PERFECT.to_noise_config()))
    return ds, traj, _given_truth(cfg, traj, ds)


def sim_case(sim_traj):
    """(dataset, trajectory, config) of sim-noise-free with the outages (module docstring)."""
    cfg = load_config(SIM_CONFIG)
    cfg = _off(replace(cfg, dataset=replace(cfg.dataset, outages=OutageProtocol(duration_s=OUTAGE_S))))
    return load_dataset(cfg.dataset), sim_traj(cfg), cfg


def bench_outage_exact(sim_traj) -> None:
    """Print the per-outage figures of both drives; ``sim_traj(cfg)`` rebuilds the sim set's trajectory."""
    warnings.simplefilter("ignore")
    print("## outage-exact: error-free 200 Hz IMU and 1 Hz GNSS, 60 s outages; per-outage max horizontal [mm]")
    ds, traj, cfg = hguide_case()
    cases = [("hguide-hill, perfect IMU (real dynamics, given initial attitude)", ds, traj, cfg)]
    ds, traj, cfg = sim_case(sim_traj)
    cases += [("sim-noise-free (segment drive, automatic alignment)", ds, traj, cfg),
              ("sim-noise-free, given initial attitude", ds, traj, _given_truth(cfg, traj, ds))]
    for label, ds, traj, cfg in cases:
        print(label)
        _report(label, ds, traj, cfg)
    print("target (issue 13): ekf <= ~2 mm per outage")
