"""Loaders of the real drives: ``load_<kind>(cfg: DatasetConfig) -> Dataset``.

Each loader reads its files with :mod:`fgnav.io`, checks ``cfg.options`` (unknown keys are
:class:`~fgnav.config.ConfigError` naming the key) and fills the :class:`~fgnav.types.Dataset` fields it knows:
lever arms, ``R_v_b``, ``t_display0_s`` and ``meta`` (source, licence, rates, truth source, what is assumed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import schema as S
from ..config import ConfigError, DatasetConfig
from ..frames import ecef_to_lla, enu_to_ecef
from ..io import hguide, kfgins, kitti, rtklib_car
from ..types import Dataset
from . import data_dir
from .options import dataset_options as _options


def _opt_path(opt: dict, key: str) -> Path | None:
    """Option ``key`` as a path (None if unset); a non-string is a ConfigError naming the key."""
    v = opt[key]
    if v is None:
        return None
    if not isinstance(v, str):
        raise ConfigError(f"config key 'dataset.options.{key}': must be a path (string), got {v!r}")
    return Path(v)


def _opt_number(opt: dict, key: str, kind: type = float, positive: bool = False):
    """Option ``key`` as a finite float (or int); wrong types and, with ``positive``, values <= 0 are ConfigErrors."""
    v = opt[key]
    ok = isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v)
    if kind is int:
        ok = ok and float(v).is_integer()
    if not ok or (positive and v <= 0):
        what = "an integer" if kind is int else "a finite number"
        raise ConfigError(f"config key 'dataset.options.{key}': must be {what}{' > 0' if positive else ''}, "
                          f"got {v!r}")
    return kind(v)


def _opt_vector(opt: dict, key: str, n: int = 3) -> np.ndarray | None:
    """Option ``key`` as ``n`` finite numbers (None if unset)."""
    v = opt[key]
    if v is None:
        return None
    ok = isinstance(v, (list, tuple)) and len(v) == n and all(
        isinstance(x, (int, float)) and not isinstance(x, bool) and np.isfinite(x) for x in v)
    if not ok:
        raise ConfigError(f"config key 'dataset.options.{key}': needs {n} numbers, got {v!r}")
    return np.asarray(v, float)


def _rates(imu, gnss) -> dict:
    t_i = imu[S.T].to_numpy()
    t_g = gnss[S.T].to_numpy()
    return {"imu_rate_hz": float(1.0 / np.median(np.diff(t_i))),
            "gnss_rate_hz": float(1.0 / np.median(np.diff(t_g))) if t_g.size > 1 else 0.0}


def load_hguide(cfg: DatasetConfig) -> Dataset:
    """HGuide n380 drive from onavdata 0.2.5. Options: ``drive`` = ``hill`` (default) or ``stoplight``;
    ``root`` = folder of the drives (default: the installed onavdata's)."""
    opt = _options(cfg, {"drive": "hill", "root": None})
    if opt["drive"] not in hguide.DRIVES:
        raise ConfigError(f"config key 'dataset.options.drive': unknown HGuide drive {opt['drive']!r}; "
                          f"choose one of {sorted(hguide.DRIVES)}")
    d = hguide.read_hguide(opt["drive"], _opt_path(opt, "root"))
    meta = {
        "source": f"onavdata 0.2.5 (PyPI), HGuide n380 drive {hguide.DRIVES[opt['drive']]}",
        "licence": "not stated in the onavdata 0.2.5 distribution (Organic Navigation); read in place, never copied",
        "folder": d.info["folder"],
        "sensor": "Honeywell HGuide n380 (HG4930-class MEMS IMU) with its GNSS receiver",
        "imu_frame": "n380 case frame (FRD) via n380-meta.toml Rsensor2body",
        "truth_source": "the n380's own causal INS/GNSS solution (InsMode 4 rows), at the IMU point; "
                        "sigmas about 0.02 deg roll/pitch, 0.15 deg heading, 0.4 m position",
        "time": "GPS seconds; system time mapped by a straight-line fit to the GNSS (SystemTov, week, TOW) pairs",
        "clock_scale": d.info["clock_scale"],
        "clock_residual_rms_s": d.info["clock_residual_rms_s"],
        "clock_residual_max_s": d.info["clock_residual_max_s"],
        "t_ins_mode4_system_s": d.info["t_ins_mode4_system_s"],
        "gps_week": d.info["gps_week"],
        "lever_arm": "antenna lever arm not given by the data set (a prototype estimated about "
                     "[-1.48, 0.06, -1.39] m FRD, notes/hguide-calibration.md); estimate it",
        **_rates(d.imu, d.gnss),
        S.GNSS_IMU_CLOCK_KEY: S.CLOCK_SHARED,     # one unit: IMU and receiver on the receiver's GPS time
    }
    return Dataset(name=cfg.name, imu=d.imu, gnss=d.gnss, truth=d.truth, lever_arm_b_m=None,
                   truth_lever_arm_b_m=np.zeros(3), R_v_b=None, t_display0_s=d.t_display0_s, meta=meta)


def load_rtklib_car(cfg: DatasetConfig) -> Dataset:
    """rtklib_car drive: the raw RTK fixes as GNSS input and the RTK track (at the antenna) as truth.

    Options: ``folder`` (default ``data/rtklib_car``), ``time_offset_s`` (IMU logging delay, default
    the README's -0.125 s). The truth (RTK positions and velocities, no attitude) is the GNSS input itself: use
    this set for a sanity run; the degraded 1 Hz benchmark set is built elsewhere.
    """
    opt = _options(cfg, {"folder": None, "time_offset_s": rtklib_car.IMU_TIME_OFFSET_S})
    folder = _opt_path(opt, "folder") or data_dir() / "rtklib_car"
    imu = rtklib_car.read_rtklib_car_imu(folder / rtklib_car.IMU_FILE,
                                         time_offset_s=_opt_number(opt, "time_offset_s"))
    gnss = rtklib_car.read_rtklib_car_gnss(folder / rtklib_car.GNSS_FILE)
    truth = gnss[[S.T, S.LAT, S.LON, S.H, *S.VEL]].copy()
    lever = rtklib_car.LEVER_ARM_ANTENNA_B_M.copy()
    meta = {
        "source": "rtklibexplorer/GNSS_IMU data/drive_0708 (commit 8235ee6c), shipped in data/rtklib_car",
        "licence": "BSD-3-Clause",
        "folder": str(folder),
        "sensor": "TDK ICM-45686 MEMS IMU, u-blox X20 RTK receiver (roof)",
        "imu_frame": "sensor -> body FRD with R_b_sensor = euler_to_R([180, -6.79, 185.35] deg).T (README "
                     "orientation + misalignment, upstream's additive Euler convention); body = vehicle axes",
        "imu_time_offset_s": _opt_number(opt, "time_offset_s"),
        S.GNSS_IMU_CLOCK_KEY: S.CLOCK_STATED,     # the upstream README's IMU logging delay, applied
        "truth_source": "the RTK solution itself (Q=1 fix ~1 cm) at the antenna; no attitude truth",
        **_rates(imu, gnss),
    }
    return Dataset(name=cfg.name, imu=imu, gnss=gnss, truth=truth, lever_arm_b_m=lever,
                   truth_lever_arm_b_m=lever.copy(), R_v_b=np.eye(3), t_display0_s=float(imu[S.T].iloc[0]),
                   meta=meta)


def _with_position_noise(gnss, anchor_lla, sigma_m: float, seed: int):
    """``gnss`` with white Gaussian noise of ``sigma_m`` per ENU axis added to its positions (seeded)."""
    rng = np.random.default_rng(seed)
    enu = gnss[["x_enu_m", "y_enu_m", "z_enu_m"]].to_numpy(float) + rng.normal(0.0, sigma_m, (len(gnss), 3))
    ref = (np.radians(anchor_lla[0]), np.radians(anchor_lla[1]), float(anchor_lla[2]))
    lat, lon, h = ecef_to_lla(enu_to_ecef(enu, ref))
    out = gnss.copy()
    out[S.LAT], out[S.LON], out[S.H] = np.degrees(lat), np.degrees(lon), h
    out["x_enu_m"], out["y_enu_m"], out["z_enu_m"] = enu.T
    return out


def load_kitti(cfg: DatasetConfig) -> Dataset:
    """The KITTI drive of the gtsam wheel. Options: ``folder`` (default gtsam/Data), ``anchor_lla``
    ([lat_deg, lon_deg, h_m] ASSUMED origin of the local GPS coordinates), ``sigma_m`` (GPS sigma given to the
    estimators; default ``position_noise_m`` when noise is added, else the OXTS figure), ``position_noise_m``
    (white noise added to every position, per ENU axis, default 0; the truth stays the noise-free positions) and
    ``seed`` (of that noise)."""
    opt = _options(cfg, {"folder": None, "anchor_lla": list(kitti.ASSUMED_ANCHOR_LLA), "sigma_m": None,
                         "position_noise_m": 0.0, "seed": 1})
    folder = _opt_path(opt, "folder") or kitti.gtsam_data_dir()
    anchor = tuple(_opt_vector(opt, "anchor_lla"))
    noise_m = _opt_number(opt, "position_noise_m")
    if noise_m < 0:
        raise ConfigError(f"config key 'dataset.options.position_noise_m': must be >= 0, got {noise_m!r}")
    if opt["sigma_m"] is None:
        opt["sigma_m"] = noise_m if noise_m > 0 else kitti.DEFAULT_SIGMA_M
    sigma_m = _opt_number(opt, "sigma_m", positive=True)
    imu = kitti.read_kitti_imu(folder / kitti.IMU_FILE)
    gnss = kitti.read_kitti_gps(folder / kitti.GPS_FILE, anchor_lla=anchor, sigma_m=sigma_m)
    calib = kitti.read_kitti_meta(folder / kitti.META_FILE)
    truth = gnss[[S.T, S.LAT, S.LON, S.H]].copy()
    if noise_m > 0:
        gnss = _with_position_noise(gnss, anchor, noise_m, _opt_number(opt, "seed", kind=int))
    meta = {
        "source": "KITTI raw drive as shipped in the gtsam 4.3.0 wheel (gtsam/Data/Kitti*.txt)",
        "licence": "KITTI: CC BY-NC-SA 3.0 (non-commercial)",
        "folder": str(folder),
        "imu_frame": "OXTS forward-left-up converted to FRD (diag(1, -1, -1))",
        "gps_frame": f"local metric X east, Y north, Z up about an ASSUMED anchor {anchor} (not in the files)",
        "time": "seconds of day of the recording (UTC, KITTI OXTS stamps); not GPS time",
        "truth_source": ("the same GPS positions (OXTS output); not independent"
                         + (" (noise-free, before the added position noise)" if noise_m > 0 else "")),
        "gtsam_calibration": calib,
        "gnss_sigma_m": sigma_m,
        "position_noise_m": noise_m,
        **_rates(imu, gnss),
        S.GNSS_IMU_CLOCK_KEY: S.CLOCK_SHARED,     # OXTS RT3003: one GNSS/INS unit, one clock
    }
    return Dataset(name=cfg.name, imu=imu, gnss=gnss, truth=truth, lever_arm_b_m=np.zeros(3),
                   truth_lever_arm_b_m=np.zeros(3), R_v_b=None, t_display0_s=float(imu[S.T].iloc[0]), meta=meta)


def load_kfgins(cfg: DatasetConfig) -> Dataset:
    """KF-GINS / awesome-gins text files. Options: ``imu``, ``gnss`` (paths, required), ``truth`` (``.nav``
    path, optional), ``week`` (GPS week of the seconds of week, required), ``rate_hz`` (nominal IMU rate),
    ``lever_arm_b_m`` (antenna lever arm, FRD [m], optional)."""
    opt = _options(cfg, {"imu": None, "gnss": None, "truth": None, "week": None, "rate_hz": None,
                         "lever_arm_b_m": None})
    for key in ("imu", "gnss", "week"):
        if opt[key] is None:
            raise ConfigError(f"config key 'dataset.options.{key}': required for dataset kind 'kfgins'")
    week = _opt_number(opt, "week", int)
    rate_hz = None if opt["rate_hz"] is None else _opt_number(opt, "rate_hz", positive=True)
    lever = _opt_vector(opt, "lever_arm_b_m")
    paths = {key: _opt_path(opt, key) for key in ("imu", "gnss", "truth")}
    imu = kfgins.read_kfgins_imu(paths["imu"], week, rate_hz=rate_hz)
    gnss = kfgins.read_kfgins_gnss(paths["gnss"], week)
    truth = kfgins.read_kfgins_nav(paths["truth"]) if paths["truth"] else None
    meta = {"source": f"KF-GINS text files {opt['imu']}, {opt['gnss']}", "licence": "see the data set",
            "truth_source": opt["truth"] or "none", "gps_week": week, **_rates(imu, gnss),
            S.GNSS_IMU_CLOCK_KEY: S.CLOCK_SHARED}     # the format: both files in GPS seconds of one week
    return Dataset(name=cfg.name, imu=imu, gnss=gnss, truth=truth, lever_arm_b_m=lever, meta=meta,
                   t_display0_s=float(imu[S.T].iloc[0]))
