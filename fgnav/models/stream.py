"""The epoch/measurement stream: which measurements occur when. Every backend consumes the same epochs.

``iter_epochs(dataset, cfg, t_start_s)`` yields :class:`Epoch` objects in time order. An epoch is an IMU segment
(:class:`ImuSegment`, the IMU data over (t_previous_epoch, t_epoch]) plus the measurements valid at its end.

Epoch times
    - every available GNSS fix (``Dataset.gnss_available()``, i.e. injected outages removed) after ``t_start_s``;
    - constraint slots: a grid at ``aiding.constraints.rate_hz`` from ``t_start_s``; a grid time is dropped when a
      GNSS fix falls in its slot [t_k, t_k + 1/rate) (the fix carries the constraints instead);
    - the end of the IMU data (so that every IMU sample belongs to a segment).
Measurements at an epoch
    - GNSS fix: :class:`GnssPosMeas` (``use_position``) and :class:`GnssVelMeas` (``use_velocity`` and the fix has
      velocity). Sigmas: ``max(reported × scale, floor)``; with ``aiding.gnss.full_covariance`` also the full NED
      covariance (:func:`full_covariances_ned`: these sigmas with the receiver's correlations).
    - ZUPT (:class:`ZuptMeas`) if ``zupt``: at a GNSS fix whose horizontal speed is below ``zupt_gnss_speed_mps``
      (the thesis's rule; the ZUPT then replaces that fix's velocity update; with ``zupt_gnss_requires_imu_still``
      the IMU stillness detector must agree), or, if ``zupt_imu``, at the first epoch of
      each constraint slot when the IMU stillness detector flags the sample containing the epoch time. Backends
      apply an ``imu_still`` ZUPT only while their own speed is below ``zupt_imu_max_speed_mps`` (a vibration-free
      steady drive looks still to an IMU).
    - NHC (:class:`NhcMeas`) and height (:class:`HeightMeas`, value filled by the backend) at the first epoch of each
      constraint slot, when the policy allows: ``always``; ``thesis`` = only inside GNSS outages (no available fix in
      the last 1.5 GNSS intervals); ``off`` = never. NHC is skipped at epochs with a ZUPT.
      ``force_nhc=True`` (used by backends that estimate mounting angles and need NHC as a calibration measurement)
      applies NHC at every slot regardless of the policy.
    - External heading (:class:`HeadingMeas`) at GNSS fixes when ``heading`` is on and the GNSS frame has
      ``heading_deg`` and ``sigma_heading_deg`` columns (dual antenna, magnetometer heading ...).
    - Odometer speed (:class:`OdometerMeas`) at the first epoch of each constraint slot when ``aiding.odometer.use``
      and the dataset has an odometer: the speed linearly interpolated at the epoch time × ``scale``, sigma
      ``sigma_mps``; none where the bracketing samples are more than ``max_gap_s`` apart or outside the record.
    - A walker's step speed (:class:`StepSpeedMeas`, :mod:`fgnav.models.steps`) at the first epoch of each
      constraint slot inside a GNSS outage when ``aiding.steps.use``, the IMU is not still and the walker has a
      gait and a stride reference; its sigma grows with the updates since the last fix (a shared stride error).

IMU segments follow the convention that row k holds the mean rate over (t[k-1], t[k]]; an epoch time that falls
inside a sample interval splits that interval into two sub-steps with the same mean rates (exact for increments).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np

from .. import schema as S
from ..config import Config
from ..constants import DEG
from ..covariance import covariance_neu
from ..types import Dataset
from .gnss_error import gm_fraction
from .measurements import (GnssPosMeas, GnssVelMeas, HeadingMeas, HeightMeas, NhcMeas, OdometerMeas, StepSpeedMeas,
                           ZuptMeas)
from .stillness import detect_stillness
from .steps import StepSpeed

#: time stamps closer than this are the same instant [s]
T_EPS_S = 1e-6


@dataclass
class ImuSegment:
    """IMU data over (t_start_s, t_end_s] as sub-steps.

    Attributes
    ----------
    t_start_s, t_end_s : interval
    t_s : (m,) end time of each sub-step
    dt_s : (m,) length of each sub-step [s]
    gyro_radps : (m, 3) mean angular rate over each sub-step, body FRD (raw, uncorrected)
    acc_mps2 : (m, 3) mean specific force over each sub-step, body FRD (raw)
    rows : (m,) IMU DataFrame row of each sub-step
    """

    t_start_s: float
    t_end_s: float
    t_s: np.ndarray
    dt_s: np.ndarray
    gyro_radps: np.ndarray
    acc_mps2: np.ndarray
    rows: np.ndarray

    @property
    def n(self) -> int:
        return int(self.dt_s.size)


@dataclass
class Epoch:
    """One epoch: the IMU segment ending at ``t_s`` and the measurements at ``t_s``.

    Attributes
    ----------
    t_s : epoch time
    segment : IMU data since the previous epoch
    measurements : list of measurement objects (:mod:`fgnav.models.measurements`)
    gnss : a GNSS fix is at this epoch
    outage : no GNSS fix within the last 1.5 GNSS intervals (thesis policy's outage)
    still : the IMU stillness detector flags this time
    """

    t_s: float
    segment: ImuSegment
    measurements: list = field(default_factory=list)
    gnss: bool = False
    outage: bool = False
    still: bool = False


@dataclass
class GnssTable:
    """Available GNSS fixes as arrays (for alignment and the stream).

    t_s (n,); lat_rad, lon_rad, h_m (n,); sigma_ned_m (n, 3); vel_ned_mps (n, 3) NaN where absent;
    sigma_vel_ned_mps (n, 3); speed_mps (n,) horizontal speed (reported, or from the velocity), NaN where unknown.
    """

    t_s: np.ndarray
    lat_rad: np.ndarray
    lon_rad: np.ndarray
    h_m: np.ndarray
    sigma_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    sigma_vel_ned_mps: np.ndarray
    speed_mps: np.ndarray
    heading_rad: np.ndarray | None = None
    sigma_heading_rad: np.ndarray | None = None
    #: (n, 3, 3) full NED position / velocity covariances (``aiding.gnss.full_covariance``), else None
    cov_ned_m2: np.ndarray | None = None
    cov_vel_ned_mps2: np.ndarray | None = None

    @property
    def n(self) -> int:
        return int(self.t_s.size)

    @property
    def has_velocity(self) -> np.ndarray:
        return np.all(np.isfinite(self.vel_ned_mps), axis=1)


def fix_position_sigmas(gnss, gnss_cfg) -> np.ndarray:
    """(n, 3) north/east/up position sigmas [m] of the fixes frame ``gnss`` as the estimators use them: the
    reported sigmas × ``pos_sigma_scale``, floored at ``pos_sigma_floor_m`` (``gnss_cfg``: ``aiding.gnss``)."""
    sig = gnss[S.POS_SIGMA].to_numpy(float)
    return np.maximum(sig * gnss_cfg.pos_sigma_scale, gnss_cfg.pos_sigma_floor_m)


def gnss_table(dataset: Dataset, cfg: Config) -> GnssTable:
    """The available GNSS fixes with the configured sigma floors and scales applied."""
    g = dataset.gnss_available()
    gc = cfg.aiding.gnss
    n = len(g)
    t = g[S.T].to_numpy(float)
    sig = fix_position_sigmas(g, gc)  # north, east, up -> NED magnitudes are the same
    if all(c in g.columns for c in S.VEL):
        v = g[S.VEL].to_numpy(float) * np.array([1.0, 1.0, -1.0])  # up -> down
        if all(c in g.columns for c in S.VEL_SIGMA):
            sv = g[S.VEL_SIGMA].to_numpy(float)
            sv = np.where(np.isfinite(sv), sv, gc.vel_sigma_default_mps)
        else:
            sv = np.full((n, 3), gc.vel_sigma_default_mps)
        sv = np.maximum(sv * gc.vel_sigma_scale, gc.vel_sigma_floor_mps)
    else:
        v = np.full((n, 3), np.nan)
        sv = np.full((n, 3), np.nan)
    if S.SPEED in g.columns:
        speed = g[S.SPEED].to_numpy(float)
        speed = np.where(np.isfinite(speed), speed, np.hypot(v[:, 0], v[:, 1]))
    else:
        speed = np.hypot(v[:, 0], v[:, 1])
    hd = shd = None
    if "heading_deg" in g.columns and "sigma_heading_deg" in g.columns:
        hd = g["heading_deg"].to_numpy(float) * DEG
        shd = g["sigma_heading_deg"].to_numpy(float) * DEG
    cov_p = cov_v = None
    if gc.full_covariance:
        cov_p, cov_v = full_covariances_ned(g, sig, sv)
    return GnssTable(t, g[S.LAT].to_numpy(float) * DEG, g[S.LON].to_numpy(float) * DEG, g[S.H].to_numpy(float),
                     sig, v, sv, speed, hd, shd, cov_p, cov_v)


#: correlation matrices whose smallest eigenvalue is below this fall back to the identity (diagonal) [-]
MIN_CORRELATION_EIGENVALUE = 1e-6


def with_sigmas(P: np.ndarray, sig: np.ndarray) -> np.ndarray:
    """Covariances (n, 3, 3) with the correlations of ``P`` (n, 3, 3) and the standard deviations ``sig`` (n, 3).

    Rows whose correlations are not finite or not positive definite fall back to diagonal.
    """
    d = np.sqrt(np.maximum(np.einsum("nii->ni", P), 1e-300))
    C = P / (d[:, :, None] * d[:, None, :])
    C[~np.all(np.isfinite(C), axis=(1, 2))] = np.eye(3)
    C = np.clip(C, -1.0, 1.0)
    C[:, np.arange(3), np.arange(3)] = 1.0
    C[np.linalg.eigvalsh(C)[:, 0] <= MIN_CORRELATION_EIGENVALUE] = np.eye(3)
    return C * sig[:, :, None] * sig[:, None, :]


def full_covariances_ned(g, sig_ned_m: np.ndarray, sig_vel_ned_mps: np.ndarray):
    """Full NED covariances of the fixes ``g`` from the RTKLIB correlation columns (:func:`fgnav.covariance.
    covariance_neu`; NEU -> NED flips the sign of the north-up and east-up terms), with the standard deviations
    ``sig_ned_m``, ``sig_vel_ned_mps`` (n, 3) (floors and scales applied).

    Returns (position (n, 3, 3) [m²] or None, velocity (n, 3, 3) [(m/s)²] or None): None where the fixes have no
    correlation columns (or, for velocity, no finite sigmas).
    """
    F = np.diag([1.0, 1.0, -1.0])
    cov_p = cov_v = None
    if all(c in g.columns for c in ("sdne_m", "sdeu_m", "sdun_m")):
        cov_p = with_sigmas(F @ covariance_neu(g) @ F, sig_ned_m)
    if (all(c in g.columns for c in ("sdvne_mps", "sdveu_mps", "sdvun_mps", *S.VEL_SIGMA))
            and np.all(np.isfinite(sig_vel_ned_mps))):
        cov_v = with_sigmas(F @ covariance_neu(g, velocity=True) @ F, sig_vel_ned_mps)
    return cov_p, cov_v


def imu_arrays(dataset: Dataset):
    """(t_s (n,), gyro_radps (n, 3), acc_mps2 (n, 3)) as contiguous float arrays."""
    imu = dataset.imu
    return (np.ascontiguousarray(imu[S.T].to_numpy(float)), np.ascontiguousarray(imu[S.GYRO].to_numpy(float)),
            np.ascontiguousarray(imu[S.ACC].to_numpy(float)))


def imu_segment(t: np.ndarray, gyro: np.ndarray, acc: np.ndarray, t_a: float, t_b: float) -> ImuSegment:
    """The IMU sub-steps covering (t_a, t_b] (see module docstring); rows outside the IMU record are dropped."""
    n = t.size
    a = int(np.searchsorted(t, t_a + T_EPS_S, side="right"))   # first row ending after t_a
    b = int(np.searchsorted(t, t_b - T_EPS_S, side="left"))    # row containing t_b
    a = max(a, 1)
    b = min(b, n - 1)
    if b < a:
        empty = np.zeros(0)
        return ImuSegment(t_a, t_b, empty, empty, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, int))
    rows = np.arange(a, b + 1)
    start = np.maximum(t[rows - 1], t_a)
    end = np.minimum(t[rows], t_b)
    dt = end - start
    keep = dt > T_EPS_S
    rows, end, dt = rows[keep], end[keep], dt[keep]
    return ImuSegment(t_a, t_b, end, dt, gyro[rows], acc[rows], rows)


def odometer_speed(dataset: Dataset, cfg: Config):
    """``speed(t_s) -> float | None``: the dataset's odometer speed [m/s] linearly interpolated at ``t_s`` × ``aiding.
    odometer.scale`` (None: no sample within ``max_gap_s`` on both sides); None when there is no odometer to use."""
    oc = cfg.aiding.odometer
    odo = dataset.odometer
    if not oc.use:
        return None
    if odo is None or len(odo) == 0:
        warnings.warn("aiding.odometer.use is on but the dataset has no odometer (Dataset.odometer): no odometer "
                      "updates", stacklevel=3)
        return None
    odo = S.validate_odometer(odo, source=f"{dataset.name}: odometer")
    t = odo[S.T].to_numpy(float)
    v = odo["speed_mps"].to_numpy(float)

    def speed(t_s: float) -> float | None:
        j = int(np.searchsorted(t, t_s, side="right"))
        if j == 0:
            return None
        if j == t.size:
            return float(v[-1] * oc.scale) if abs(t_s - t[-1]) < T_EPS_S else None
        if t[j] - t[j - 1] > oc.max_gap_s:
            return None
        u = (t_s - t[j - 1]) / (t[j] - t[j - 1])
        return float(((1.0 - u) * v[j - 1] + u * v[j]) * oc.scale)

    return speed


def _epoch_times(t_fix_s: np.ndarray, t0: float, t_end: float, slot_dt: float):
    """(times [s], is_fix, fix_row) of the epochs after ``t0``: every fix inside (t0, t_end], a constraint slot
    every ``slot_dt`` [s] where no fix falls, and a last epoch at ``t_end`` (every IMU sample is processed);
    ``fix_row`` indexes ``t_fix_s`` (−1 for a slot)."""
    gi = np.flatnonzero((t_fix_s > t0 + T_EPS_S) & (t_fix_s <= t_end + T_EPS_S))
    t_g = t_fix_s[gi]
    grid = t0 + slot_dt * np.arange(1, int(np.floor((t_end - t0) / slot_dt)) + 1)
    if t_g.size:
        k = np.searchsorted(t_g, grid - T_EPS_S, side="left")
        has_fix = (k < t_g.size) & (t_g[np.minimum(k, t_g.size - 1)] < grid + slot_dt - T_EPS_S)
        grid = grid[~has_fix]
    last = [t_end] if max(t_g.max() if t_g.size else t0, grid.max() if grid.size else t0) < t_end - T_EPS_S else []
    times = np.concatenate([t_g, grid, last])
    is_fix = np.concatenate([np.ones(t_g.size, bool), np.zeros(grid.size + len(last), bool)])
    fix_row = np.concatenate([gi, -np.ones(grid.size + len(last), int)])
    order = np.argsort(times, kind="stable")
    return times[order], is_fix[order], fix_row[order]


def iter_epochs(dataset: Dataset, cfg: Config, t_start_s: float | None = None, still: np.ndarray | None = None,
                force_nhc: bool = False, info: dict | None = None, arrays: tuple | None = None):
    """Yield the :class:`Epoch` sequence from ``t_start_s`` (default: the first IMU time) to the end of the IMU data.

    Parameters
    ----------
    dataset, cfg : inputs and run configuration (``aiding`` section)
    t_start_s : start of the first segment (the alignment time)
    still : (n_imu,) precomputed stillness flags (default: :func:`detect_stillness`)
    force_nhc : apply NHC at every constraint slot regardless of the policy (mounting calibration)
    info : if given, filled with counts per measurement kind and the stream choices
    arrays : :func:`imu_arrays` of the dataset, if the caller has them already (one copy of the IMU, not two)
    """
    t, gyro, acc = imu_arrays(dataset) if arrays is None else arrays
    g = gnss_table(dataset, cfg)
    gc, cc = cfg.aiding.gnss, cfg.aiding.constraints
    t0 = float(t[0]) if t_start_s is None else float(t_start_s)
    t_end = float(t[-1])
    if still is None:
        lat0 = float(g.lat_rad[0]) if g.n else 0.0
        h0 = float(g.h_m[0]) if g.n else 0.0
        still = detect_stillness(dataset.imu, cc, lat0, h0)
    gnss_dt = float(np.median(np.diff(g.t_s))) if g.n > 1 else 1.0
    outage_gap = 1.5 * gnss_dt

    slot_dt = 1.0 / cc.rate_hz
    times, is_fix, fix_row = _epoch_times(g.t_s, t0, t_end, slot_dt)

    policy = cc.policy
    has_heading = g.heading_rad is not None
    if cc.heading and not has_heading:
        warnings.warn("aiding.constraints.heading is on but the GNSS data have no heading_deg/sigma_heading_deg "
                      "columns: no heading updates", stacklevel=2)
    odo_speed = odometer_speed(dataset, cfg)
    steps = (StepSpeed(t, acc, g.t_s, g.lat_rad, g.lon_rad, g.speed_mps, cfg.aiding.steps.sigma_cycle_mps)
             if cfg.aiding.steps.use else None)
    n_steps_in_outage = 0
    counts: dict[str, int] = {}
    last_slot = -1
    t_prev = t0
    all_fix_t = g.t_s
    gm_share = gm_fraction(gc)      # correlated_error = "reported": the fixes' Gauss-Markov share
    has_velocity = g.has_velocity   # (n_fix,) once: the property evaluates every fix
    for te, fix, row in zip(times.tolist(), is_fix.tolist(), fix_row.tolist()):
        seg = imu_segment(t, gyro, acc, t_prev, te)
        t_prev = te
        meas = []
        k_imu = min(int(np.searchsorted(t, te - T_EPS_S, side="left")), t.size - 1)
        is_still = bool(still[k_imu])
        j = int(np.searchsorted(all_fix_t, te + T_EPS_S, side="right")) - 1
        outage = (j < 0) or (te - all_fix_t[j] > outage_gap)
        zupt = False
        if fix:
            slow = bool(np.isfinite(g.speed_mps[row]) and g.speed_mps[row] < cc.zupt_gnss_speed_mps
                        and (is_still or not cc.zupt_gnss_requires_imu_still))
            if gc.use_position:
                meas.append(GnssPosMeas(te, float(g.lat_rad[row]), float(g.lon_rad[row]), float(g.h_m[row]),
                                        g.sigma_ned_m[row].copy(),
                                        cov_ned_m2=None if g.cov_ned_m2 is None else g.cov_ned_m2[row].copy(),
                                        gm_fraction=gm_share))
            if cc.zupt and slow:
                meas.append(ZuptMeas(te, cc.zupt_sigma_mps, "gnss_speed"))
                zupt = True
            elif gc.use_velocity and has_velocity[row]:
                meas.append(GnssVelMeas(te, float(g.lat_rad[row]), float(g.lon_rad[row]), g.vel_ned_mps[row].copy(),
                                        g.sigma_vel_ned_mps[row].copy(), cov_ned_mps2=None if g.cov_vel_ned_mps2
                                        is None else g.cov_vel_ned_mps2[row].copy()))
            if cc.heading and has_heading and np.isfinite(g.heading_rad[row]):
                meas.append(HeadingMeas(te, float(g.heading_rad[row]), float(g.sigma_heading_rad[row])))
        slot = int(np.floor((te - t0) / slot_dt + 1e-9))
        if slot != last_slot:
            last_slot = slot
            if cc.zupt and cc.zupt_imu and is_still and not zupt:
                meas.append(ZuptMeas(te, cc.zupt_sigma_mps, "imu_still"))
            allowed = policy == "always" or (policy == "thesis" and outage)
            if cc.nhc and not zupt and (allowed or force_nhc):
                meas.append(NhcMeas(te, cc.nhc_sigma_lateral_mps, cc.nhc_sigma_vertical_mps))
            if cc.height and allowed:
                meas.append(HeightMeas(te))
            speed = odo_speed(te) if odo_speed is not None else None
            if speed is not None and np.isfinite(speed):
                meas.append(OdometerMeas(te, speed, cfg.aiding.odometer.sigma_mps))
            n_steps_in_outage = n_steps_in_outage if outage else 0
            step = steps.at(te, n_steps_in_outage + 1) if steps is not None and outage and not is_still else None
            if step is not None:
                n_steps_in_outage += 1
                meas.append(StepSpeedMeas(te, *step))
        if info is not None:
            for m in meas:
                key = m.kind if m.kind != "zupt" else f"zupt_{m.source}"
                counts[key] = counts.get(key, 0) + 1
            info["measurement_counts"] = counts
        yield Epoch(te, seg, meas, bool(fix), bool(outage), is_still)
    if info is not None:
        info["measurement_counts"] = counts
        info["constraint_policy"] = policy
        info["nhc_forced_for_calibration"] = bool(force_nhc)


__all__ = ["ImuSegment", "Epoch", "GnssTable", "fix_position_sigmas", "gnss_table", "imu_arrays", "imu_segment", "iter_epochs", "odometer_speed", "T_EPS_S"]
