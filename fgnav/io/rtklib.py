"""Reader for RTKLIB ``.pos`` solution files (rnx2rtkp / RTKPOST, incl. the demo5 fork).

Format
    Header lines start with ``%``; the last of them names the columns. Data lines are whitespace separated:
    time (``GPST`` as ``YYYY/MM/DD HH:MM:SS.sss``, or GPS week + seconds of week), ``latitude(deg)``,
    ``longitude(deg)``, ``height(m)`` (WGS84 ellipsoidal), ``Q`` (1 fix, 2 float, 3 SBAS, 4 DGPS, 5 single, 6 PPP),
    ``ns``, ``sdn sde sdu`` [m], ``sdne sdeu sdun`` [m] (signed square roots of the covariances:
    ``sdne = sign(c_ne)·sqrt(|c_ne|)``), ``age(s)``, ``ratio`` and, in demo5 output with velocity,
    ``vn ve vu`` [m/s], ``sdvn sdve sdvu``, ``sdvne sdveu sdvun``.
    Sources here: ``data/rtklib_car/gnss_1934_sf.pos``, ``data/nagoya_urban/rover_1Hz_spp.pos``.
Conversions
    GPST calendar time or week/TOW -> GPS seconds since 1980-01-06; sdn/sde/sdu -> ``sigma_north/east/up_m``;
    velocity (already north/east/up) and its sigmas -> schema columns; ``Q`` -> ``quality``, ``ns`` -> ``num_sats``.
    The covariance terms are kept as ``sdne_m``, ``sdeu_m``, ``sdun_m`` (and ``sdvne_mps`` ...); use
    :func:`covariance_neu` to rebuild the full 3x3 covariance. Positions other than lat/lon/height in degrees
    (xyz, enu, dms) are rejected.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .. import schema as S
from ..covariance import covariance_neu  # noqa: F401 (re-exported: rebuilt by a neutral module)
from .common import gps_seconds, gpst_strings_to_gps_seconds, numeric, read_csv_checked
from ..schema import InputError

#: RTKLIB header token -> our column (or a raw name used only internally)
_TOKENS = {
    "latitude(deg)": S.LAT, "longitude(deg)": S.LON, "height(m)": S.H,
    "q": S.QUALITY, "ns": S.NSAT,
    "sdn(m)": "sigma_north_m", "sde(m)": "sigma_east_m", "sdu(m)": "sigma_up_m",
    "sdne(m)": "sdne_m", "sdeu(m)": "sdeu_m", "sdun(m)": "sdun_m",
    "age(s)": "age_s", "ratio": "ratio",
    "vn(m/s)": "vel_north_mps", "ve(m/s)": "vel_east_mps", "vu(m/s)": "vel_up_mps",
    "sdvn": "sigma_vel_north_mps", "sdve": "sigma_vel_east_mps", "sdvu": "sigma_vel_up_mps",
    "sdvne": "sdvne_mps", "sdveu": "sdveu_mps", "sdvun": "sdvun_mps",
}


def _header(path: Path) -> tuple[int, list[str]]:
    """Number of header lines and the column names of the data lines."""
    n_header, last = 0, None
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if not line.startswith("%"):
                break
            n_header += 1
            if line[1:].strip():
                last = line[1:]
    source = str(path)
    if last is None:
        raise InputError("no '%' header line naming the columns (not an RTKLIB .pos file?)", source)
    tokens = last.split()
    if not tokens or tokens[0].upper() not in ("GPST", "UTC", "JST"):
        raise InputError(f"unrecognised column header {last.strip()!r}", source, None, n_header - 1)
    if tokens[0].upper() != "GPST":
        raise InputError(f"time system {tokens[0]!r} not supported (only GPST)", source, "time", n_header - 1)
    names: list[str] = []
    rest = tokens[1:]
    if rest and rest[0].lower().startswith("latitude"):
        names += ["_date", "_time"]
    else:
        raise InputError(f"positions must be latitude/longitude/height in degrees, header is {last.strip()!r}",
                         source, None, n_header - 1)
    for tok in rest:
        key = tok.lower()
        if key not in _TOKENS:
            raise InputError(f"unknown RTKLIB column {tok!r}", source, tok, n_header - 1)
        names.append(_TOKENS[key])
    return n_header, names


def read_rtklib_pos(path: str | Path) -> pd.DataFrame:
    """Read an RTKLIB ``.pos`` file into a validated GNSS DataFrame (see the module docstring).

    Time is GPS seconds since 1980-01-06. Rows are data lines in file order; error rows are 0-based file lines.
    """
    path = Path(path)
    source = str(path)
    n_header, names = _header(path)
    # the week/TOW variant has a numeric first column: detect it from the first data line
    raw = read_csv_checked(path, sep=r"\s+", header=None, skiprows=n_header, dtype=str)
    if raw.shape[1] != len(names):
        raise InputError(f"expected {len(names)} fields per line (from the header), found {raw.shape[1]}",
                         source, None, n_header)
    raw.columns = names
    week_tow = "/" not in str(raw["_date"].iloc[0])
    if week_tow:
        wt = numeric(raw, ["_date", "_time"], source, n_header)
        t = gps_seconds(wt[:, 0], wt[:, 1])
    else:
        t = gpst_strings_to_gps_seconds(raw["_date"], raw["_time"], source, n_header)
    cols = [c for c in names if not c.startswith("_")]
    x = numeric(raw, cols, source, n_header)
    df = pd.DataFrame(x, columns=cols)
    df.insert(0, S.T, t)
    for c in (S.QUALITY, S.NSAT):
        if c in df:
            df[c] = df[c].round().astype(int)
    return S.validate_gnss(df, source=source, row_offset=n_header)
