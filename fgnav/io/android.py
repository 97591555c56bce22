"""Android phone logs: Google GnssLogger text logs and a plain CSV bundle of phone sensors.

GnssLogger log (published format, gps-measurement-tools / GnssLogger ``LOGGING.md``)
    Comment lines start with ``#``; a line ``# <Record>,<field>,...`` declares the fields of one record type,
    data lines are ``<Record>,<value>,...``. Records read here::

        Fix,Provider,LatitudeDegrees,LongitudeDegrees,AltitudeMeters,SpeedMps,AccuracyMeters,BearingDegrees,
            UnixTimeMillis,SpeedAccuracyMps,BearingAccuracyDegrees,elapsedRealtimeNanos,VerticalAccuracyMeters,
            MockLocation
        UncalAccel,utcTimeMillis,elapsedRealtimeNanos,UncalAccelXMps2,…Z,BiasXMps2,…Z
        UncalGyro,utcTimeMillis,elapsedRealtimeNanos,UncalGyroXRadPerSec,…Z,DriftXRadPerSec,…Z
        UncalMag,utcTimeMillis,elapsedRealtimeNanos,UncalMagXMicroT,…Z,BiasXMicroT,…Z
        Accel|Gyro|Mag,utcTimeMillis,elapsedRealtimeNanos,<X>,<Y>,<Z>
        Raw,utcTimeMillis,TimeNanos,LeapSecond,…,FullBiasNanos,BiasNanos,…,ChipsetElapsedRealtimeNanos

    Declared headers override the built-in ones, and older field names (``Latitude``, ``Accuracy``…) are
    accepted. Other records (Status, Nav, NMEA, Agc, OrientationDeg, GnssAntennaInfo) are skipped.

Time
    Sensor events carry ``elapsedRealtimeNanos`` (the phone's monotonic clock since boot). It is mapped to GPS
    time by ``t_gps = offset + (1 + drift) · elapsed``, fitted (robust line, or median offset for short logs)
    from, in order of preference: Raw records (``TimeNanos - FullBiasNanos - BiasNanos`` against
    ``ChipsetElapsedRealtimeNanos``; ns-accurate), Fix records with ``elapsedRealtimeNanos`` (UTC ms of the fix
    + leap seconds), the sensors' own ``utcTimeMillis`` (NTP boot time, tens of ms). Fix times are the fix's
    UTC ms converted to GPS time (GPS = UTC + leap seconds, table below).

Axes
    Android sensor axes: x right, y up the screen (towards the top edge), z out of the screen; gyro rates
    right-handed; the accelerometer gives specific force (+9.81 on z lying face up). The default mounting
    ``R_B_PHONE_DEFAULT`` is the thesis's: phone flat, screen up, top edge towards the vehicle's front, so
    body FRD = (y, x, −z) of the phone. Pass ``R_b_phone`` for any other mounting.

IMU rows
    Gyro events define the time base. Accelerometer (and magnetometer) samples are interpolated linearly to the
    gyro stamps; samples are instantaneous, so row k = (s[k-1] + s[k]) / 2 — the trapezoidal mean over
    ``(t[k-1], t[k]]`` (fgnav's row convention) — and the first row is dropped. Magnetometer columns stay
    instantaneous (not averaged).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..constants import GPS_MINUS_UNIX_S
from ..preprocess.phone_gnss import SIGMA_COURSE, SIGMA_SPEED, VACC, phone_fixes_to_gnss
from ..preprocess.timebase import robust_line

#: phone axes (x right, y top, z out of the screen) -> body FRD for the thesis mounting
R_B_PHONE_DEFAULT = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])

#: (UTC instant from which it holds [Unix s], GPS - UTC [s]) — IERS Bulletin C leap seconds since 1980
_LEAP_TABLE = [(315964800, 0), (362793600, 1), (394329600, 2), (425865600, 3), (489024000, 4), (567993600, 5),
               (631152000, 6), (662688000, 7), (709948800, 8), (741484800, 9), (773020800, 10), (820454400, 11),
               (867715200, 12), (915148800, 13), (1136073600, 14), (1230768000, 15), (1341100800, 16),
               (1435708800, 17), (1483228800, 18)]

#: built-in record headers (GnssLogger LOGGING.md); a ``# Record,...`` line in the file overrides them
DEFAULT_HEADERS: dict[str, list[str]] = {
    "Fix": ["Provider", "LatitudeDegrees", "LongitudeDegrees", "AltitudeMeters", "SpeedMps", "AccuracyMeters",
            "BearingDegrees", "UnixTimeMillis", "SpeedAccuracyMps", "BearingAccuracyDegrees",
            "elapsedRealtimeNanos", "VerticalAccuracyMeters", "MockLocation"],
    "UncalAccel": ["utcTimeMillis", "elapsedRealtimeNanos", "UncalAccelXMps2", "UncalAccelYMps2", "UncalAccelZMps2",
                   "BiasXMps2", "BiasYMps2", "BiasZMps2"],
    "UncalGyro": ["utcTimeMillis", "elapsedRealtimeNanos", "UncalGyroXRadPerSec", "UncalGyroYRadPerSec",
                  "UncalGyroZRadPerSec", "DriftXRadPerSec", "DriftYRadPerSec", "DriftZRadPerSec"],
    "UncalMag": ["utcTimeMillis", "elapsedRealtimeNanos", "UncalMagXMicroT", "UncalMagYMicroT", "UncalMagZMicroT",
                 "BiasXMicroT", "BiasYMicroT", "BiasZMicroT"],
    "Accel": ["utcTimeMillis", "elapsedRealtimeNanos", "AccelXMps2", "AccelYMps2", "AccelZMps2"],
    "Gyro": ["utcTimeMillis", "elapsedRealtimeNanos", "GyroXRadPerSec", "GyroYRadPerSec", "GyroZRadPerSec"],
    "Mag": ["utcTimeMillis", "elapsedRealtimeNanos", "MagXMicroT", "MagYMicroT", "MagZMicroT"],
    "Raw": ["utcTimeMillis", "TimeNanos", "LeapSecond", "TimeUncertaintyNanos", "FullBiasNanos", "BiasNanos",
            "BiasUncertaintyNanos", "DriftNanosPerSecond", "DriftUncertaintyNanosPerSecond",
            "HardwareClockDiscontinuityCount", "Svid", "TimeOffsetNanos", "State", "ReceivedSvTimeNanos",
            "ReceivedSvTimeUncertaintyNanos", "Cn0DbHz", "PseudorangeRateMetersPerSecond",
            "PseudorangeRateUncertaintyMetersPerSecond", "AccumulatedDeltaRangeState",
            "AccumulatedDeltaRangeMeters", "AccumulatedDeltaRangeUncertaintyMeters", "CarrierFrequencyHz",
            "CarrierCycles", "CarrierPhase", "CarrierPhaseUncertainty", "MultipathIndicator", "SnrInDb",
            "ConstellationType", "AgcDb", "BasebandCn0DbHz", "FullInterSignalBiasNanos",
            "FullInterSignalBiasUncertaintyNanos", "SatelliteInterSignalBiasNanos",
            "SatelliteInterSignalBiasUncertaintyNanos", "CodeType", "ChipsetElapsedRealtimeNanos"],
}
#: older GnssLogger field names -> current ones
ALIASES = {"Latitude": "LatitudeDegrees", "Longitude": "LongitudeDegrees", "Altitude": "AltitudeMeters",
           "Speed": "SpeedMps", "Accuracy": "AccuracyMeters", "Bearing": "BearingDegrees",
           "ElapsedRealtimeNanos": "elapsedRealtimeNanos", "UTCTimeMillis": "utcTimeMillis",
           "UtcTimeMillis": "utcTimeMillis"}
_SENSOR_VALUES = {
    "UncalAccel": ["UncalAccelXMps2", "UncalAccelYMps2", "UncalAccelZMps2"],
    "UncalGyro": ["UncalGyroXRadPerSec", "UncalGyroYRadPerSec", "UncalGyroZRadPerSec"],
    "UncalMag": ["UncalMagXMicroT", "UncalMagYMicroT", "UncalMagZMicroT"],
    "Accel": ["AccelXMps2", "AccelYMps2", "AccelZMps2"],
    "Gyro": ["GyroXRadPerSec", "GyroYRadPerSec", "GyroZRadPerSec"],
    "Mag": ["MagXMicroT", "MagYMicroT", "MagZMicroT"],
}
_STRING_FIELDS = {"Provider", "CodeType"}
_READ = {"Fix", "Raw", *_SENSOR_VALUES}


def gps_minus_utc_s(unix_s) -> np.ndarray:
    """GPS − UTC [s] (leap seconds) at UTC instants given as Unix seconds."""
    u = np.asarray(unix_s, float)
    starts = np.array([a for a, _ in _LEAP_TABLE], float)
    vals = np.array([b for _, b in _LEAP_TABLE], float)
    k = np.searchsorted(starts, u, side="right") - 1
    return vals[np.clip(k, 0, None)]


def unix_ms_to_gps_s(unix_ms) -> np.ndarray:
    """UTC milliseconds since 1970 → GPS seconds since 1980-01-06 (leap seconds applied)."""
    u = np.asarray(unix_ms, float) * 1e-3
    return u + GPS_MINUS_UNIX_S + gps_minus_utc_s(u)


@dataclass(frozen=True)
class ClockMapping:
    """``t_gps_s = offset_s + (1 + drift) · elapsed_ns · 1e-9``.

    source : ``raw``, ``fix``, ``sensor_utc`` or ``given``; n_points : pairs used; residual_rms_s : RMS of the
    fit residuals [s]
    """

    offset_s: float
    drift: float
    source: str
    n_points: int
    residual_rms_s: float

    def to_gps(self, elapsed_ns) -> np.ndarray:
        e = np.asarray(elapsed_ns, dtype=np.int64)
        # keep precision: elapsed in seconds is < 1e7 s, GPS time ~1.4e9 s
        return self.offset_s + (1.0 + self.drift) * (e.astype(np.float64) * 1e-9)


def fit_clock(elapsed_ns, gps_s, source: str, min_span_s: float = 60.0) -> ClockMapping:
    """Fit ``gps = offset + (1 + drift) elapsed``: robust line when ≥ 10 pairs over ≥ ``min_span_s``,
    else the median offset with zero drift."""
    e = np.asarray(elapsed_ns, dtype=np.int64).astype(np.float64) * 1e-9
    g = np.asarray(gps_s, float)
    d = g - e
    if e.size >= 10 and np.ptp(e) >= min_span_s:
        a, b, r = robust_line(e - e[0], d)
        offset = a - b * e[0]
        return ClockMapping(float(offset), float(b), source, int(e.size), float(np.sqrt(np.mean(r**2))))
    off = float(np.median(d))
    return ClockMapping(off, 0.0, source, int(e.size), float(np.sqrt(np.mean((d - off) ** 2))))


@dataclass
class AndroidLog:
    """What :func:`read_gnsslogger` returns.

    imu : schema'd IMU DataFrame (GPS time, body FRD); fixes : Fix records (t_s GPS, lat_deg, lon_deg, h_m,
    speed_mps, horiz_acc_m, course_deg, sigma_speed_mps, sigma_course_deg, vert_acc_m, provider,
    elapsed_ns); gnss : schema'd GNSS DataFrame from :func:`fgnav.preprocess.phone_gnss.phone_fixes_to_gnss`
    (None with < 2 fixes); clock : elapsed → GPS mapping; records : raw per-record DataFrames (file values);
    sensors_used : record chosen per sensor (``UncalGyro`` …); R_b_phone : mounting used; meta : header comments
    """

    imu: pd.DataFrame
    fixes: pd.DataFrame
    gnss: pd.DataFrame | None
    clock: ClockMapping
    records: dict[str, pd.DataFrame]
    sensors_used: dict[str, str]
    R_b_phone: np.ndarray
    meta: dict = field(default_factory=dict)


def _parse_value(tok: str, name: str, src: str, line: int, rec: str):
    if name in _STRING_FIELDS:
        return tok
    if tok == "" or tok.lower() == "nan":
        return np.nan
    try:
        if name.endswith("Nanos") or name.endswith("Millis") or name == "TimeNanos":
            return int(tok) if tok.lstrip("-").isdigit() else float(tok)
        return float(tok)
    except ValueError:
        raise S.InputError(f"{rec} record: non-numeric value {tok!r} (line {line})", src, name, line) from None


def parse_gnsslogger_records(path) -> tuple[dict[str, pd.DataFrame], dict]:
    """Parse a GnssLogger text log into one DataFrame per record type (file units, file field names).

    Each frame gets a ``line`` column (1-based line number) for error messages. Raises
    :class:`fgnav.schema.InputError` naming the file, the field and the line for a data line with fewer fields
    than its header requires, a non-numeric value, or a missing time stamp.
    """
    path = Path(path)
    src = str(path)
    headers = {k: list(v) for k, v in DEFAULT_HEADERS.items()}
    rows: dict[str, list] = {k: [] for k in _READ}
    meta = {"comments": []}
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line_no, raw in enumerate(fh, start=1):
            s = raw.strip()
            if not s:
                continue
            if s.startswith("#"):
                body = s.lstrip("#").strip()
                parts = [p.strip() for p in body.split(",")]
                if len(parts) > 1 and parts[0] in _READ:
                    headers[parts[0]] = [ALIASES.get(p, p) for p in parts[1:]]
                elif body:
                    meta["comments"].append(body)
                continue
            parts = s.split(",")
            rec = parts[0].strip()
            if rec not in _READ:
                continue
            names = headers[rec]
            vals = parts[1:]
            if rec == "Fix":  # the trailing accuracy fields are optional (older logs lack them)
                need = names.index("UnixTimeMillis") + 1 if "UnixTimeMillis" in names else len(names)
            elif rec == "Raw":
                need = 1
            else:  # sensor records: every declared field
                need = len(names)
            if len(vals) < need:
                missing = names[len(vals)] if len(vals) < len(names) else names[-1]
                raise S.InputError(f"{rec} record has {len(vals)} fields, needs {need} (line {line_no})", src,
                                   missing, line_no)
            row = {n: _parse_value(v.strip(), n, src, line_no, rec) for n, v in zip(names, vals)}
            row["line"] = line_no
            rows[rec].append(row)
    frames = {}
    for rec, lst in rows.items():
        if lst:
            frames[rec] = pd.DataFrame(lst)
    return frames, meta


def _check_time_column(df: pd.DataFrame, col: str, rec: str, src: str) -> None:
    if col not in df.columns:
        raise S.InputError(f"{rec} records have no {col} field", src, col)
    v = pd.to_numeric(df[col], errors="coerce")
    bad = np.flatnonzero(v.isna().to_numpy())
    if bad.size:
        ln = int(df["line"].iloc[bad[0]])
        raise S.InputError(f"{rec} record without a time stamp (line {ln})", src, col, ln)


def _clock_from_frames(frames: dict[str, pd.DataFrame], src: str) -> ClockMapping:
    raw = frames.get("Raw")
    if raw is not None and {"ChipsetElapsedRealtimeNanos", "FullBiasNanos", "TimeNanos"} <= set(raw.columns):
        ok = raw["ChipsetElapsedRealtimeNanos"].notna() & raw["FullBiasNanos"].notna() & raw["TimeNanos"].notna()
        if ok.any():
            r = raw.loc[ok]
            bias = r["BiasNanos"].fillna(0.0).to_numpy(float) if "BiasNanos" in r else 0.0
            gps_ns = r["TimeNanos"].to_numpy(np.int64) - r["FullBiasNanos"].to_numpy(np.int64)
            gps_s = gps_ns.astype(np.float64) * 1e-9 - bias * 1e-9
            return fit_clock(r["ChipsetElapsedRealtimeNanos"].to_numpy(np.int64), gps_s, "raw")
    fix = frames.get("Fix")
    if fix is not None and "elapsedRealtimeNanos" in fix.columns:
        ok = fix["elapsedRealtimeNanos"].notna() & fix["UnixTimeMillis"].notna()
        if "Provider" in fix.columns:  # GNSS-chipset fixes carry GNSS time; fused/network ones may not
            gps = fix["Provider"].astype(str).str.upper() == "GPS"
            if (ok & gps).any():
                ok &= gps
        if ok.any():
            f = fix.loc[ok]
            return fit_clock(f["elapsedRealtimeNanos"].to_numpy(np.int64),
                             unix_ms_to_gps_s(f["UnixTimeMillis"].to_numpy(float)), "fix")
    for rec in ("UncalGyro", "Gyro", "UncalAccel", "Accel"):
        d = frames.get(rec)
        if d is not None and "utcTimeMillis" in d.columns and d["utcTimeMillis"].notna().any():
            d = d.loc[d["utcTimeMillis"].notna()]
            return fit_clock(d["elapsedRealtimeNanos"].to_numpy(np.int64),
                             unix_ms_to_gps_s(d["utcTimeMillis"].to_numpy(float)), "sensor_utc")
    raise S.InputError("no record links elapsedRealtimeNanos to GPS/UTC time (need Raw, Fix with "
                       "elapsedRealtimeNanos, or sensor utcTimeMillis)", src)


def _sensor_table(frames, kind: str, prefer_uncal: bool, subtract_android_bias: bool, src: str):
    order = [f"Uncal{kind}", kind] if prefer_uncal else [kind, f"Uncal{kind}"]
    for rec in order:
        d = frames.get(rec)
        if d is None or d.empty:
            continue
        _check_time_column(d, "elapsedRealtimeNanos", rec, src)
        cols = _SENSOR_VALUES[rec]
        vals = d[cols].to_numpy(float)
        bad = np.argwhere(~np.isfinite(vals))
        if bad.size:
            i, j = bad[0]
            ln = int(d["line"].iloc[i])
            raise S.InputError(f"{rec} record: missing or non-finite value (line {ln})", src, cols[j], ln)
        if subtract_android_bias and rec.startswith("Uncal"):
            bcols = [c for c in d.columns if c.startswith(("Bias", "Drift"))][:3]
            if len(bcols) == 3:
                vals = vals - d[bcols].fillna(0.0).to_numpy(float)
        e = d["elapsedRealtimeNanos"].to_numpy(np.int64)
        order_idx = np.argsort(e, kind="stable")
        if np.any(np.diff(e) < 0):
            warnings.warn(f"{src}: {rec} records out of time order; sorted", S.InputWarning, stacklevel=3)
        e, vals = e[order_idx], vals[order_idx]
        uniq = np.concatenate([[True], np.diff(e) > 0])
        if not uniq.all():
            warnings.warn(f"{src}: {int((~uniq).sum())} duplicate {rec} time stamps dropped", S.InputWarning,
                          stacklevel=3)
        return rec, e[uniq], vals[uniq]
    return None, None, None


def build_imu(gyro_e_ns, gyro, acc_e_ns, acc, mag_e_ns=None, mag=None, clock: ClockMapping | None = None,
              R_b_phone=None, interval_mean: bool = True, source: str = "") -> pd.DataFrame:
    """Merge phone accel/gyro(/mag) samples onto the gyro time base as a schema'd IMU DataFrame.

    Parameters
    ----------
    gyro_e_ns, acc_e_ns, mag_e_ns : (n,) int64 elapsed-realtime stamps [ns] (any common clock)
    gyro, acc, mag : (n, 3) samples in phone axes [rad/s], [m/s²], [µT]
    clock : elapsed → GPS mapping (None: t_s = elapsed seconds)
    R_b_phone : (3, 3) phone → body FRD (default :data:`R_B_PHONE_DEFAULT`)
    interval_mean : trapezoidal interval means (fgnav row convention), first row dropped
    """
    R = R_B_PHONE_DEFAULT if R_b_phone is None else np.asarray(R_b_phone, float)
    if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise ValueError("R_b_phone must be a proper rotation matrix (3, 3)")
    eg = np.asarray(gyro_e_ns, np.int64)
    ea = np.asarray(acc_e_ns, np.int64)
    inside = (eg >= ea[0]) & (eg <= ea[-1])
    if mag_e_ns is not None:
        em = np.asarray(mag_e_ns, np.int64)
        inside &= (eg >= em[0]) & (eg <= em[-1])
    if inside.sum() < 3:
        raise S.InputError("fewer than 3 gyro samples inside the accelerometer (and magnetometer) time span",
                           source, S.GYRO[0])
    eg = eg[inside]
    g = np.asarray(gyro, float)[inside]
    # interpolate relative to the first gyro stamp (keeps ns precision in float64)
    rel = lambda e: (np.asarray(e, np.int64) - eg[0]).astype(np.float64)  # noqa: E731
    a = np.column_stack([np.interp(rel(eg), rel(ea), np.asarray(acc, float)[:, j]) for j in range(3)])
    m = None
    if mag_e_ns is not None:
        m = np.column_stack([np.interp(rel(eg), rel(mag_e_ns), np.asarray(mag, float)[:, j]) for j in range(3)])
    g, a = g @ R.T, a @ R.T
    if m is not None:
        m = m @ R.T
    t = clock.to_gps(eg) if clock is not None else eg.astype(np.float64) * 1e-9
    if interval_mean:
        g = 0.5 * (g[1:] + g[:-1])
        a = 0.5 * (a[1:] + a[:-1])
        t = t[1:]
        if m is not None:
            m = m[1:]
    data = {S.T: t}
    data.update({c: g[:, j] for j, c in enumerate(S.GYRO)})
    data.update({c: a[:, j] for j, c in enumerate(S.ACC)})
    if m is not None:
        data.update({c: m[:, j] for j, c in enumerate(S.MAG)})
    return S.validate_imu(pd.DataFrame(data), source, check_units=True)


def _fixes_frame(fix: pd.DataFrame, providers, src: str) -> pd.DataFrame:
    _check_time_column(fix, "UnixTimeMillis", "Fix", src)
    f = fix
    if providers is not None and "Provider" in f.columns:
        f = f.loc[f["Provider"].astype(str).str.upper().isin([p.upper() for p in providers])]
    f = f.sort_values("UnixTimeMillis", kind="stable")
    f = f.loc[~f["UnixTimeMillis"].duplicated()]
    get = lambda c: f[c].to_numpy(float) if c in f.columns else np.full(len(f), np.nan)  # noqa: E731
    out = pd.DataFrame({
        S.T: unix_ms_to_gps_s(f["UnixTimeMillis"].to_numpy(float)),
        S.LAT: get("LatitudeDegrees"), S.LON: get("LongitudeDegrees"), S.H: get("AltitudeMeters"),
        S.SPEED: get("SpeedMps"), S.HACC: get("AccuracyMeters"), S.COURSE: get("BearingDegrees"),
        SIGMA_SPEED: get("SpeedAccuracyMps"), SIGMA_COURSE: get("BearingAccuracyDegrees"),
        VACC: get("VerticalAccuracyMeters"),
        "provider": f["Provider"].astype(str).to_numpy() if "Provider" in f.columns else "",
        "elapsed_ns": f["elapsedRealtimeNanos"].to_numpy() if "elapsedRealtimeNanos" in f.columns else np.nan,
    })
    lines = f["line"].to_numpy()
    for col in (S.LAT, S.LON, S.H, S.HACC):
        v = out[col].to_numpy(float)
        bad = np.flatnonzero(~np.isfinite(v))
        if bad.size:
            raise S.InputError(f"Fix record without {col} (line {int(lines[bad[0]])})", src, col, int(lines[bad[0]]))
    bad = np.flatnonzero(np.abs(out[S.LAT].to_numpy(float)) > 90)
    if bad.size:
        raise S.InputError(f"latitude outside [-90, 90] (line {int(lines[bad[0]])})", src, "LatitudeDegrees",
                           int(lines[bad[0]]))
    return out.reset_index(drop=True)


def read_gnsslogger(path, R_b_phone=None, prefer_uncal: bool = True, subtract_android_bias: bool = False,
                    providers=("GPS",), interval_mean: bool = True) -> AndroidLog:
    """Read a GnssLogger text log into schema'd IMU and GNSS DataFrames on GPS time.

    Parameters
    ----------
    path : log file
    R_b_phone : (3, 3) phone axes → body FRD (default :data:`R_B_PHONE_DEFAULT`, the thesis mounting)
    prefer_uncal : use UncalAccel/UncalGyro/UncalMag when present (raw values: the turn-on biases are left for
        fgnav's own calibration), else Accel/Gyro/Mag
    subtract_android_bias : subtract Android's bias/drift estimates from the Uncal* values
    providers : Fix providers kept (``GPS``; add ``FLP``/``NLP`` for fused/network fixes); None keeps all
    interval_mean : see :func:`build_imu`
    """
    src = str(path)
    frames, meta = parse_gnsslogger_records(path)
    clock = _clock_from_frames(frames, src)
    used = {}
    rg, eg, g = _sensor_table(frames, "Gyro", prefer_uncal, subtract_android_bias, src)
    ra, ea, a = _sensor_table(frames, "Accel", prefer_uncal, subtract_android_bias, src)
    rm, em, m = _sensor_table(frames, "Mag", prefer_uncal, subtract_android_bias, src)
    if rg is None or ra is None:
        raise S.InputError("the log has no gyroscope and/or accelerometer records", src)
    used.update(gyro=rg, accel=ra)
    if rm is not None:
        used["mag"] = rm
    imu = build_imu(eg, g, ea, a, em, m, clock, R_b_phone, interval_mean, src)
    fixes = _fixes_frame(frames["Fix"], providers, src) if "Fix" in frames else pd.DataFrame(
        columns=[S.T, S.LAT, S.LON, S.H, S.SPEED, S.HACC, S.COURSE])
    gnss = phone_fixes_to_gnss(fixes, source=src)[0] if len(fixes) >= 2 else None
    R = R_B_PHONE_DEFAULT if R_b_phone is None else np.asarray(R_b_phone, float)
    return AndroidLog(imu, fixes, gnss, clock, frames, used, R, meta)


def read_phone_csv_bundle(folder, R_b_phone=None, clock_offset_s: float | None = None,
                          interval_mean: bool = True) -> AndroidLog:
    """Read a plain CSV bundle of phone sensors (one file per sensor, header row, comma-separated).

    Files in ``folder``::

        accel.csv  elapsed_ns | t_s, x, y, z     phone axes, m/s² (specific force)
        gyro.csv   elapsed_ns | t_s, x, y, z     rad/s
        mag.csv    elapsed_ns | t_s, x, y, z     µT (optional)
        gnss.csv   t_s | unix_ms, lat_deg, lon_deg, h_m, horiz_acc_m, speed_mps
                   [, course_deg, sigma_speed_mps, sigma_course_deg, vert_acc_m, elapsed_ns]   (optional)

    Sensor time: ``elapsed_ns`` (phone clock) mapped to GPS with ``clock_offset_s`` if given, else with
    gnss.csv's ``elapsed_ns``/time pairs; ``t_s`` columns are taken as GPS seconds already.
    """
    folder = Path(folder)

    def load(name, required):
        p = folder / name
        if not p.exists():
            if required:
                raise S.InputError("file missing", str(p))
            return None
        df = pd.read_csv(p)
        df.columns = [c.strip() for c in df.columns]
        for c in df.columns:
            num = pd.to_numeric(df[c], errors="coerce")
            bad = np.flatnonzero(num.isna().to_numpy() & df[c].notna().to_numpy())
            if bad.size:
                raise S.InputError(f"non-numeric value {df[c].iloc[bad[0]]!r}", str(p), c, int(bad[0]))
            if c != "elapsed_ns":
                df[c] = num
        return df

    gn = load("gnss.csv", False)
    fixes = None
    if gn is not None:
        if S.T not in gn.columns:
            if "unix_ms" not in gn.columns:
                raise S.InputError("gnss.csv needs t_s or unix_ms", str(folder / "gnss.csv"), S.T)
            gn.insert(0, S.T, unix_ms_to_gps_s(gn["unix_ms"].to_numpy(float)))
        fixes = gn
    clock = None
    if clock_offset_s is not None:
        clock = ClockMapping(float(clock_offset_s), 0.0, "given", 0, 0.0)
    elif gn is not None and "elapsed_ns" in gn.columns:
        clock = fit_clock(gn["elapsed_ns"].to_numpy(np.int64), gn[S.T].to_numpy(float), "fix")
    tabs = {}
    for name, req in (("accel", True), ("gyro", True), ("mag", False)):
        df = load(f"{name}.csv", req)
        if df is None:
            tabs[name] = (None, None)
            continue
        p = str(folder / f"{name}.csv")
        for c in ("x", "y", "z"):
            if c not in df.columns:
                raise S.InputError("missing column", p, c)
        if "elapsed_ns" in df.columns:
            e = df["elapsed_ns"].to_numpy(np.int64)
            if clock is None:
                raise S.InputError("elapsed_ns stamps need clock_offset_s or gnss.csv with elapsed_ns", p,
                                   "elapsed_ns")
        elif S.T in df.columns:
            e = np.rint(df[S.T].to_numpy(float) * 1e9).astype(np.int64)
        else:
            raise S.InputError("needs an elapsed_ns or t_s column", p, S.T)
        tabs[name] = (e, df[["x", "y", "z"]].to_numpy(float))
    if clock is None:
        clock = ClockMapping(0.0, 0.0, "given", 0, 0.0)
    imu = build_imu(*tabs["gyro"], *tabs["accel"], *tabs["mag"], clock=clock, R_b_phone=R_b_phone,
                    interval_mean=interval_mean, source=str(folder))
    gnss = phone_fixes_to_gnss(fixes, source=str(folder / "gnss.csv"))[0] if fixes is not None and len(fixes) >= 2 \
        else None
    R = R_B_PHONE_DEFAULT if R_b_phone is None else np.asarray(R_b_phone, float)
    return AndroidLog(imu, fixes if fixes is not None else pd.DataFrame(), gnss, clock, {},
                      {"gyro": "gyro.csv", "accel": "accel.csv"}, R, {})
