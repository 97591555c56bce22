"""Randomized scenarios for the campaign of issue 13 ("any drive, out of the box"): ``scenario(seed)``.

A seed draws a :class:`ScenarioSpec` (:func:`draw_spec`) — platform, IMU grade, GNSS condition and faults, initial
heading, lever arm, mounting — and :func:`build` turns a spec into a :class:`~fgnav.types.Dataset` with its exact
truth. Everything is deterministic for the seed; a spec can be edited (``dataclasses.replace``) before building,
e.g. to a noise-free IMU and GNSS for a physics test.

Platforms (profile a user would name in brackets)
    ``city-car``         (car) standstill start 15-60 s, then city blocks: accelerate to 8-15 m/s, turns of
                         45-120° (lateral acceleration ≤ 3.5 m/s²), stops of 5-25 s, small hills
    ``city-car-moving``  (car) the same without a standstill: the record starts at 8-14 m/s
    ``highway-car``      (car) starts at 22-32 m/s, lane-scale to 30° bends (≤ 1.5 m/s²), speed changes, hills
    ``pedestrian``       (pedestrian) standing start 5-20 s, walking 1-1.5 m/s with the step cycle
                         (:func:`fgnav.sim.motion.walking`, 1.8-2.0 Hz), turns of 30-180°, stops of 3-15 s
    ``phone-in-car``     (phone-in-car) a city drive seen by a phone somewhere in the cabin: random mounting
                         (yaw anywhere, roll and pitch ±25°) and position (0.5-2 m ahead of the rear axle),
                         neither stated to the estimator
Cars carry their IMU within ±1° of the vehicle axes (not stated either); the pedestrian's IMU is the body frame.

IMU grades (:data:`GRADE_PRESETS`: the grade name a user states -> the simulator preset that describes the same IMU
as :data:`fgnav.config.profiles.GRADES`): ``consumer`` (``consumer``, the MEMS datasheet class; 25.5 Hz in a phone
as the Moto-X logs, 100 Hz otherwise), ``industrial`` (``hg4930``), ``tactical`` (``ln200``).
GNSS: ``open-sky`` (receiver ``spp`` model with velocity; phone model for phones and walkers) or ``urban`` (the
real Nagoya single-point errors transplanted from a random point of that drive); faults from
:mod:`fgnav.sim.faults`: outages of 10-120 s, isolated outliers (10-200 m), a cluster of 3-8 outliers, a
multi-epoch jump (5-30 fixes moved together by 5-30 m) and a GNSS time-stamp offset (±0.05-0.25 s).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np
import pandas as pd

from .. import schema as S
from ..config import config_from_dict
from ..constants import DEG
from ..rotations import euler_to_R
from ..types import Dataset
from . import faults as simfaults
from . import gnss as simgnss
from . import imu as simimu
from . import trajectory as simtraj
from .motion import Gait, mounted, walking

PLATFORMS = ("city-car", "city-car-moving", "highway-car", "pedestrian", "phone-in-car")
#: the platform's default profile (what a user would name)
PROFILE_OF = {"city-car": "car", "city-car-moving": "car", "highway-car": "car", "pedestrian": "pedestrian",
              "phone-in-car": "phone-in-car"}
#: IMU grade name -> simulator preset (:data:`fgnav.sim.imu.GRADES`)
GRADE_PRESETS = {"consumer": "consumer", "industrial": "hg4930", "tactical": "ln200"}
#: the grades each platform is drawn from
GRADES_OF = {"city-car": ("consumer", "industrial", "tactical"),
             "city-car-moving": ("consumer", "industrial", "tactical"),
             "highway-car": ("consumer", "industrial", "tactical"),
             "pedestrian": ("consumer", "industrial"), "phone-in-car": ("consumer",)}
#: IMU rate of a phone (the Moto-X's 0.0392 s interval, :data:`fgnav.sim.imu.MOTOX`) [Hz]
PHONE_RATE_HZ = 1.0 / 0.0392
#: start of every scenario: GPS week 2300, TOW 345600 s (as the ``sim`` kind)
T0_S = 2300 * 604800.0 + 345600.0
#: first fix after the record start [s]
FIRST_FIX_AFTER_S = 1.0
#: truth rate [Hz]
TRUTH_RATE_HZ = 10.0
#: anchors the scenarios start at (lat, lon deg; h m): Calgary, Nagoya, Munich, Sydney, São Paulo
ANCHORS = ((51.0789, -114.1339, 1110.0), (35.1, 136.9, 50.0), (48.14, 11.58, 520.0), (-33.87, 151.21, 40.0),
           (-23.55, -46.63, 760.0))
#: salt of the spec draw (so scenario seeds do not collide with other uses of the same integers)
_SALT = 13013


@dataclass(frozen=True)
class GnssFaults:
    """GNSS faults of a scenario; times are seconds after the first fix.

    outages : ((start, duration), ...) [s]
    outlier_fraction : share of isolated outliers (0: none)
    cluster : (start [s], n fixes) of a run of independent outliers, or None
    jump : (start [s], n fixes, north, east, down [m]) of fixes moved together, or None
    time_offset_s : GNSS stamps late by this (0: none) [s]
    """

    outages: tuple = ()
    outlier_fraction: float = 0.0
    cluster: tuple | None = None
    jump: tuple | None = None
    time_offset_s: float = 0.0


@dataclass(frozen=True)
class ScenarioSpec:
    """Everything drawn for one scenario (see the module docstring); angles deg, lengths m, times s."""

    seed: int
    platform: str
    profile: str
    grade: str
    imu_model: str
    imu_rate_hz: float
    duration_s: float
    heading0_deg: float
    standstill_s: float
    speed_mps: float
    lever_arm_b_m: tuple
    mounting_rpy_deg: tuple = (0.0, 0.0, 0.0)
    imu_offset_v_m: tuple = (0.0, 0.0, 0.0)
    gait: Gait | None = None
    gnss_condition: str = "open-sky"
    gnss_model: str = "spp"
    urban_start_s: float = 0.0
    gnss_rate_hz: float = 1.0
    faults: GnssFaults = field(default_factory=GnssFaults)
    anchor_lla: tuple = ANCHORS[0]

    def as_dict(self) -> dict:
        return asdict(self)


# --- drawing the spec -------------------------------------------------------------------------------------------

def _u(rng, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _outages(rng, duration_s: float) -> tuple:
    """0-2 non-overlapping outages of 10-120 s, from 90 s after the first fix, ending ≥ 30 s before the end."""
    n = int(rng.choice([0, 1, 2], p=[0.35, 0.45, 0.2]))
    out = []
    for _ in range(n):
        dur = _u(rng, 10.0, 120.0)
        hi = duration_s - FIRST_FIX_AFTER_S - dur - 30.0
        if hi <= 90.0:
            continue
        start = _u(rng, 90.0, hi)
        if all(start + dur + 20.0 < s or start > s + d + 20.0 for s, d in out):
            out.append((start, dur))
    return tuple(sorted(out))


def _faults(rng, duration_s: float) -> GnssFaults:
    t_hi = duration_s - 40.0
    cluster = (_u(rng, 60.0, t_hi), int(rng.integers(3, 9))) if rng.random() < 0.3 else None
    jump = None
    if rng.random() < 0.3:
        mag, az = _u(rng, 5.0, 30.0), _u(rng, 0.0, 2.0 * np.pi)
        jump = (_u(rng, 60.0, t_hi), int(rng.integers(5, 31)), float(mag * np.cos(az)), float(mag * np.sin(az)),
                _u(rng, -5.0, 5.0))
    offset = float(rng.choice([-1.0, 1.0]) * _u(rng, 0.05, 0.25)) if rng.random() < 0.2 else 0.0
    return GnssFaults(outages=_outages(rng, duration_s),
                      outlier_fraction=_u(rng, 0.005, 0.02) if rng.random() < 0.5 else 0.0,
                      cluster=cluster, jump=jump, time_offset_s=offset)


def _installation(rng, platform: str) -> dict:
    """Lever arm, mounting and IMU position in the vehicle for ``platform``."""
    if platform == "phone-in-car":
        return {"lever_arm_b_m": (0.0, 0.0, 0.0),  # the antenna is in the phone
                "mounting_rpy_deg": (_u(rng, -25, 25), _u(rng, -25, 25), _u(rng, -180, 180)),
                "imu_offset_v_m": (_u(rng, 0.5, 2.0), _u(rng, -0.6, 0.6), _u(rng, -1.0, -0.3))}
    if platform == "pedestrian":
        return {"lever_arm_b_m": (_u(rng, -0.3, 0.3), _u(rng, -0.3, 0.3), _u(rng, -0.5, 0.0))}
    return {"lever_arm_b_m": (_u(rng, -1.5, 1.5), _u(rng, -0.8, 0.8), _u(rng, -1.8, -0.8)),
            "mounting_rpy_deg": tuple(_u(rng, -1.0, 1.0) for _ in range(3))}


def _gait(rng, speed_mps: float) -> Gait:
    return Gait(step_hz=_u(rng, 1.8, 2.0), bounce_m=_u(rng, 0.02, 0.04), surge_m=_u(rng, 0.01, 0.02),
                sway_m=_u(rng, 0.01, 0.03), pitch_deg=_u(rng, 1.0, 3.0), roll_deg=_u(rng, 1.0, 3.0),
                speed_mps=speed_mps)


def draw_spec(seed: int) -> ScenarioSpec:
    """The scenario of ``seed`` (any integer ≥ 0): platform, grade, GNSS and faults drawn uniformly as stated in
    the module docstring; 300-480 s long."""
    rng = np.random.default_rng([int(seed), _SALT])
    platform = str(rng.choice(PLATFORMS))
    grade = str(rng.choice(GRADES_OF[platform]))
    model = GRADE_PRESETS[grade]
    phone_like = platform in ("pedestrian", "phone-in-car")
    rate = PHONE_RATE_HZ if platform == "phone-in-car" else simimu.grade(model).rate_hz
    duration = _u(rng, 300.0, 480.0)
    speed = {"highway-car": _u(rng, 22.0, 32.0), "pedestrian": _u(rng, 1.0, 1.5)}.get(platform, _u(rng, 8.0, 15.0))
    standstill = {"city-car": _u(rng, 15.0, 60.0), "pedestrian": _u(rng, 5.0, 20.0),
                  "phone-in-car": _u(rng, 0.0, 40.0) if rng.random() < 0.5 else 0.0}.get(platform, 0.0)
    urban = rng.random() < 0.3
    return ScenarioSpec(
        seed=int(seed), platform=platform, profile=PROFILE_OF[platform], grade=grade, imu_model=model,
        imu_rate_hz=float(rate), duration_s=duration, heading0_deg=_u(rng, 0.0, 360.0), standstill_s=standstill,
        speed_mps=speed, **_installation(rng, platform),
        gait=_gait(rng, speed) if platform == "pedestrian" else None,
        gnss_condition="urban" if urban else "open-sky",
        gnss_model="phone" if phone_like and not urban else "spp", urban_start_s=_u(rng, 0.0, 1.0),
        gnss_rate_hz=1.0, faults=_faults(rng, duration), anchor_lla=ANCHORS[int(rng.integers(len(ANCHORS)))])


# --- segments --------------------------------------------------------------------------------------------------

def _turn(rng, speed_mps: float, lo_deg: float, hi_deg: float, max_lat_mps2: float) -> simtraj.Turn:
    """A turn whose peak lateral acceleration v ψ̇_max = v · (35/16) a / T stays ≤ ``max_lat_mps2``."""
    a = float(rng.choice([-1.0, 1.0])) * _u(rng, lo_deg, hi_deg)
    t_min = 35.0 / 16.0 * abs(a) * DEG * speed_mps / max_lat_mps2
    return simtraj.Turn(a, max(t_min, 2.0) * _u(rng, 1.0, 1.5))


def _duration_s(seg, v_mps: float) -> float:
    """Length of a segment entered at ``v_mps``; a Stop adds its braking time 35/16 v / a (smoothstep peak
    slope, as :func:`fgnav.sim.trajectory.from_segments` expands it)."""
    if isinstance(seg, simtraj.Stop):
        return seg.duration_s + 35.0 / 16.0 * v_mps / seg.decel_mps2
    return seg.duration_s


def _city_segments(rng, spec: ScenarioSpec) -> tuple[list, float]:
    """Segments of a city drive (or of the pedestrian walk, with walking speeds) and the initial speed."""
    walker = spec.platform == "pedestrian"
    moving0 = spec.standstill_s <= 0.0
    v = spec.speed_mps if moving0 else 0.0
    segs = [] if moving0 else [simtraj.Stop(spec.standstill_s)]
    total = spec.standstill_s
    while total < spec.duration_s + 10.0:
        v_before = v
        if v == 0.0:
            v_new = spec.speed_mps * (_u(rng, 0.9, 1.1) if walker else _u(rng, 0.7, 1.0))
            seg = simtraj.Straight(_u(rng, 1.5, 3.0) if walker else _u(rng, 6.0, 12.0), v_new)
            v = v_new
        else:
            r = rng.random()
            if r < 0.35:
                seg = simtraj.Straight(_u(rng, 8.0, 30.0), None if rng.random() < 0.5 else
                                       spec.speed_mps * _u(rng, 0.7, 1.1))
                v = seg.speed_mps if seg.speed_mps is not None else v
            elif r < 0.7:
                seg = _turn(rng, v, 30.0, 180.0, 2.0) if walker else _turn(rng, v, 45.0, 120.0, 3.5)
            elif r < 0.85 and not walker:
                seg = simtraj.Climb(_u(rng, -8.0, 8.0), _u(rng, 15.0, 30.0))
            else:
                seg = simtraj.Stop(_u(rng, 3.0, 15.0) if walker else _u(rng, 5.0, 25.0),
                                   decel_mps2=0.8 if walker else 2.0)
                v = 0.0
        total += _duration_s(seg, v_before)
        segs.append(seg)
    return segs, (spec.speed_mps if moving0 else 0.0)


def _highway_segments(rng, spec: ScenarioSpec) -> tuple[list, float]:
    segs, total, v = [], 0.0, spec.speed_mps
    while total < spec.duration_s + 10.0:
        r = rng.random()
        if r < 0.4:
            v_new = _u(rng, 22.0, 33.0) if rng.random() < 0.5 else None
            seg = simtraj.Straight(_u(rng, 20.0, 60.0), v_new)
            v = v_new or v
        elif r < 0.75:
            seg = _turn(rng, v, 5.0, 30.0, 1.5)
        else:
            seg = simtraj.Climb(_u(rng, -20.0, 20.0), _u(rng, 30.0, 60.0))
        segs.append(seg)
        total += seg.duration_s
    return segs, spec.speed_mps


def trajectory(spec: ScenarioSpec) -> simtraj.Trajectory:
    """The scenario's IMU trajectory (segments, then walking or the mounting), ``duration_s`` + 10-40 s long."""
    rng = np.random.default_rng([spec.seed, _SALT, 1])
    build = _highway_segments if spec.platform == "highway-car" else _city_segments
    segs, v0 = build(rng, spec)
    anchor = (spec.anchor_lla[0] * DEG, spec.anchor_lla[1] * DEG, float(spec.anchor_lla[2]))
    traj = simtraj.from_segments(segs, anchor, t_start_s=T0_S, heading0_deg=spec.heading0_deg, speed0_mps=v0)
    if spec.gait is not None:
        traj = walking(traj, spec.gait)
    R_v_b = euler_to_R(*(np.asarray(spec.mounting_rpy_deg, float) * DEG))
    if np.any(spec.mounting_rpy_deg) or np.any(spec.imu_offset_v_m):
        traj = mounted(traj, R_v_b, spec.imu_offset_v_m)
    return traj


# --- GNSS and faults -------------------------------------------------------------------------------------------

def _urban_series(start_fraction: float) -> pd.DataFrame:
    """The Nagoya error series from ``start_fraction`` of its length on (the rest wraps to the end)."""
    from ..datasets import data_dir  # deferred: fgnav.datasets imports this package
    from ..io.nagoya import read_nagoya_fixes, read_nagoya_reference

    folder = data_dir() / "nagoya_urban"
    series = simgnss.error_series(read_nagoya_fixes(folder / "rover_1Hz_spp.pos"),
                                  read_nagoya_reference(folder / "reference.csv"))
    t = series[S.T].to_numpy(float)
    k = int(start_fraction * max(t.size - 600, 0))
    part = series.iloc[k:].reset_index(drop=True)
    return part


def _fixes(spec: ScenarioSpec, traj: simtraj.Trajectory) -> pd.DataFrame:
    t_fix0 = traj.t_start_s + FIRST_FIX_AFTER_S
    lever = np.asarray(spec.lever_arm_b_m, float)
    if spec.gnss_condition == "urban":
        return simgnss.transplant_errors(traj, _urban_series(spec.urban_start_s), t_fix0, lever_arm_b_m=lever)
    t_fix = np.arange(t_fix0, traj.t_end_s + 1e-9, 1.0 / spec.gnss_rate_hz)
    return simgnss.simulate_fixes(traj, t_fix, simgnss.GNSS_MODELS[spec.gnss_model], spec.seed + 1000,
                                  lever_arm_b_m=lever)


def apply_faults(ds: Dataset, f: GnssFaults, seed: int) -> Dataset:
    """``ds`` with the faults ``f`` (times after its first fix) injected by :mod:`fgnav.sim.faults`."""
    t_fix0 = float(ds.gnss[S.T].iloc[0])
    rng = np.random.default_rng([seed, _SALT, 2])
    t = ds.gnss[S.T].to_numpy(float)
    moved = []
    if f.cluster is not None:
        rows = np.flatnonzero(t >= t_fix0 + f.cluster[0])[:f.cluster[1]]
        u = rng.standard_normal((rows.size, 3))
        moved.append(("gnss_outlier_cluster", rows, u / np.linalg.norm(u, axis=1, keepdims=True)
                      * rng.uniform(20.0, 80.0, (rows.size, 1))))
    if f.jump is not None:
        rows = np.flatnonzero(t >= t_fix0 + f.jump[0])[:f.jump[1]]
        moved.append(("gnss_jump", rows, np.tile(np.asarray(f.jump[2:5], float), (rows.size, 1))))
    for kind, rows, off in moved:
        if rows.size:
            ds = replace(ds, gnss=simfaults.displace_fixes(ds.gnss, rows, off),
                         meta={**ds.meta, "faults": [*ds.meta.get("faults", []), {
                             "kind": kind, "t_start_s": float(t[rows[0]]), "t_end_s": float(t[rows[-1]]),
                             "n": int(rows.size)}]})
    if f.outlier_fraction > 0:
        ds, _ = simfaults.gnss_outliers(ds, f.outlier_fraction, seed + 2000, t_from_s=t_fix0 + 30.0)
    for start, dur in f.outages:
        ds, _ = simfaults.gnss_outage(ds, t_fix0 + start, dur)
    if f.time_offset_s != 0.0:
        ds, _ = simfaults.gnss_time_offset(ds, f.time_offset_s)
    return ds


def imu_model(spec: ScenarioSpec) -> simimu.ImuErrorModel:
    """The spec's simulator preset at its rate; sampling jitter and stamp noise scale with the sampling interval
    (a 100 Hz consumer IMU keeps the phone's jitter-to-interval ratio, not its 2 ms)."""
    base = simimu.grade(spec.imu_model)
    ratio = base.rate_hz / spec.imu_rate_hz
    return base.replace(rate_hz=spec.imu_rate_hz, dt_jitter_s=base.dt_jitter_s * ratio,
                        stamp_noise_s=base.stamp_noise_s * ratio)


# --- the dataset -------------------------------------------------------------------------------------------------

def build(spec: ScenarioSpec, name: str | None = None) -> Dataset:
    """The dataset of ``spec``: IMU synthesized on the trajectory (grade preset at the spec's rate, seeded),
    fixes at the antenna, faults injected; truth at the IMU point (10 Hz). ``R_v_b`` stays None (a user does not
    know the mounting); the lever arm is stated (a documented fact)."""
    traj = trajectory(spec)
    model = imu_model(spec)
    imu, info = simimu.simulate_imu(traj, model, spec.seed)
    gnss = _fixes(spec, traj)
    t_truth = np.arange(traj.t_start_s, traj.t_end_s + 1e-9, 1.0 / TRUTH_RATE_HZ)
    truth = S.validate_truth(traj.truth(t_truth), source="scenario truth")
    meta = {"source": f"fgnav.sim.scenarios seed {spec.seed}: {spec.platform}, {spec.grade} IMU "
                      f"({model.name}, {model.rate_hz:.1f} Hz), {spec.gnss_condition} GNSS",
            "truth_source": "the simulated trajectory (exact), at the IMU point",
            "imu_grade": model.name, "gnss_model": spec.gnss_model if spec.gnss_condition == "open-sky" else "nagoya",
            "seed": spec.seed, "scenario": spec.as_dict(),
            "imu_errors": {k: np.asarray(v).tolist() for k, v in info.items()}}
    ds = Dataset(name=name or f"scenario-{spec.seed}", imu=imu, gnss=gnss, truth=truth,
                 lever_arm_b_m=np.asarray(spec.lever_arm_b_m, float), truth_lever_arm_b_m=np.zeros(3),
                 R_v_b=None, t_display0_s=traj.t_start_s, meta=meta)
    return apply_faults(ds, spec.faults, spec.seed)


def scenario(seed: int) -> tuple[Dataset, ScenarioSpec]:
    """The dataset and spec of scenario ``seed``."""
    spec = draw_spec(seed)
    return build(spec), spec


# --- the configuration a user would write -------------------------------------------------------------------------

def scenario_overrides(spec: ScenarioSpec) -> dict:
    """Dotted config keys of the scenario's run: what a user would state and nothing else — the ``scenario``
    dataset kind with the seed, the platform's default profile (``[profile] platform``) and the IMU grade
    (``[imu] grade``). The documented facts come with the dataset: the lever arm (``Dataset.lever_arm_b_m``) and
    the GNSS rate; the mounting (±1° in a car, anywhere for a phone) is not stated."""
    return {"dataset.kind": "scenario", "dataset.name": f"scenario-{spec.seed}", "dataset.options.seed": spec.seed,
            "profile.platform": spec.profile, "imu.grade": spec.grade}


def scenario_config(spec: ScenarioSpec, backend: str = "ekf"):
    """The :class:`fgnav.config.Config` of the scenario's run (:func:`scenario_overrides` over the defaults)."""
    data: dict = {"backend": backend, "evaluation": {"figures": False}}
    for key, value in scenario_overrides(spec).items():
        *tables, last = key.split(".")
        node = data
        for t in tables:
            node = node.setdefault(t, {})
        node[last] = value
    return config_from_dict(data, f"scenario {spec.seed}")
