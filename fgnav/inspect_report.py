"""The driver of ``fgnav inspect``: read the guessed streams, print the report, write the starter config.

The analyses are in :mod:`fgnav.inspect`; this module reads files (trying the time bases a CSV may use and keeping
the one whose span overlaps the GNSS), composes the estimates and writes a TOML that ``fgnav run`` accepts.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import inspect as I
from . import schema as S
from .datasets.files import read_stream
from .frames import normal_gravity
from .rotations import R_to_euler, euler_to_R

#: CSV time bases tried in this order; the first whose span overlaps the GNSS is kept
CSV_TIME_BASES = ("gps", "gpst-unix", "unix-utc")
#: defaults of the stillness detector (fgnav.config.sensors.ConstraintConfig), kept as lower bounds
ZUPT_DEFAULTS = {"zupt_gyro_std_radps": 0.01, "zupt_acc_std_mps2": 0.1, "zupt_gyro_change_radps": 0.002,
                 "zupt_acc_change_mps2": 0.03}


@dataclass
class Inspection:
    """What ``fgnav inspect`` found: the streams, the printed lines, the config sections it suggests."""

    streams: dict = field(default_factory=dict)
    lines: list[str] = field(default_factory=list)
    imu_noise: dict = field(default_factory=dict)
    constraints: dict = field(default_factory=dict)
    gnss_aiding: dict = field(default_factory=dict)

    def say(self, text: str) -> None:
        self.lines.append(text)


def _overlap(a, b) -> float:
    (a0, a1), (b0, b1) = I._span(a), I._span(b)
    return max(0.0, min(a1, b1) - max(a0, b0))


def _read_imu(st: I.Stream, gnss, out: Inspection):
    """The IMU in the reader's axes; a CSV tries the time bases until its span overlaps the GNSS."""
    table = {k: v for k, v in st.table.items() if k not in ("R_b_sensor", "euler_b_sensor_deg")}
    if st.table["format"] != "csv" or "time" in st.table:
        return read_stream("imu", table), table
    for base in CSV_TIME_BASES:
        imu = read_stream("imu", {**table, "time": base})
        if gnss is None or _overlap(imu, gnss) > 0:
            out.say(f"imu: time column read as '{base}' (its span overlaps the GNSS)")
            return imu, {**table, "time": base}
    raise S.InputError(f"the IMU time stamps never overlap the GNSS ones with any of the time bases "
                       f"{list(CSV_TIME_BASES)}: state dataset.imu.time", table["path"])


def _report_stream(name: str, df, out: Inspection) -> None:
    t = df[S.T].to_numpy()
    n_gap, longest = I._gaps(t)
    out.say(f"{name}: {len(df)} rows, {1 / np.median(np.diff(t)):.2f} Hz, span {t[-1] - t[0]:.1f} s "
            f"(GPS {t[0]:.3f} .. {t[-1]:.3f}); {n_gap} gaps > {S.IMU_GAP_FACTOR}x the median interval, longest "
            f"interval {longest:.3f} s")


def _mounting(imu, gnss, stills, out: Inspection) -> np.ndarray:
    """``R_b_reader`` (3, 3) from the standstills (level) and the driving (yaw)."""
    t = imu[S.T].to_numpy()
    sel = np.zeros(t.size, bool)
    for a, b in stills:
        sel |= (t >= a) & (t <= b)
    if not sel.any():
        out.say("mounting: no standstill: the sensor axes are taken as the body axes (state R_b_sensor)")
        return np.eye(3)
    R_level = I.level_rotation(imu.loc[sel, S.ACC].to_numpy().mean(axis=0))
    psi = I.mount_yaw(imu, gnss, R_level)
    if psi is None:
        out.say("mounting: levelled from the standstills; no driving above 2 m/s for the yaw (taken as 0)")
        psi = 0.0
    R = euler_to_R(0.0, 0.0, psi) @ R_level
    out.say(f"mounting: R_b_sensor z-y-x Euler angles {np.round(np.degrees(R_to_euler(R)), 2).tolist()} deg "
            f"(levelled at rest, yaw {np.degrees(psi):.2f} deg from the specific force while driving)")
    return R


def _noise(imu, gnss, stills, out: Inspection) -> str:
    """Noise of the quietest standstill -> the [imu] and stillness settings; returns the grade."""
    if not stills:
        out.say("noise: no standstill (GNSS speed < 0.05 m/s for 2 s): the defaults stay")
        return "unknown"
    long_enough = [w for w in stills if w[1] - w[0] >= I.NOISE_MIN_S] or [max(stills, key=lambda w: w[1] - w[0])]
    scores = [(I.noise(imu, w), w) for w in long_enough]
    nz, w = min(scores, key=lambda s: float(np.max(s[0]["gyro_arw_deg_rthr"])))
    arw, vrw = float(np.max(nz["gyro_arw_deg_rthr"])), float(np.max(nz["acc_vrw_mps_rthr"]))
    grade = I.grade_of(arw)
    gb, ab, gt, at = I.GRADE_BIAS[grade]
    lat = np.radians(gnss[S.LAT].iloc[0])
    g_local = float(normal_gravity(lat, gnss[S.H].iloc[0]))
    f_excess_mg = abs(float(np.linalg.norm(nz["acc_mean_mps2"])) - g_local) / 9.80665e-3
    gyro_mean_dph = float(np.max(np.abs(nz["gyro_mean_radps"]))) * 180 / np.pi * 3600
    out.say(f"standstills: {len(stills)} ({', '.join(f'{b - a:.0f} s' for a, b in stills)}); quietest "
            f"{w[1] - w[0]:.0f} s from GPS {w[0]:.1f}: gyro {np.round(nz['gyro_arw_deg_rthr'], 3).tolist()} deg/sqrt(h), "
            f"accelerometer {np.round(nz['acc_vrw_mps_rthr'], 3).tolist()} m/s/sqrt(h) ({nz['how']})")
    out.say(f"at rest: |f| - g = {f_excess_mg:.1f} mg, largest gyro mean {gyro_mean_dph:.0f} deg/h; suggested grade: "
            f"{grade}")
    out.imu_noise = {"gyro_arw_deg_rthr": round(arw, 4), "acc_vrw_mps_rthr": round(vrw, 4),
                     "gyro_bias_sigma_deg_per_h": gb, "acc_bias_sigma_mg": ab,
                     "bias_tau_s": 1000.0 if "MEMS" in grade else 3600.0,
                     "gyro_turn_on_sigma_deg_per_h": round(max(gt, 2.0 * gyro_mean_dph), 1),
                     "acc_turn_on_sigma_mg": round(max(at, 2.0 * f_excess_mg), 2)}
    # the stillness detector must find every standstill (the loudest too): 1.5x the std of the samples, 5x the
    # scatter of the 1-s means
    def loudest(key):
        return max(float(s[0][key]) for s in scores)

    out.constraints = {
        "zupt_gyro_std_radps": round(max(ZUPT_DEFAULTS["zupt_gyro_std_radps"], 1.5 * loudest("window_std_gyro_radps")), 4),
        "zupt_acc_std_mps2": round(max(ZUPT_DEFAULTS["zupt_acc_std_mps2"], 1.5 * loudest("window_std_acc_mps2")), 4),
        "zupt_gyro_change_radps": round(max(ZUPT_DEFAULTS["zupt_gyro_change_radps"],
                                            5.0 * loudest("mean1s_std_gyro_radps")), 5),
        "zupt_acc_change_mps2": round(max(ZUPT_DEFAULTS["zupt_acc_change_mps2"],
                                          5.0 * loudest("mean1s_std_acc_mps2")), 4)}
    return grade


def inspect_files(specs: list[str], week: int | None = None) -> tuple[Inspection, dict]:
    """Inspect ``PATH[=FORMAT]`` specs; returns the inspection and the ``[dataset]`` stream tables."""
    out = Inspection()
    streams: dict[str, I.Stream] = {}
    for spec in specs:
        path, _, fmt = spec.partition("=")
        for st in I.guess(Path(path), fmt or None):
            if week is not None and st.table["format"] == "kfgins":
                st.table["week"] = week
            streams.setdefault(st.role, st)
    for need in ("imu", "gnss"):
        if need not in streams:
            raise ValueError(f"no {need} stream among {specs} (formats guessed: "
                             f"{ {r: s.table['format'] for r, s in streams.items()} })")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        gnss = read_stream("gnss", streams["gnss"].table)
        imu, imu_table = _read_imu(streams["imu"], gnss, out)
        truth = read_stream("truth", streams["truth"].table) if "truth" in streams else None
    for w in caught:
        out.say(f"check: {w.message}")
    _report_stream("imu", imu, out)
    _report_stream("gnss", gnss, out)
    if truth is not None:
        _report_stream("truth", truth, out)
    ov = _overlap(imu, gnss)
    out.say(f"clock overlap imu/gnss: {ov:.1f} s of {I._span(imu)[1] - I._span(imu)[0]:.1f} s")
    w = np.linalg.norm(imu[S.GYRO].to_numpy(), axis=1)
    f = np.linalg.norm(imu[S.ACC].to_numpy(), axis=1)
    out.say(f"units: median |w| {np.median(w):.4f} rad/s, median |f| {np.median(f):.3f} m/s^2 (passed fgnav's unit "
            f"checks)")
    stills = I.standstills(gnss)
    R_b_reader = _mounting(imu, gnss, stills, out)
    imu_b = imu.copy()
    imu_b[S.GYRO] = imu[S.GYRO].to_numpy() @ R_b_reader.T
    imu_b[S.ACC] = imu[S.ACC].to_numpy() @ R_b_reader.T
    grade = _noise(imu_b, gnss, stills, out)
    found = I.time_offset(imu_b, gnss, np.eye(3))
    offset = None
    if found is not None:
        offset, spread = found
        # GnssLogger velocities are made good from the fixes (fgnav.preprocess.phone_gnss), not the receiver's:
        # their timing says nothing about the IMU clock
        derived = streams["gnss"].table["format"] == "gnsslogger" or S.VEL[0] not in gnss
        used = spread < I.OFFSET_AGREE_S and not derived
        why = ("written to the config" if used else "velocity made good from the fixes, not applied" if derived
               else "too uncertain, not applied")
        out.say(f"time offset: the gyro yaw rate matches the GNSS course rate with {offset:+.3f} s added to the IMU "
                f"stamps (the two halves of the drive {spread:.3f} s apart: {why})")
        offset = offset if used else None
    sig = float(np.median(gnss[S.POS_SIGMA[0]]))
    if sig < I.RTK_SIGMA_M:
        out.gnss_aiding = {"pos_sigma_floor_m": I.RTK_POS_FLOOR_M, "vel_sigma_floor_mps": I.RTK_VEL_FLOOR_MPS}
        out.say(f"gnss: median north sigma {sig:.3f} m (RTK): sigma floors {I.RTK_POS_FLOOR_M} m / "
                f"{I.RTK_VEL_FLOOR_MPS} m/s for a {grade} IMU")
    tables = _tables(streams, imu_table, R_b_reader, offset, truth is None and sig < I.RTK_SIGMA_M)
    out.streams = tables
    return out, tables


def _tables(streams, imu_table, R_b_reader, offset, rtk_as_truth: bool) -> dict:
    fmt = imu_table["format"]
    default = np.eye(3)
    if fmt == "rosbag":
        from .io.rosbag import R_FRD_FLU  # noqa: PLC0415 (rosbags only for bags)

        default = R_FRD_FLU
    elif fmt == "gnsslogger":
        from .io.android import R_B_PHONE_DEFAULT  # noqa: PLC0415

        default = R_B_PHONE_DEFAULT
    imu = {**imu_table, "R_b_sensor": np.round(R_b_reader @ default, 9).tolist()}
    if offset is not None:
        imu["time_offset_s"] = round(float(imu_table.get("time_offset_s", 0.0)) + offset, 4)
    tables = {"imu": imu, "gnss": dict(streams["gnss"].table)}
    if "truth" in streams:
        tables["truth"] = dict(streams["truth"].table)
    elif rtk_as_truth:  # RTK fixes (cm) score the run when no truth is given (not independent of the input)
        tables["truth"] = {"path": streams["gnss"].table["path"], "format": streams["gnss"].table["format"]}
    return tables


def _toml_value(v) -> str:
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return json.dumps(v)


def starter_config(out: Inspection, config_path: Path, name: str) -> str:
    """The TOML text of the starter config (stream paths relative to ``config_path``'s folder)."""
    folder = config_path.resolve().parent
    lines = [f"# written by fgnav inspect: the starter config for {name}. Check the mounting, lever arm and noise",
             "# figures (fgnav inspect's report) and run it: fgnav run " + config_path.name,
             'backend = "ekf"', "", "[dataset]", f'name = "{name}"', 'kind = "files"']
    for stream, table in out.streams.items():
        lines += ["", f"[dataset.{stream}]"]
        for k, v in table.items():
            if k == "path":
                p = Path(v).resolve()
                try:
                    v = str(p.relative_to(folder))
                except ValueError:
                    v = str(p)
            lines.append(f"{k} = {_toml_value(v)}")
        if stream == "gnss":
            lines.append("# lever_arm_b_m = [0.0, 0.0, 0.0]   # antenna minus IMU, body FRD [m]: measure it")
    for section, values in (("imu", out.imu_noise), ("aiding.gnss", out.gnss_aiding),
                            ("aiding.constraints", out.constraints)):
        if values:
            lines += ["", f"[{section}]"] + [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def run_inspect(specs: list[str], week: int | None = None, write_config: str | None = None,
                name: str | None = None) -> int:
    """``fgnav inspect``: print the report; with ``write_config`` write the starter config there."""
    from .util import atomic_write_text  # noqa: PLC0415 (only when writing)

    out, _ = inspect_files(specs, week)
    print("\n".join(out.lines))
    if write_config:
        path = Path(write_config)
        text = starter_config(out, path, name or path.stem)
        atomic_write_text(path, text)
        print(f"\nstarter config: {path} (run it: fgnav run {path})")
    return 0
