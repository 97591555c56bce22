"""GNSS fix synthesis at the antenna, phone-style fixes, and the transplant of a real drive's errors.

Synthetic fixes (:func:`simulate_fixes`)
    Antenna position ``r_a = r + R_e_b l^b`` and velocity ``v_a = v + R_e_b (ω_eb^b × l^b)`` from the trajectory
    (thesis lever-arm equations), plus errors in local ENU/NED: white noise, a first-order Gauss-Markov
    (time-correlated) part with correlation time ``gm_tau_s`` (slowly varying single-point biases), multipath
    outlier episodes (a constant offset drawn from N(0, σ_out²) held for a geometric number of epochs), and
    outages (no fixes inside the windows). The reported sigmas are the model's total sigmas (white and
    Gauss-Markov combined; outliers are not reported, as a receiver does not know them).
Phone mode (``phone=True``)
    Like the Moto-X: the fix reports only a horizontal accuracy ``horiz_acc_m`` (a slowly varying value between
    ``hacc_min_m`` and ``hacc_max_m``, the 68 % radius as Android reports it), the horizontal speed and the course;
    no velocity vector. The actual horizontal error per axis has sigma ``hacc / 1.5096`` (the 68 % radius of a
    circular Gaussian is 1.5096 σ), mostly time-correlated. The sigma columns are filled as the thesis did:
    σ_N = σ_E = horizontal accuracy, σ_U = 2 × horizontal accuracy.
Error transplant (:func:`error_series`, :func:`transplant_errors`)
    The errors of a real drive (fix − reference, local ENU at the reference, with the fixes' sigmas, velocity
    errors and the drive's gaps) are applied to another trajectory, epoch by epoch from a chosen start.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from scipy.signal import lfilter
from scipy.special import ndtr

from .. import frames
from .. import schema as S
from ..constants import DEG
from .trajectory import Trajectory

#: 68 % radius of a circular 2-D Gaussian in units of its per-axis sigma: sqrt(-2 ln(1 - 0.68))
CEP68_PER_SIGMA = 1.5096
#: phones report a course only above this speed [m/s]
PHONE_COURSE_MIN_SPEED_MPS = 0.5


@dataclass(frozen=True)
class GnssErrorModel:
    """GNSS fix error model (SI). ``h`` = per horizontal axis, ``u`` = vertical.

    white_sigma_h_m, white_sigma_u_m : white position noise
    gm_sigma_h_m, gm_sigma_u_m, gm_tau_s : Gauss-Markov position error (steady-state sigma, correlation time)
    vel_sigma_h_mps, vel_sigma_u_mps : white velocity noise
    outlier_probability : probability per epoch that a multipath episode starts
    outlier_sigma_h_m, outlier_sigma_u_m : sigma of the episode offset; outlier_mean_epochs : mean episode length
    phone : phone mode (see the module docstring); hacc_min_m, hacc_max_m : range of the reported accuracy;
    hacc_tau_s : correlation time of its variation; speed_sigma_mps : phone speed noise
    correlated_fraction : phone mode, share of the error variance that is time-correlated
    """

    name: str = "custom"
    white_sigma_h_m: float = 0.0
    white_sigma_u_m: float = 0.0
    gm_sigma_h_m: float = 0.0
    gm_sigma_u_m: float = 0.0
    gm_tau_s: float = 60.0
    vel_sigma_h_mps: float = 0.0
    vel_sigma_u_mps: float = 0.0
    outlier_probability: float = 0.0
    outlier_sigma_h_m: float = 0.0
    outlier_sigma_u_m: float = 0.0
    outlier_mean_epochs: float = 3.0
    phone: bool = False
    hacc_min_m: float = 6.0
    hacc_max_m: float = 10.0
    hacc_tau_s: float = 120.0
    speed_sigma_mps: float = 0.2
    correlated_fraction: float = 0.9
    #: reported sigmas floor (a perfect GNSS still needs positive sigmas) [m], [m/s]
    sigma_floor_m: float = 0.01
    vel_sigma_floor_mps: float = 0.01
    source: str = ""

    def replace(self, **changes) -> "GnssErrorModel":
        return replace(self, **changes)

    @property
    def pos_sigma_h_m(self) -> float:
        return max(float(np.hypot(self.white_sigma_h_m, self.gm_sigma_h_m)), self.sigma_floor_m)

    @property
    def pos_sigma_u_m(self) -> float:
        return max(float(np.hypot(self.white_sigma_u_m, self.gm_sigma_u_m)), self.sigma_floor_m)


PERFECT = GnssErrorModel(name="perfect", source="no error; reported sigmas 0.01 m and 0.01 m/s")

SPP = GnssErrorModel(
    name="spp", white_sigma_h_m=0.4, white_sigma_u_m=0.8, gm_sigma_h_m=1.0, gm_sigma_u_m=2.0, gm_tau_s=120.0,
    vel_sigma_h_mps=0.05, vel_sigma_u_mps=0.1, outlier_probability=0.005, outlier_sigma_h_m=5.0,
    outlier_sigma_u_m=10.0, outlier_mean_epochs=3.0,
    source=("open-sky single-point positioning of a dual-frequency-less receiver: slowly varying biases "
            "(ionosphere/troposphere/orbit, 1 m horizontal, 2 m vertical, tau 120 s) plus 0.4 / 0.8 m white "
            "noise, Doppler velocity 0.05 / 0.1 m/s; 0.5 % of epochs start a 3-epoch multipath offset of "
            "5 m / 10 m sigma (cf. the LN200 thesis set: SPP about 1.2 m H / 0.6 m V RMS, Table 5-2)"),
)

PHONE = GnssErrorModel(
    name="phone", phone=True, hacc_min_m=6.0, hacc_max_m=10.0, hacc_tau_s=120.0, gm_tau_s=60.0,
    correlated_fraction=0.9, speed_sigma_mps=0.2,
    source=("smartphone fixes as the Moto-X's: accuracy 6-10 m (thesis Fig. 6-17), 90 % of the error variance "
            "time-correlated with tau 60 s (phone receivers filter their fixes), vertical sigma 1.5x horizontal, "
            "Doppler speed noise 0.2 m/s, course only above 0.5 m/s"),
)

GNSS_MODELS: dict[str, GnssErrorModel] = {m.name: m for m in (PERFECT, SPP, PHONE)}


def _unit_gm(rng, n: int, dt_s: np.ndarray | float, tau_s: float, dims: int) -> np.ndarray:
    """(n, dims) unit-variance first-order Gauss-Markov sequence on (nearly) uniform epochs."""
    dt = float(np.median(dt_s)) if np.ndim(dt_s) else float(dt_s)
    phi = np.exp(-dt / tau_s)
    drive = rng.standard_normal((n, dims)) * np.sqrt(1.0 - phi**2)
    if n:
        drive[0] = rng.standard_normal(dims)
    return lfilter([1.0], [1.0, -phi], drive, axis=0)


def _outlier_offsets(rng, n: int, model: GnssErrorModel) -> np.ndarray:
    """(n, 3) ENU multipath offsets: episodes starting with ``outlier_probability``, geometric lengths."""
    out = np.zeros((n, 3))
    if model.outlier_probability <= 0 or n == 0:
        return out
    starts = np.flatnonzero(rng.random(n) < model.outlier_probability)
    sig = np.array([model.outlier_sigma_h_m, model.outlier_sigma_h_m, model.outlier_sigma_u_m])
    for k in starts:
        length = rng.geometric(1.0 / max(model.outlier_mean_epochs, 1.0))
        out[k:k + length] += rng.standard_normal(3) * sig
    return out


def antenna_truth(traj: Trajectory, t_s, lever_arm_b_m) -> tuple[np.ndarray, np.ndarray, tuple]:
    """Antenna ECEF position (n, 3) [m], NED velocity (n, 3) [m/s] and its (lat, lon, h)."""
    t = np.asarray(t_s, float)
    la = np.zeros(3) if lever_arm_b_m is None else np.asarray(lever_arm_b_m, float)
    R_e_b = traj.R_ecef_b(t)
    pos = traj.pos_ecef(t) + R_e_b @ la
    vel = traj.vel_ecef(t) + np.einsum("nij,nj->ni", R_e_b, np.cross(traj.omega_eb_b(t), la))
    lat, lon, h = frames.ecef_to_lla(pos)
    vel_ned = np.einsum("nij,nj->ni", frames.R_ned_ecef(lat, lon), vel)
    return pos, vel_ned, (lat, lon, h)


def _in_windows(t: np.ndarray, windows) -> np.ndarray:
    mask = np.zeros(t.size, bool)
    for t0, t1 in windows or []:
        mask |= (t >= t0) & (t < t1)
    return mask


def _fix_frame(t, pos_ecef, lat, lon, err_enu, sig_neu) -> pd.DataFrame:
    """Fixes = truth + ENU error, in the schema layout (lat/lon in degrees, sigmas N, E, U)."""
    R_e_n = frames.R_ecef_ned(lat, lon)
    err_ned = err_enu @ frames.R_ENU_NED.T
    p = pos_ecef + np.einsum("nij,nj->ni", R_e_n, err_ned)
    la, lo, h = frames.ecef_to_lla(p)
    return pd.DataFrame({S.T: t, S.LAT: la / DEG, S.LON: lo / DEG, S.H: h, S.POS_SIGMA[0]: sig_neu[:, 0],
                         S.POS_SIGMA[1]: sig_neu[:, 1], S.POS_SIGMA[2]: sig_neu[:, 2]})


def _receiver_errors(rng, t: np.ndarray, model: GnssErrorModel):
    """Non-phone errors at epochs ``t``: ENU position error (n, 3), reported NEU sigmas (n, 3), NEU velocity
    error (n, 3) and the reported velocity sigmas (3,)."""
    n = t.size
    dt = np.diff(t) if n > 1 else np.array([1.0])
    wh, wu = model.white_sigma_h_m, model.white_sigma_u_m
    gm = _unit_gm(rng, n, dt, model.gm_tau_s, 3) * np.array([model.gm_sigma_h_m, model.gm_sigma_h_m,
                                                              model.gm_sigma_u_m])
    err = gm + rng.standard_normal((n, 3)) * np.array([wh, wh, wu]) + _outlier_offsets(rng, n, model)
    sig = np.tile([model.pos_sigma_h_m, model.pos_sigma_h_m, model.pos_sigma_u_m], (n, 1))
    v_err = rng.standard_normal((n, 3)) * np.array([model.vel_sigma_h_mps, model.vel_sigma_h_mps,
                                                    model.vel_sigma_u_mps])
    vsig = np.array([max(model.vel_sigma_h_mps, model.vel_sigma_floor_mps)] * 2
                    + [max(model.vel_sigma_u_mps, model.vel_sigma_floor_mps)])
    return err, sig, v_err, vsig


def degrade_fixes(fixes: pd.DataFrame, model: GnssErrorModel, seed: int) -> pd.DataFrame:
    """Add the errors of ``model`` (not phone mode) to accurate fixes (e.g. RTK), replacing their sigmas.

    Positions move by the ENU error at each fix; velocities (when present) get the velocity noise. Other columns
    are kept. Deterministic for ``seed``.
    """
    if model.phone:
        raise ValueError("degrade_fixes needs a receiver model, not phone mode")
    rng = np.random.default_rng(seed)
    t = fixes[S.T].to_numpy(float)
    lat = fixes[S.LAT].to_numpy(float) * DEG
    lon = fixes[S.LON].to_numpy(float) * DEG
    pos = frames.lla_to_ecef(lat, lon, fixes[S.H].to_numpy(float))
    err, sig, v_err, vsig = _receiver_errors(rng, t, model)
    new = _fix_frame(t, pos, lat, lon, err, sig)
    out = fixes.copy()
    for c in [S.LAT, S.LON, S.H, *S.POS_SIGMA]:
        out[c] = new[c].to_numpy()
    if all(c in out.columns for c in S.VEL):
        for j, c in enumerate(S.VEL):
            out[c] = out[c].to_numpy(float) + v_err[:, j]
        for j, c in enumerate(S.VEL_SIGMA):
            out[c] = vsig[j]
    return S.validate_gnss(out, source=f"degraded GNSS ({model.name})")


def simulate_fixes(traj: Trajectory, t_s, model: GnssErrorModel, seed: int, lever_arm_b_m=None,
                   outages=None) -> pd.DataFrame:
    """Synthesize GNSS fixes at times ``t_s`` (n,) along ``traj`` for the antenna at ``lever_arm_b_m`` (body FRD).

    ``outages``: list of (t_start_s, t_end_s) windows without fixes. Deterministic for ``seed``.
    Returns a validated GNSS DataFrame (phone mode: with ``horiz_acc_m``, ``speed_mps``, ``course_deg`` and
    no velocity vector).
    """
    rng = np.random.default_rng(seed)
    t = np.asarray(t_s, float)
    n = t.size
    pos, vel_ned, (lat, lon, _) = antenna_truth(traj, t, lever_arm_b_m)
    dt = np.diff(t) if n > 1 else np.array([1.0])
    if model.phone:
        g = _unit_gm(rng, n, dt, model.hacc_tau_s, 1)[:, 0]
        hacc = model.hacc_min_m + (model.hacc_max_m - model.hacc_min_m) * ndtr(g)  # uniform marginal in range
        s_h = hacc / CEP68_PER_SIGMA
        rho = model.correlated_fraction
        unit = np.sqrt(rho) * _unit_gm(rng, n, dt, model.gm_tau_s, 3) + np.sqrt(1 - rho) * rng.standard_normal((n, 3))
        err = unit * np.stack([s_h, s_h, 1.5 * s_h], axis=1)
        err += _outlier_offsets(rng, n, model)
        df = _fix_frame(t, pos, lat, lon, err, np.stack([hacc, hacc, 2.0 * hacc], axis=1))
        vh = np.hypot(vel_ned[:, 0], vel_ned[:, 1])
        speed = np.abs(vh + rng.standard_normal(n) * model.speed_sigma_mps)
        course = np.degrees(np.arctan2(vel_ned[:, 1], vel_ned[:, 0]))
        course += np.degrees(rng.standard_normal(n) * model.speed_sigma_mps / np.maximum(vh, 0.1))
        course = np.where(vh >= PHONE_COURSE_MIN_SPEED_MPS, np.mod(course, 360.0), np.nan)
        df[S.HACC] = hacc
        df[S.SPEED] = speed
        df[S.COURSE] = course
    else:
        err, sig, v_err, vsig = _receiver_errors(rng, t, model)
        df = _fix_frame(t, pos, lat, lon, err, sig)
        df[S.VEL[0]] = vel_ned[:, 0] + v_err[:, 0]
        df[S.VEL[1]] = vel_ned[:, 1] + v_err[:, 1]
        df[S.VEL[2]] = -vel_ned[:, 2] + v_err[:, 2]
        for j, c in enumerate(S.VEL_SIGMA):
            df[c] = vsig[j]
    keep = ~_in_windows(t, outages)
    return S.validate_gnss(df.loc[keep].reset_index(drop=True), source=f"simulated GNSS ({model.name})")


# --- real-error transplant ---------------------------------------------------------------------------------------

def _interp_reference(ref: pd.DataFrame, t: np.ndarray):
    """Reference ECEF position (n, 3) and NED velocity (n, 3) or None, linearly interpolated at ``t``."""
    rt = ref[S.T].to_numpy(float)
    p = frames.lla_to_ecef(ref[S.LAT].to_numpy(float) * DEG, ref[S.LON].to_numpy(float) * DEG,
                           ref[S.H].to_numpy(float))
    pos = np.stack([np.interp(t, rt, p[:, j]) for j in range(3)], axis=1)
    vel = None
    if all(c in ref.columns for c in S.VEL):
        vel = np.stack([np.interp(t, rt, ref[c].to_numpy(float)) for c in S.VEL], axis=1)
    return pos, vel


def error_series(fixes: pd.DataFrame, ref: pd.DataFrame) -> pd.DataFrame:
    """Errors of real fixes against a reference: ``t_s``, ``err_east_m``, ``err_north_m``, ``err_up_m`` (local
    ENU at the reference), the fixes' sigma columns, and velocity errors ``err_vel_north_mps`` … when both have
    velocity. Fixes outside the reference's time span are dropped.
    """
    rt = ref[S.T].to_numpy(float)
    t_all = fixes[S.T].to_numpy(float)
    inside = (t_all >= rt[0]) & (t_all <= rt[-1])
    fx = fixes.loc[inside].reset_index(drop=True)
    t = fx[S.T].to_numpy(float)
    ref_pos, ref_vel = _interp_reference(ref, t)
    lat, lon, _ = frames.ecef_to_lla(ref_pos)
    fix_pos = frames.lla_to_ecef(fx[S.LAT].to_numpy(float) * DEG, fx[S.LON].to_numpy(float) * DEG,
                                 fx[S.H].to_numpy(float))
    err_ned = np.einsum("nij,nj->ni", frames.R_ned_ecef(lat, lon), fix_pos - ref_pos)
    out = pd.DataFrame({S.T: t, "err_east_m": err_ned[:, 1], "err_north_m": err_ned[:, 0],
                        "err_up_m": -err_ned[:, 2]})
    for c in S.POS_SIGMA:
        out[c] = fx[c].to_numpy(float)
    if ref_vel is not None and all(c in fx.columns for c in S.VEL):
        for c, j in zip(S.VEL, range(3)):
            out[f"err_{c}"] = fx[c].to_numpy(float) - ref_vel[:, j]
        for c in S.VEL_SIGMA:
            if c in fx.columns:
                out[c] = fx[c].to_numpy(float)
    return out


def transplant_errors(traj: Trajectory, series: pd.DataFrame, t_first_fix_s: float, lever_arm_b_m=None
                      ) -> pd.DataFrame:
    """Fixes on ``traj`` carrying the errors of ``series`` (from :func:`error_series`), epoch by epoch.

    The series' first epoch maps to ``t_first_fix_s``; its time offsets (and so its gaps) are kept; epochs beyond
    the trajectory's end are dropped. Sigmas and velocity errors (when present) are copied.
    """
    ts = series[S.T].to_numpy(float)
    t = t_first_fix_s + (ts - ts[0])
    keep = (t >= traj.t_start_s) & (t <= traj.t_end_s)
    t, ser = t[keep], series.loc[keep].reset_index(drop=True)
    pos, vel_ned, (lat, lon, _) = antenna_truth(traj, t, lever_arm_b_m)
    err = ser[["err_east_m", "err_north_m", "err_up_m"]].to_numpy(float)
    df = _fix_frame(t, pos, lat, lon, err, ser[S.POS_SIGMA].to_numpy(float))
    if all(f"err_{c}" in ser.columns for c in S.VEL):
        df[S.VEL[0]] = vel_ned[:, 0] + ser[f"err_{S.VEL[0]}"].to_numpy(float)
        df[S.VEL[1]] = vel_ned[:, 1] + ser[f"err_{S.VEL[1]}"].to_numpy(float)
        df[S.VEL[2]] = -vel_ned[:, 2] + ser[f"err_{S.VEL[2]}"].to_numpy(float)
        for c in S.VEL_SIGMA:
            if c in ser.columns:
                df[c] = ser[c].to_numpy(float)
    return S.validate_gnss(df, source="transplanted GNSS errors")


@dataclass(frozen=True)
class FixErrorStats:
    """Horizontal/vertical error statistics of fixes against a truth [m] and their gaps [s]."""
    n: int
    horiz_rms_m: float
    horiz_p50_m: float
    horiz_p95_m: float
    horiz_max_m: float
    vert_rms_m: float
    gaps_s: tuple


def fix_error_stats(fixes: pd.DataFrame, truth: pd.DataFrame, gap_factor: float = 1.5) -> FixErrorStats:
    """Statistics of ``fixes`` minus ``truth`` (linearly interpolated); gaps longer than ``gap_factor`` × median
    Δt of the fixes."""
    e = error_series(fixes, truth)
    hz = np.hypot(e["err_east_m"].to_numpy(), e["err_north_m"].to_numpy())
    up = e["err_up_m"].to_numpy()
    d = np.diff(fixes[S.T].to_numpy(float))
    gaps = tuple(float(g) for g in d[d > gap_factor * np.median(d)]) if d.size else ()
    return FixErrorStats(int(hz.size), float(np.sqrt(np.mean(hz**2))), float(np.percentile(hz, 50)),
                         float(np.percentile(hz, 95)), float(hz.max()), float(np.sqrt(np.mean(up**2))), gaps)
