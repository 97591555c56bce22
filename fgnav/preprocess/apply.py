"""Apply the configured smartphone pre-processing (section ``[preprocess]``) to a loaded :class:`Dataset`.

:func:`prepare` runs the enabled steps in a fixed order and returns a NEW dataset (the input is not modified) and an
``info`` dict with every automatic choice (JSON-ready: floats, ints, strings, lists):

1. ``timebase``   — IMU Δt regularisation (:func:`fgnav.preprocess.timebase.regularize_imu`);
2. ``phone_gnss`` — velocity for phone fixes that carry only speed and course
   (:func:`fgnav.preprocess.phone_gnss.phone_fixes_to_gnss`, thesis §6.2.1);
3. ``clock``      — IMU–GNSS clock offset by cross-correlation (:func:`fgnav.preprocess.timebase.
   estimate_clock_offset`); with ``mode = "correct"`` the IMU stamps are moved onto the GNSS clock
   (``t_imu ← t_imu + offset``);
4. ``static``     — first static period (:func:`fgnav.preprocess.static_calibration.detect_static`), turn-on biases
   by thesis eqs. 4.16-4.17 with the coarse levelling (gyro: the static mean minus the Earth rate about the measured
   down axis, ``b_g = ω̄ − (−Ω sin φ) d_b``; the north Earth-rate part Ω cos φ stays in it, since the heading is
   unknown; accelerometer: only the component along gravity is observable), subtracted from every IMU row; white-
   noise densities of the static data by the thesis's 1-s variance method (eq. 4.8) recorded for comparison with
   ``[imu]``;
5. ``denoise``    — wavelet approximation of ``gyro_*``/``acc_*`` (:mod:`fgnav.preprocess.wavelet`), offline
   (zero phase) or causal (FIR, output re-stamped by its low-frequency delay);
6. ``magnetometer`` — calibration (sphere/ellipsoid), roll/pitch by causal accelerometer levelling (trailing mean
   of the specific force over ``level_window_s``, optionally after removing the vehicle acceleration derived from
   the last two GNSS fixes), tilt-compensated heading with declination (Groves eq. 6.7) at
   every GNSS fix, the quality test of :func:`fgnav.preprocess.magnetometer.magnetometer_quality` against the GNSS
   course at speed; only when it passes are ``heading_deg`` and ``sigma_heading_deg`` attached to the fixes
   (read by :func:`fgnav.models.stream.gnss_table`; ``aiding.constraints.heading`` turns their use on).
"""

from __future__ import annotations

import logging
from dataclasses import replace

import numpy as np
import pandas as pd

from .. import schema as S
from ..config import Config
from ..constants import DEG, OMEGA_IE_RADPS
from ..rotations import wrap_pi
from ..types import Dataset
from .phone_gnss import phone_fixes_to_gnss

# the step modules below import scipy.signal / scipy.optimize / pywt (~0.5 s): each step imports its module when it
# is on, so that a run with every step off (most configs) never loads them

log = logging.getLogger(__name__)

#: columns the epoch stream reads as an external heading at GNSS fixes
HEADING_COL, SIGMA_HEADING_COL = "heading_deg", "sigma_heading_deg"
#: datasheet units used in the recorded noise densities: rad/s/√Hz → deg/√h and m/s²/√Hz → m/s/√h
RAD_RTHZ_TO_DEG_RTHR = 60.0 / DEG
MPS2_RTHZ_TO_MPS_RTHR = 60.0


def _fs(imu: pd.DataFrame) -> float:
    return float(1.0 / np.median(np.diff(imu[S.T].to_numpy(float))))


def _has_velocity(gnss: pd.DataFrame) -> bool:
    return all(c in gnss.columns for c in S.VEL[:2]) and bool(np.isfinite(gnss[S.VEL[:2]].to_numpy(float)).any())


def _gnss_speed(gnss: pd.DataFrame) -> np.ndarray:
    if S.SPEED in gnss.columns:
        return gnss[S.SPEED].to_numpy(float)
    if _has_velocity(gnss):
        return np.hypot(gnss[S.VEL[0]].to_numpy(float), gnss[S.VEL[1]].to_numpy(float))
    return np.full(len(gnss), np.nan)


def _gnss_course_rad(gnss: pd.DataFrame) -> np.ndarray:
    """GNSS course [rad]: the velocity direction where a velocity exists, else the reported course, else NaN."""
    if _has_velocity(gnss):
        return np.arctan2(gnss[S.VEL[1]].to_numpy(float), gnss[S.VEL[0]].to_numpy(float))
    if S.COURSE in gnss.columns:
        return gnss[S.COURSE].to_numpy(float) * DEG
    return np.full(len(gnss), np.nan)


def _trailing_mean(x: np.ndarray, n: int) -> np.ndarray:
    """Mean of the last ``n`` rows (fewer at the start) of x (m, k): causal."""
    c = np.cumsum(np.vstack([np.zeros((1, x.shape[1])), x]), axis=0)
    idx = np.arange(1, x.shape[0] + 1)
    lo = np.maximum(idx - n, 0)
    return (c[idx] - c[lo]) / (idx - lo)[:, None]


# ----------------------------------------------------------------------------------------------------- steps


def _step_timebase(imu, c):
    from .timebase import regularize_imu  # noqa: PLC0415 (deferred: scipy/pywt, module comment)

    out, rep = regularize_imu(imu, c.method)
    return out, {"method": rep.method, "dt_s": rep.dt_s, "n_in": rep.n_in, "n_out": rep.n_out,
                 "n_dropped_filled": rep.n_dropped, "n_duplicate_removed": rep.n_duplicate,
                 "jitter_rms_s": rep.jitter_rms_s, "jitter_max_s": rep.jitter_max_s,
                 "wavelet_level": rep.wavelet_level}


def _step_phone_gnss(gnss, c, source):
    if _has_velocity(gnss):
        return gnss, {"applied": False, "reason": "fixes already carry a velocity"}
    if not (S.HACC in gnss.columns and S.SPEED in gnss.columns):
        return gnss, {"applied": False, "reason": f"fixes have no velocity and no {S.HACC}/{S.SPEED}"}
    out, rep = phone_fixes_to_gnss(gnss, c.course, "thesis" if c.pos_sigma == "keep" else c.pos_sigma,
                                   c.min_speed_mps, source=source, speed_sigma=c.speed_sigma)
    if c.pos_sigma == "keep":
        for col in S.POS_SIGMA:
            out[col] = gnss[col].to_numpy(float)
    for col in gnss.columns:  # keep anything else the reader provided
        if col not in out.columns:
            out[col] = gnss[col].to_numpy()
    return out, {"applied": True, "course_source": rep.course_source, "pos_sigma": c.pos_sigma,
                 "median_sigma_vel_h_mps": rep.median_sigma_vel_h_mps, "n_low_speed": rep.n_low_speed,
                 "speed_sigma": c.speed_sigma, "sigma_speed_estimated_mps": rep.sigma_speed_estimated_mps,
                 **({} if rep.correlation is None else {
                     "fix_error_tau_s": rep.correlation.tau_s,
                     "fix_error_correlated_fraction": rep.correlation.correlated_fraction,
                     "pos_sigma_factor": rep.correlation.sigma_factor, "correlation_fit_ok": rep.correlation.ok,
                     "fix_error_sigma_white_m": rep.correlation.sigma_white_m,
                     "fix_error_sigma_corr_m": rep.correlation.sigma_corr_m})}


def _step_clock(imu, gnss, c):
    from .timebase import estimate_clock_offset  # noqa: PLC0415 (deferred, as above)

    try:
        est = estimate_clock_offset(imu, gnss, c.signal, c.max_offset_s, min_speed_mps=c.min_speed_mps)
    except ValueError as e:
        return imu, {"mode": c.mode, "applied": False, "reason": str(e)}
    info = {"mode": c.mode, "offset_s": est.offset_s, "correlation": est.correlation, "signal": est.signal,
            "n_epochs": est.n_samples}
    at_edge = abs(est.offset_s) >= c.max_offset_s - 1e-9
    ok = est.correlation >= c.min_correlation and not at_edge
    info["applied"] = bool(c.mode == "correct" and ok)
    if c.mode == "correct" and not ok:
        info["reason"] = ("peak at the edge of the scanned range" if at_edge else
                          f"correlation {est.correlation:.2f} < min_correlation {c.min_correlation}")
    if info["applied"]:
        imu = imu.copy()
        imu[S.T] = imu[S.T].to_numpy(float) + est.offset_s
    return imu, info


def _step_static(imu, gnss, c):
    from .static_calibration import (  # noqa: PLC0415 (deferred, as above)
        coarse_level, detect_static, noise_density_1s, turn_on_biases)

    det = detect_static(imu, c.window_s, c.min_duration_s, threshold_factor=c.threshold_factor,
                        gnss=gnss if len(gnss) else None, zupt_speed_mps=c.gnss_speed_mps)
    t0 = float(imu[S.T].iloc[0])
    cand = [iv for iv in det.intervals if c.max_start_s <= 0 or iv[1] - t0 <= c.max_start_s]
    info = {"n_static_periods": len(det.intervals), "static_periods_s": [list(iv) for iv in det.intervals],
            "gyro_std_threshold_radps": det.gyro_std_threshold_radps,
            "acc_std_threshold_mps2": det.acc_std_threshold_mps2}
    if not cand or not c.seed_biases:
        info.update(applied=False, reason="no static period found" if not cand else "seed_biases is off")
        return _hold(imu, det, c, info), info
    iv = cand[0]
    lat = float(gnss[S.LAT].iloc[0]) * DEG if len(gnss) else 0.0
    h = float(gnss[S.H].iloc[0]) if len(gnss) else 0.0
    tob = turn_on_biases(imu, lat, h, iv)
    t = imu[S.T].to_numpy(float)
    sel = (t >= iv[0]) & (t <= iv[1])
    f_mean = imu.loc[sel, S.ACC].to_numpy(float).mean(axis=0)
    down_b = -f_mean / np.linalg.norm(f_mean)
    # vertical Earth rate (NED down component -Ω sin φ) along the measured down axis is not a bias
    b_g = tob.gyro_bias_radps - (-OMEGA_IE_RADPS * np.sin(lat)) * down_b
    b_a = tob.acc_bias_mps2
    out = imu.copy()
    out[S.GYRO] = imu[S.GYRO].to_numpy(float) - b_g
    out[S.ACC] = imu[S.ACC].to_numpy(float) - b_a
    fs = _fs(imu)
    wn_g = [float(np.ravel(noise_density_1s(imu.loc[sel, col].to_numpy(float), fs).density)[0]) for col in S.GYRO]
    wn_a = [float(np.ravel(noise_density_1s(imu.loc[sel, col].to_numpy(float), fs).density)[0]) for col in S.ACC]
    roll, pitch = coarse_level(f_mean)
    info.update(applied=True, period_s=list(iv), n_samples=tob.n_samples,
                gyro_bias_radps=b_g.tolist(), acc_bias_mps2=b_a.tolist(),
                gyro_bias_sigma_radps=tob.gyro_bias_sigma_radps.tolist(),
                acc_bias_sigma_mps2=tob.acc_bias_sigma_mps2.tolist(),
                unobservable=("accelerometer bias across gravity (absorbed by the tilt); north Earth rate "
                              f"{OMEGA_IE_RADPS * np.cos(lat) / DEG * 3600:.1f} deg/h left in the gyro bias"),
                roll_pitch_deg=[roll / DEG, pitch / DEG],
                gyro_white_deg_rthr=(np.asarray(wn_g) * RAD_RTHZ_TO_DEG_RTHR).tolist(),
                acc_white_mps_rthr=(np.asarray(wn_a) * MPS2_RTHZ_TO_MPS_RTHR).tolist())
    return _hold(out, det, c, info), info


def _hold(imu, det, c, info):
    """``static.hold_static``: every detected static period held at its mean (after the bias seeding)."""
    from .static_calibration import hold_static  # noqa: PLC0415 (deferred, as above)

    if not c.hold_static:
        return imu
    out, held = hold_static(imu, det.intervals, c.window_s)
    info.update(held_periods_s=held, held_s=float(sum(b - a for a, b in held)))
    return out


def _step_denoise(imu, c):
    from . import wavelet as wv  # noqa: PLC0415 (deferred, as above)

    cols = S.GYRO + S.ACC
    fs = _fs(imu)
    thr = c.threshold_hz or None
    if c.variant == "offline":
        levels = {col: c.level for col in cols} if c.level else None
        out, choices = wv.denoise_frame(imu, cols, fs, "kinematic", levels, thr, c.wavelet)
        return out, {"variant": "offline", "wavelet": c.wavelet, "fs_hz": fs,
                     "levels": {k: v.level for k, v in choices.items()},
                     "cutoff_hz": {k: v.cutoff_hz for k, v in choices.items()},
                     "threshold_hz": {k: v.threshold_hz for k, v in choices.items()},
                     "level_method": {k: v.method for k, v in choices.items()}, "delay_s": 0.0}
    # causal: one level for all channels (one re-stamping), chosen on the leading part of the record only
    t = imu[S.T].to_numpy(float)
    if c.level:
        level, per = c.level, {}
    else:
        lead = t <= t[0] + c.causal_selection_s if c.causal_selection_s > 0 else np.ones(t.size, bool)
        per = {col: wv.select_level_spectrum(imu.loc[lead, col].to_numpy(float), fs, thr).level for col in cols}
        level = min(per.values())  # the shallowest level keeps every signal's motion
    filt = wv.CausalWaveletFilter(level, fs, len(cols), c.wavelet)
    out = imu.copy()
    out[cols] = filt.process(imu[cols].to_numpy(float))
    out[S.T] = t - filt.delay_s
    return out, {"variant": "causal", "wavelet": c.wavelet, "fs_hz": fs, "level": level,
                 "levels_selected": per, "cutoff_hz": wv.cutoff_hz(level, fs), "delay_s": filt.delay_s,
                 "selection_s": c.causal_selection_s}


def _vehicle_acc_b(t_s: np.ndarray, gnss: pd.DataFrame, R_v_b) -> np.ndarray:
    """Causal vehicle acceleration in body axes (n, 3) [m/s²] at IMU times from the last two GNSS fixes.

    Vehicle frame: forward a = Δs/Δt (reported speed), lateral a = s · Δc/Δt (course rate), vertical 0; rotated
    into the body with R_v_b (identity when unknown). Zero before the second fix and where the course is unknown.
    """
    tg = gnss[S.T].to_numpy(float)
    sp = _gnss_speed(gnss)
    c = _gnss_course_rad(gnss)
    dt = np.diff(tg)
    a_fwd = np.concatenate([[0.0], np.diff(sp) / dt])
    c_rate = np.concatenate([[0.0], wrap_pi(np.diff(c)) / dt])
    a_lat = sp * c_rate
    a_v = np.column_stack([np.nan_to_num(a_fwd), np.nan_to_num(a_lat), np.zeros(tg.size)])
    j = np.searchsorted(tg, t_s, side="right") - 1
    out = np.where((j >= 1)[:, None], a_v[np.clip(j, 0, tg.size - 1)], 0.0)
    R = np.eye(3) if R_v_b is None else np.asarray(R_v_b, float)
    return out @ R  # a_b = R_v_bᵀ a_v, row-wise


def _step_magnetometer(imu, gnss, c, R_v_b=None):
    from . import magnetometer as mag  # noqa: PLC0415 (deferred: scipy.linalg, as above)

    if not all(col in imu.columns for col in S.MAG):
        return gnss, {"usable": False, "applied": False, "reasons": ["the IMU has no magnetometer columns"]}
    m_raw = imu[S.MAG].to_numpy(float)
    ok_rows = np.all(np.isfinite(m_raw), axis=1)
    if ok_rows.sum() < 10 or len(gnss) < 2:
        return gnss, {"usable": False, "applied": False, "reasons": ["too few magnetometer samples or fixes"]}
    try:
        cal = mag.fit_calibration(m_raw[ok_rows], c.model, c.expected_field_ut or None)
    except ValueError as e:
        return gnss, {"usable": False, "applied": False, "reasons": [f"calibration failed: {e}"]}
    t = imu[S.T].to_numpy(float)[ok_rows]
    f_b = imu[S.ACC].to_numpy(float)[ok_rows]
    if c.level_compensation:
        f_b = f_b - _vehicle_acc_b(t, gnss, R_v_b)  # f = a - g: what is left is the gravity reaction
    f_lvl = _trailing_mean(f_b, max(1, int(round(c.level_window_s * _fs(imu)))))
    vertical_fix = None
    if c.expected_field_ut > 0:
        # hard iron along the mean down axis u from the vertical field: d_b · (m_b - V - δ u) = B sin I
        # (least squares in δ over every sample; d_b = levelled down direction)
        d_b = -f_lvl / np.linalg.norm(f_lvl, axis=1)[:, None]
        u = d_b.mean(axis=0)
        u /= np.linalg.norm(u)
        b_down = c.expected_field_ut * np.sin(c.inclination_deg * DEG)
        r = np.einsum("ij,ij->i", d_b, m_raw[ok_rows] - cal.offset_ut) - b_down
        a = d_b @ u
        delta = float(np.dot(a, r) / np.dot(a, a))
        offset = cal.offset_ut + delta * u
        if cal.model == "sphere":  # the fitted radius belonged to the old centre: unit soft iron, field = mean |m - V|
            mags = np.linalg.norm(m_raw[ok_rows] - offset, axis=1)
            cal = replace(cal, offset_ut=offset, W_inv=np.eye(3), field_ut=float(mags.mean()),
                          residual_rel=float(np.sqrt(np.mean((mags - mags.mean()) ** 2)) / mags.mean()))
        else:
            cal = replace(cal, offset_ut=offset)
        vertical_fix = delta
    m_cal = cal.apply(m_raw[ok_rows])
    roll = np.arctan2(-f_lvl[:, 1], -f_lvl[:, 2])
    pitch = np.arctan2(f_lvl[:, 0], np.hypot(f_lvl[:, 1], f_lvl[:, 2]))
    psi = mag.tilt_compensated_heading(m_cal, roll, pitch, c.declination_deg * DEG)
    tg = gnss[S.T].to_numpy(float)
    inside = (tg >= t[0]) & (tg <= t[-1])
    # heading at the fix times: interpolate the unit vector (no wrap-around artefacts)
    psi_g = np.arctan2(np.interp(tg, t, np.sin(psi)), np.interp(tg, t, np.cos(psi)))
    ref = _gnss_course_rad(gnss)
    at_speed = inside & np.isfinite(ref) & (_gnss_speed(gnss) > c.reference_min_speed_mps)
    info = {"calibration_model": cal.model, "offset_ut": cal.offset_ut.tolist(), "W_inv": cal.W_inv.tolist(),
            "field_ut": cal.field_ut, "fit_residual_rel": cal.residual_rel, "condition": cal.condition,
            "declination_deg": c.declination_deg, "level_compensation": c.level_compensation,
            "vertical_hard_iron_shift_ut": vertical_fix,
            "n_reference_epochs": int(at_speed.sum())}
    if at_speed.sum() < 10:
        info.update(usable=False, applied=False,
                    reasons=[f"only {int(at_speed.sum())} GNSS fixes above {c.reference_min_speed_mps} m/s to test "
                             "the magnetometer against"])
        return gnss, info
    q = mag.magnetometer_quality(m_cal, psi_g[at_speed], tg[at_speed], ref[at_speed],
                                 expected_field_ut=c.expected_field_ut or None, calibration=cal,
                                 heading_rms_max_rad=c.max_heading_rms_deg * DEG)
    d = wrap_pi(psi_g[at_speed] - ref[at_speed])
    info.update(usable=q.usable, reasons=q.reasons, quality=q.metrics,
                mean_offset_from_course_deg=float(np.arctan2(np.mean(np.sin(d)), np.mean(np.cos(d))) / DEG))
    if not q.usable:
        info["applied"] = False
        return gnss, info
    # the sigma is never below the measured scatter about the GNSS course
    sigma_deg = max(c.sigma_heading_deg, q.metrics.get("heading_rms_rad", 0.0) / DEG)
    out = gnss.copy()
    out[HEADING_COL] = np.where(inside, np.mod(psi_g / DEG, 360.0), np.nan)
    out[SIGMA_HEADING_COL] = np.where(inside, sigma_deg, np.nan)
    info.update(applied=True, sigma_heading_deg=sigma_deg, n_headings=int(inside.sum()))
    return out, info


# ------------------------------------------------------------------------------------------------------ API


def prepare(dataset: Dataset, cfg: Config) -> tuple[Dataset, dict]:
    """Apply ``cfg.preprocess`` to ``dataset``.

    Returns
    -------
    (dataset, info) : a new :class:`Dataset` (the input is untouched; with every step off it is the input itself)
        and a dict with one entry per enabled step holding its automatic choices (wavelet levels, clock offset,
        static period and biases, magnetometer verdict ...). ``info`` is also stored in ``dataset.meta
        ["preprocess"]`` of the returned dataset; a dataset that already has that entry is returned as it is
        (preparing twice would, e.g., remove the turn-on biases twice).
    """
    if "preprocess" in dataset.meta:  # already prepared (a dataset reused from an earlier run)
        return dataset, dataset.meta["preprocess"]
    pc = cfg.preprocess
    info: dict = {}
    imu, gnss = dataset.imu, dataset.gnss
    src = dataset.name
    if pc.timebase.method != "off":
        imu, info["timebase"] = _step_timebase(imu, pc.timebase)
    if pc.phone_gnss.derive_velocity:
        gnss, info["phone_gnss"] = _step_phone_gnss(gnss, pc.phone_gnss, src)
    if pc.clock.mode != "off":
        imu, info["clock"] = _step_clock(imu, gnss, pc.clock)
    if pc.static.seed_biases or pc.static.hold_static:
        imu, info["static"] = _step_static(imu, gnss, pc.static)
    if pc.denoise.enabled:
        imu, info["denoise"] = _step_denoise(imu, pc.denoise)
    if pc.magnetometer.heading:
        gnss, info["magnetometer"] = _step_magnetometer(imu, gnss, pc.magnetometer, dataset.R_v_b)
    if not info:
        return dataset, info
    for k, v in info.items():
        log.info("preprocess %s: %s", k, {kk: vv for kk, vv in v.items() if not isinstance(vv, (list, dict))})
    imu = S.validate_imu(imu.reset_index(drop=True), source=f"{src} (preprocessed)", report_gaps=False,
                         check_units=False)
    out = replace(dataset, imu=imu, gnss=gnss.reset_index(drop=True), meta={**dataset.meta, "preprocess": info})
    return out, info
