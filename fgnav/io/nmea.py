"""NMEA 0183 logs (GGA, RMC, GST, VTG; any talker: GP, GN, GL ...) -> GNSS fixes, parsed by pynmea2.

One fix per GGA time of day: position from GGA (height = altitude above the geoid + the geoid separation, i.e.
ellipsoidal), quality and satellites from GGA, sigmas from the GST of the same time (σ latitude / longitude /
altitude [m] -> north / east / up), speed [m/s] and course [deg] from RMC (or VTG). NMEA times are UTC: the date
comes from the RMC sentences (or ``date`` = ``YYYY-MM-DD`` when the log has none), a time of day that goes back
starts the next day, and the leap seconds are added (:func:`fgnav.io.android.gps_minus_utc_s`). Fixes of quality
0 (no fix) are dropped. A sentence that fails its checksum or does not parse is an error naming the file and line.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from .android import gps_minus_utc_s
from .timebase import UNIX_OF_GPS_EPOCH_S

#: knots -> m/s
KNOT_MPS = 1852.0 / 3600.0


def _tod_s(t: dt.time) -> float:
    return t.hour * 3600.0 + t.minute * 60.0 + t.second + t.microsecond * 1e-6


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _parse(path: Path) -> tuple[dict, dict]:
    """Epochs keyed by time of day [s] -> fields, and the RMC date of each time of day."""
    import pynmea2  # noqa: PLC0415 (optional heavy-ish parser, only for NMEA logs)

    src = str(path)
    epochs: dict[float, dict] = {}
    dates: dict[float, dt.date] = {}
    order: list[float] = []
    with open(path, encoding="ascii", errors="replace") as f:
        for line_no, line in enumerate(f):
            line = line.strip()
            if not line.startswith(("$", "!")):
                continue
            try:
                msg = pynmea2.parse(line, check=True)
            except (pynmea2.ParseError, pynmea2.ChecksumError, ValueError) as e:
                raise S.InputError(f"NMEA sentence does not parse: {e}", src, None, line_no) from None
            kind = type(msg).__name__
            ts = getattr(msg, "timestamp", None)
            if kind not in ("GGA", "RMC", "GST", "VTG") or (ts is None and kind != "VTG"):
                continue
            if kind == "VTG":
                if order:
                    e = epochs[order[-1]]
                    e.setdefault("speed", _num(msg.spd_over_grnd_kmph) / 3.6)
                    e.setdefault("course", _num(msg.true_track))
                continue
            key = round(_tod_s(ts), 3)
            if key not in epochs:
                epochs[key] = {"line": line_no}
                order.append(key)
            e = epochs[key]
            if kind == "GGA" and msg.gps_qual and int(msg.gps_qual) > 0 and msg.lat:
                e.update(lat=msg.latitude, lon=msg.longitude, h=_num(msg.altitude) + _num(msg.geo_sep or 0.0),
                         quality=int(msg.gps_qual), nsat=_num(msg.num_sats))
            elif kind == "RMC":
                if msg.datestamp:
                    dates[key] = msg.datestamp
                e["speed"], e["course"] = _num(msg.spd_over_grnd) * KNOT_MPS, _num(msg.true_course)
            elif kind == "GST":
                e.update(s_lat=_num(msg.std_dev_latitude), s_lon=_num(msg.std_dev_longitude),
                         s_alt=_num(msg.std_dev_altitude))
    return {k: epochs[k] for k in order}, dates


def read_nmea(path: str | Path, date: str | None = None, offset_s: float | None = None) -> pd.DataFrame:
    """An NMEA log -> GNSS DataFrame on GPS time (not yet validated: the caller fills absent sigmas)."""
    path = Path(path)
    src = str(path)
    epochs, dates = _parse(path)
    rows = [(k, e) for k, e in epochs.items() if "lat" in e]
    if not rows:
        raise S.InputError("no GGA sentence with a fix (quality > 0)", src)
    day = next(iter(dates.values()), None) if dates else None
    if day is None and date is None:
        raise S.InputError("no RMC sentence with a date: state the UTC date (dataset.gnss.date = \"YYYY-MM-DD\")",
                           src)
    day = dt.date.fromisoformat(date) if date else day
    out, prev = [], None
    for key, e in rows:
        if key in dates:
            day = dates[key]
        elif prev is not None and key < prev:
            day = day + dt.timedelta(days=1)          # midnight passed without an RMC
        prev = key
        unix = (dt.datetime.combine(day, dt.time(), tzinfo=dt.timezone.utc).timestamp()) + key
        out.append({S.T: unix - UNIX_OF_GPS_EPOCH_S + float(gps_minus_utc_s(unix)), S.LAT: e["lat"],
                    S.LON: e["lon"], S.H: e["h"], S.QUALITY: e["quality"], S.NSAT: e["nsat"],
                    S.SPEED: e.get("speed", np.nan), S.COURSE: e.get("course", np.nan),
                    "s_lat": e.get("s_lat", np.nan), "s_lon": e.get("s_lon", np.nan),
                    "s_alt": e.get("s_alt", np.nan)})
    df = pd.DataFrame(out)
    df[S.T] = df[S.T] + (offset_s or 0.0)
    sig = df[["s_lat", "s_lon", "s_alt"]].to_numpy()
    if np.all(np.isfinite(sig)) and np.all(sig > 0):
        df[S.POS_SIGMA[0]], df[S.POS_SIGMA[1]], df[S.POS_SIGMA[2]] = sig[:, 0], sig[:, 1], sig[:, 2]
    for c in (S.SPEED, S.COURSE):
        if df[c].isna().any():
            df = df.drop(columns=c)
    return df.drop(columns=["s_lat", "s_lon", "s_alt"])
