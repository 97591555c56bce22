"""Time bases of user files -> fgnav's clock (GPS seconds since 1980-01-06, no leap seconds).

``TimeBase.kind``:

- ``gps``: the column already holds GPS seconds since 1980-01-06;
- ``gps-week-sow``: seconds of week; the week is ``week`` (a number) or a column (``columns.week``);
- ``gpst-unix``: GPS time written as Unix-style seconds (no leap-second offset; e.g. the Boulder car IMU);
- ``unix-utc``: Unix seconds in UTC: the leap seconds (GPS − UTC at that instant) are added;
- ``sod-gpst`` / ``sod-utc``: seconds of day of the calendar day ``date`` (``YYYY-MM-DD``) in GPST or UTC;
- ``device``: a device clock [s]: ``t_gps = t_device + clock_offset_s``.

``scale`` multiplies the column first (e.g. 1e-3 for milliseconds, 1e-9 for nanoseconds); ``offset_s`` is added last
(a logging delay). Leap seconds: :func:`fgnav.io.android.gps_minus_utc_s` (the IERS table up to 2017, 18 s since).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..constants import SECONDS_PER_WEEK
from .common import GPS_EPOCH, gpst_unix_to_gps_seconds

KINDS = ("gps", "gps-week-sow", "gpst-unix", "unix-utc", "sod-gpst", "sod-utc", "device")
#: Unix seconds of the GPS epoch 1980-01-06T00:00:00
UNIX_OF_GPS_EPOCH_S = 315964800.0


@dataclass(frozen=True)
class TimeBase:
    """How a file's time column maps to GPS seconds (see the module docstring)."""

    kind: str = "gps"
    week: int | None = None
    date: str | None = None
    clock_offset_s: float = 0.0
    scale: float = 1.0
    offset_s: float = 0.0

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"time base {self.kind!r}: choose one of {list(KINDS)}")
        if self.kind.startswith("sod-") and not self.date:
            raise ValueError(f"time base {self.kind!r} needs 'date' (YYYY-MM-DD)")


def _day_start_gps_s(date: str) -> float:
    """GPS seconds of ``date`` 00:00:00 read as GPST."""
    day = np.datetime64(date, "ns")
    return float((day - GPS_EPOCH).astype("int64")) * 1e-9


def to_gps_seconds(t, base: TimeBase, week=None) -> np.ndarray:
    """(n,) file times -> GPS seconds. ``week``: (n,) week column for ``gps-week-sow`` (else ``base.week``)."""
    from .android import gps_minus_utc_s  # noqa: PLC0415 (android is the heavier reader module)

    x = np.asarray(t, float) * base.scale
    k = base.kind
    if k == "gps":
        out = x
    elif k == "gps-week-sow":
        w = week if week is not None else base.week
        if w is None:
            raise ValueError("time base 'gps-week-sow' needs 'week' (a number) or a week column")
        out = np.asarray(w, float) * SECONDS_PER_WEEK + x
    elif k == "gpst-unix":
        out = gpst_unix_to_gps_seconds(x)
    elif k == "unix-utc":
        out = x - UNIX_OF_GPS_EPOCH_S + gps_minus_utc_s(x)
    elif k == "sod-gpst":
        out = _day_start_gps_s(base.date) + x
    elif k == "sod-utc":
        unix = _day_start_gps_s(base.date) + UNIX_OF_GPS_EPOCH_S + x
        out = unix - UNIX_OF_GPS_EPOCH_S + gps_minus_utc_s(unix)
    else:  # device
        out = x + base.clock_offset_s
    return out + base.offset_s
