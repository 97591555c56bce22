"""Simulated and semi-synthetic benchmark sets: ``load_<kind>(cfg: DatasetConfig) -> Dataset``.

Every set is deterministic for ``options.seed`` and is rebuilt on load in seconds (nothing is cached or committed).
``meta`` carries ``source``, ``truth_source``, ``imu_grade``, ``gnss_model`` and ``seed``, plus the drawn IMU
errors (``imu_errors``) and the reference-fit residuals where a trajectory was fitted to a reference.

Kinds
    ``sim``            segment car drive (:func:`fgnav.sim.trajectory.car_drive`), IMU and GNSS synthesized.
    ``nagoya``         urban canyon: real Nagoya single-point fixes; IMU synthesized from the POS LV reference.
    ``hguide-motox``   open sky at phone grade: phone IMU and phone-style fixes synthesized on the HGuide reference.
    ``rtklib-car-spp`` real MEMS IMU; GNSS = the RTK track decimated to 1 Hz with single-point errors added.
    ``scenario``       one randomized scenario of the issue-13 campaign (:mod:`fgnav.sim.scenarios`), by seed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..config import ConfigError, DatasetConfig
from ..constants import DEG, SECONDS_PER_WEEK
from ..io import hguide
from ..io.nagoya import read_nagoya_fixes, read_nagoya_reference
from ..sim import gnss as simgnss
from ..sim import imu as simimu
from ..sim import odometer as simodo
from ..sim import scenarios as simscen
from ..sim import trajectory as simtraj
from ..types import Dataset
from . import data_dir
from .options import dataset_options as _options
from .real import load_rtklib_car

#: default start of simulated drives: GPS week 2300, TOW 345600 s (2024-02-01 00:00 GPST)
SIM_T0_S = 2300 * SECONDS_PER_WEEK + 345600.0
#: default anchor of simulated drives: Calgary (the thesis's test area) [deg, deg, m]
SIM_ANCHOR_LLA = (51.0789, -114.1339, 1110.0)


def _int(opt: dict, key: str) -> int:
    """Option ``key`` as an integer; anything else is a ConfigError naming the key."""
    v = opt[key]
    if isinstance(v, bool) or not (isinstance(v, (int, np.integer)) or (isinstance(v, float) and v.is_integer())):
        raise ConfigError(f"config key 'dataset.options.{key}': must be an integer, got {v!r}")
    return int(v)


def _float(opt: dict, key: str, positive: bool = False) -> float:
    """Option ``key`` as a finite float (``positive``: > 0); anything else is a ConfigError naming the key."""
    v = opt[key]
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) or not np.isfinite(v):
        raise ConfigError(f"config key 'dataset.options.{key}': must be a number, got {v!r}")
    if positive and not v > 0:
        raise ConfigError(f"config key 'dataset.options.{key}': must be > 0, got {v!r}")
    return float(v)


def _grade(name: str, rate_hz: float | None = None) -> simimu.ImuErrorModel:
    try:
        model = simimu.grade(name)
    except ValueError as e:
        raise ConfigError(f"config key 'dataset.options.imu_grade': {e}") from None
    if rate_hz is None:
        return model
    return model.replace(rate_hz=_float({"imu_rate_hz": rate_hz}, "imu_rate_hz", positive=True))


def _gnss_model(name: str) -> simgnss.GnssErrorModel:
    if name not in simgnss.GNSS_MODELS:
        raise ConfigError(f"config key 'dataset.options.gnss_model': unknown GNSS model {name!r}; "
                          f"choose one of {sorted(simgnss.GNSS_MODELS)}")
    return simgnss.GNSS_MODELS[name]


def _vec3(value, key: str) -> np.ndarray:
    v = np.asarray(value, float)
    if v.shape != (3,):
        raise ConfigError(f"config key 'dataset.options.{key}': needs 3 values, got {value!r}")
    return v


def _rates(imu, gnss) -> dict:
    t_i = imu[S.T].to_numpy()
    t_g = gnss[S.T].to_numpy()
    return {"imu_rate_hz": float(1.0 / np.median(np.diff(t_i))),
            "gnss_rate_hz": float(1.0 / np.median(np.diff(t_g))) if t_g.size > 1 else 0.0}


def _imu_meta(model: simimu.ImuErrorModel, info: dict) -> dict:
    return {"imu_grade": model.name, "imu_grade_source": model.source,
            "imu_errors": {k: np.asarray(v).tolist() if not np.isscalar(v) else v for k, v in info.items()}}


def _fit_meta(traj: simtraj.Trajectory) -> dict:
    return {k: v for k, v in traj.info.items() if k.startswith("fit_") or k == "knot_spacing_s"}


def _data_folder(value, sub: str) -> Path:
    return Path(value) if value else data_dir() / sub


def _urban_series(folder: Path) -> pd.DataFrame:
    ref = read_nagoya_reference(folder / "reference.csv")
    fixes = read_nagoya_fixes(folder / "rover_1Hz_spp.pos")
    return simgnss.error_series(fixes, ref)


# --- sim ------------------------------------------------------------------------------------------------------

def load_sim(cfg: DatasetConfig) -> Dataset:
    """Segment car drive with synthesized IMU and GNSS.

    Options: ``seed`` (1), ``duration_s`` (1800), ``imu_grade`` (``perfect``), ``imu_rate_hz`` (the grade's),
    ``gnss_model`` (``perfect``; ``spp``, ``phone``), ``gnss_errors`` (``model``, or ``nagoya``: transplant the
    real Nagoya urban errors, sigmas and gaps from the first fix on), ``gnss_rate_hz`` (1), ``lever_arm_b_m``
    (antenna, FRD, [0.5, 0, -1.2]), ``anchor_lla`` ([deg, deg, m], Calgary), ``t_start_s`` (GPS s),
    ``heading0_deg`` (30), ``truth_rate_hz`` (10), ``first_fix_after_s`` (1: first GNSS fix after the start),
    ``nagoya_folder``; ``odometer_sigma_mps`` (none: no odometer; else a wheel-speed stream ``Dataset.odometer``
    of the forward speed of ``odometer_point_b_m`` ([0, 0, 0], body FRD [m]) plus white noise of this sigma [m/s],
    at ``odometer_rate_hz`` (10)).
    """
    opt = _options(cfg, {"seed": 1, "duration_s": 1800.0, "imu_grade": "perfect", "imu_rate_hz": None,
                         "gnss_model": "perfect", "gnss_errors": "model", "gnss_rate_hz": 1.0,
                         "lever_arm_b_m": [0.5, 0.0, -1.2], "anchor_lla": list(SIM_ANCHOR_LLA),
                         "t_start_s": SIM_T0_S, "heading0_deg": 30.0, "truth_rate_hz": 10.0,
                         "first_fix_after_s": 1.0, "nagoya_folder": None, "odometer_sigma_mps": None,
                         "odometer_rate_hz": 10.0, "odometer_point_b_m": [0.0, 0.0, 0.0]})
    seed = _int(opt, "seed")
    anchor = _vec3(opt["anchor_lla"], "anchor_lla")
    lever = _vec3(opt["lever_arm_b_m"], "lever_arm_b_m")
    t0 = _float(opt, "t_start_s")
    traj = simtraj.car_drive((anchor[0] * DEG, anchor[1] * DEG, float(anchor[2])), t_start_s=t0,
                             duration_s=_float(opt, "duration_s", positive=True),
                             heading0_deg=_float(opt, "heading0_deg"))
    model = _grade(opt["imu_grade"], opt["imu_rate_hz"])
    imu, info = simimu.simulate_imu(traj, model, seed)
    t_fix0 = t0 + _float(opt, "first_fix_after_s")
    gm = _gnss_model(opt["gnss_model"])
    if opt["gnss_errors"] == "model":
        t_fix = np.arange(t_fix0, traj.t_end_s + 1e-9, 1.0 / _float(opt, "gnss_rate_hz", positive=True))
        gnss = simgnss.simulate_fixes(traj, t_fix, gm, seed + 1000, lever_arm_b_m=lever)
        gnss_source = f"synthesized, model {gm.name}: {gm.source}"
    elif opt["gnss_errors"] == "nagoya":
        series = _urban_series(_data_folder(opt["nagoya_folder"], "nagoya_urban"))
        gnss = simgnss.transplant_errors(traj, series, t_fix0, lever_arm_b_m=lever)
        gnss_source = "real Nagoya urban-canyon SPP errors (fix - POS LV, local ENU), sigmas and gaps transplanted"
    else:
        raise ConfigError(f"config key 'dataset.options.gnss_errors': must be 'model' or 'nagoya', "
                          f"got {opt['gnss_errors']!r}")
    t_truth = np.arange(traj.t_start_s, traj.t_end_s + 1e-9, 1.0 / _float(opt, "truth_rate_hz", positive=True))
    truth = S.validate_truth(traj.truth(t_truth), source="simulated truth")
    meta = {
        "source": f"fgnav.sim segment car drive ({opt['duration_s']:.0f} s: standstill, figure-8, turns, hills, "
                  f"stops), seed {seed}",
        "truth_source": "the simulated trajectory (exact), at the IMU point",
        "gnss_source": gnss_source, "gnss_model": gm.name if opt["gnss_errors"] == "model" else "nagoya",
        "seed": seed, **_imu_meta(model, info), **_rates(imu, gnss),
        S.GNSS_IMU_CLOCK_KEY: S.CLOCK_SHARED,     # synthesized on the truth's clock
    }
    odometer = None
    if opt["odometer_sigma_mps"] is not None:
        sig_odo = _float(opt, "odometer_sigma_mps")
        if sig_odo < 0:
            raise ConfigError(f"config key 'dataset.options.odometer_sigma_mps': must be >= 0, got {sig_odo!r}")
        odometer = simodo.simulate_odometer(traj, _float(opt, "odometer_rate_hz", positive=True), sig_odo,
                                            seed + 2000, _vec3(opt["odometer_point_b_m"], "odometer_point_b_m"))
        meta["odometer_source"] = f"synthesized: forward speed of the odometer point + N(0, {sig_odo} m/s)"
    return Dataset(name=cfg.name, imu=imu, gnss=gnss, truth=truth, lever_arm_b_m=lever,
                   truth_lever_arm_b_m=np.zeros(3), R_v_b=np.eye(3), t_display0_s=t0, meta=meta, odometer=odometer)


# --- scenario -------------------------------------------------------------------------------------------------

def load_scenario(cfg: DatasetConfig) -> Dataset:
    """Scenario ``options.seed`` of the randomized campaign (:func:`fgnav.sim.scenarios.scenario`); its drawn
    spec is in ``meta["scenario"]``."""
    opt = _options(cfg, {"seed": 1})
    seed = _int(opt, "seed")
    if seed < 0:
        raise ConfigError(f"config key 'dataset.options.seed': must be >= 0, got {seed}")
    return simscen.build(simscen.draw_spec(seed), name=cfg.name)


# --- nagoya ---------------------------------------------------------------------------------------------------

def load_nagoya(cfg: DatasetConfig) -> Dataset:
    """Nagoya urban canyon: real SPP fixes, IMU synthesized from the POS LV reference, truth = POS LV (fitted).

    Options: ``imu_grade`` (``ln200``; ``motox`` ...), ``imu_rate_hz`` (the grade's), ``seed`` (1), ``folder``
    (``data/nagoya_urban``), ``knot_spacing_s`` (0.2, reference fit).
    The POS LV reference point is taken as the IMU point and as the antenna (no lever arm is given by the set).
    """
    opt = _options(cfg, {"imu_grade": "ln200", "imu_rate_hz": None, "seed": 1, "folder": None,
                         "knot_spacing_s": 0.2})
    seed = _int(opt, "seed")
    folder = _data_folder(opt["folder"], "nagoya_urban")
    ref = read_nagoya_reference(folder / "reference.csv")
    fixes = read_nagoya_fixes(folder / "rover_1Hz_spp.pos")
    traj = simtraj.from_reference(ref, knot_spacing_s=_float(opt, "knot_spacing_s", positive=True))
    model = _grade(opt["imu_grade"], opt["imu_rate_hz"])
    imu, info = simimu.simulate_imu(traj, model, seed)
    t_ref = ref[S.T].to_numpy(float)
    truth = S.validate_truth(traj.truth(t_ref), source="Nagoya POS LV reference (fitted)")
    t_fix = fixes[S.T].to_numpy(float)
    gnss = fixes.loc[(t_fix > traj.t_start_s) & (t_fix <= traj.t_end_s)].reset_index(drop=True)
    meta = {
        "source": f"Nagoya urban drive (taroz/gtsam_gnss, MIT): real RTKLIB SPP fixes; IMU synthesized at grade "
                  f"{model.name} from the POS LV reference (quintic-spline fit), seed {seed}",
        "licence": "MIT (data); synthesized IMU",
        "folder": str(folder),
        "truth_source": "Applanix POS LV reference (5 Hz), the spline fit the IMU was synthesized from "
                        "(fit residuals in fit_*)",
        "gnss_source": "real 1 Hz single-point fixes (RTKLIB, Q=5), unchanged",
        "lever_arm": "POS LV point = IMU = antenna (no lever arm in the set)",
        "seed": seed, **_imu_meta(model, info), **_fit_meta(traj), **_rates(imu, gnss),
        S.GNSS_IMU_CLOCK_KEY: S.CLOCK_SHARED,     # IMU on the reference's GPS time, fixes GPS-stamped
    }
    return Dataset(name=cfg.name, imu=imu, gnss=gnss, truth=truth, lever_arm_b_m=np.zeros(3),
                   truth_lever_arm_b_m=np.zeros(3), R_v_b=None, t_display0_s=float(t_ref[0]), meta=meta)


# --- hguide-motox ---------------------------------------------------------------------------------------------

def load_hguide_motox(cfg: DatasetConfig) -> Dataset:
    """Open sky at smartphone grade on the HGuide hill drive: phone IMU synthesized from the n380 reference,
    phone-style fixes (accuracy 6-10 m, time-correlated errors) at the n380's GNSS epochs; truth = the reference.

    Options: ``drive`` (``hill``), ``root`` (onavdata folder), ``imu_grade`` (``motox``), ``imu_rate_hz``,
    ``gnss_model`` (``phone``), ``seed`` (1), ``knot_spacing_s`` (0.2). The phone sits at the IMU point (no lever
    arm).
    """
    opt = _options(cfg, {"drive": "hill", "root": None, "imu_grade": "motox", "imu_rate_hz": None,
                         "gnss_model": "phone", "seed": 1, "knot_spacing_s": 0.2})
    seed = _int(opt, "seed")
    d = hguide.read_hguide(opt["drive"], opt["root"])
    ref = d.truth
    traj = simtraj.from_reference(ref, knot_spacing_s=_float(opt, "knot_spacing_s", positive=True))
    model = _grade(opt["imu_grade"], opt["imu_rate_hz"])
    imu, info = simimu.simulate_imu(traj, model, seed)
    gm = _gnss_model(opt["gnss_model"])
    t_fix = d.gnss[S.T].to_numpy(float)
    t_fix = t_fix[(t_fix > traj.t_start_s) & (t_fix <= traj.t_end_s)]
    gnss = simgnss.simulate_fixes(traj, t_fix, gm, seed + 1000, lever_arm_b_m=np.zeros(3))
    truth = S.validate_truth(traj.truth(ref[S.T].to_numpy(float)), source="HGuide n380 reference (fitted)")
    meta = {
        "source": f"HGuide n380 {opt['drive']} drive (onavdata 0.2.5) reference; phone IMU ({model.name}) and "
                  f"phone fixes ({gm.name}) synthesized on it, seed {seed}",
        "truth_source": "the n380's INS/GNSS solution (InsMode 4), the spline fit the IMU was synthesized from "
                        "(fit residuals in fit_*)",
        "gnss_source": f"synthesized at the n380's GNSS epochs, model {gm.name}: {gm.source}",
        "gnss_model": gm.name, "lever_arm": "phone at the IMU point (zero lever arm)",
        "seed": seed, **_imu_meta(model, info), **_fit_meta(traj), **_rates(imu, gnss),
        S.GNSS_IMU_CLOCK_KEY: S.CLOCK_SHARED,     # synthesized on the truth's clock
    }
    return Dataset(name=cfg.name, imu=imu, gnss=gnss, truth=truth, lever_arm_b_m=np.zeros(3),
                   truth_lever_arm_b_m=np.zeros(3), R_v_b=None, t_display0_s=d.t_display0_s, meta=meta)


# --- rtklib-car-spp -------------------------------------------------------------------------------------------

#: RTKLIB cross-covariance columns that no longer apply after independent per-axis errors are added
_RTKLIB_CROSS = ["sdne_m", "sdeu_m", "sdun_m", "sdvne_mps", "sdveu_mps", "sdvun_mps"]


def decimate_to_1hz(gnss: pd.DataFrame, tol_s: float = 0.1) -> pd.DataFrame:
    """The fix closest to each whole GPS second, if within ``tol_s`` of it; at most one per second."""
    t = gnss[S.T].to_numpy(float)
    sec = np.round(t)
    off = np.abs(t - sec)
    order = np.lexsort((off, sec))
    first = np.ones(order.size, bool)
    first[1:] = sec[order][1:] != sec[order][:-1]
    idx = order[first]
    idx = np.sort(idx[off[idx] <= tol_s])
    return gnss.iloc[idx].reset_index(drop=True)


def load_rtklib_car_spp(cfg: DatasetConfig) -> Dataset:
    """rtklib_car with degraded GNSS: the 4 Hz RTK track decimated to 1 Hz (the fix nearest each whole GPS
    second) with single-point errors of model ``gnss_model`` (``spp``) added;
    truth = the full RTK track at the antenna. IMU: the real MEMS IMU (A's ``rtklib-car`` loader).

    Options: ``folder``, ``time_offset_s`` (passed to the ``rtklib-car`` loader), ``gnss_model`` (``spp``),
    ``seed`` (1).
    """
    opt = _options(cfg, {"folder": None, "time_offset_s": None, "gnss_model": "spp", "seed": 1})
    seed = _int(opt, "seed")
    base_opts = {k: opt[k] for k in ("folder", "time_offset_s") if opt[k] is not None}
    base = load_rtklib_car(DatasetConfig(name=cfg.name, kind="rtklib-car", options=base_opts))
    gm = _gnss_model(opt["gnss_model"])
    rtk = base.gnss
    dec = decimate_to_1hz(rtk)
    gnss = simgnss.degrade_fixes(dec, gm, seed + 1000)
    for c in _RTKLIB_CROSS:
        if c in gnss.columns:
            gnss[c] = 0.0
    if "quality" in gnss.columns:
        gnss["quality"] = 5  # RTKLIB code of a single-point solution
    meta = dict(base.meta)
    meta.update({
        "source": base.meta.get("source", "rtklib_car") + f"; GNSS degraded to 1 Hz single point, seed {seed}",
        "gnss_source": f"RTK track decimated to 1 Hz ({len(dec)} of {len(rtk)} fixes) plus model {gm.name} "
                       f"errors: {gm.source}",
        "truth_source": "the RTK track (4 Hz, Q=1 fix about 1 cm) at the antenna; no attitude truth",
        "imu_grade": "real (TDK ICM-45686 MEMS)", "gnss_model": gm.name, "seed": seed, **_rates(base.imu, gnss),
    })
    base.gnss = gnss
    base.meta = meta
    return base
