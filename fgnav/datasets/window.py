"""The ``[dataset] t_start_s`` / ``t_end_s`` window, and notes on streams that end at different times.

A window that holds no IMU rows or no GNSS fix is an error naming the key and the data's span (display clock), not
a later "alignment needs at least one GNSS fix". A file cut in the middle (GNSS or truth going on past the IMU's
last row) is reported with the times, since the run silently ends with the IMU.
"""

from __future__ import annotations

import warnings

import numpy as np

from .. import schema as S
from ..config import ConfigError, DatasetConfig
from ..types import Dataset

#: fewest IMU rows a run can use (one interval of mechanization)
MIN_IMU_ROWS = 2
#: GNSS or truth going on this long past the IMU's last row is reported [s]
STREAM_PAST_IMU_NOTE_S = 1.0


def _span(data: Dataset) -> str:
    t = data.imu[S.T].to_numpy(float) - data.t_display0_s
    return f"the IMU data span {t[0]:.3f} .. {t[-1]:.3f} s" if t.size else "the IMU file has no rows"


def cut_to_window(data: Dataset, cfg: DatasetConfig) -> None:
    """Keep only the rows inside [t_start_s, t_end_s] (display clock) in place; ConfigError if that leaves fewer
    than :data:`MIN_IMU_ROWS` IMU rows or no GNSS fix."""
    if cfg.t_start_s is None and cfg.t_end_s is None:
        return
    lo = data.t_display0_s + (cfg.t_start_s if cfg.t_start_s is not None else -np.inf)
    hi = data.t_display0_s + (cfg.t_end_s if cfg.t_end_s is not None else np.inf)
    span = _span(data)
    for attr in ("imu", "gnss", "truth", "odometer"):
        df = getattr(data, attr)
        if df is not None:
            t = df[S.T].to_numpy()
            setattr(data, attr, df.loc[(t >= lo) & (t <= hi)].reset_index(drop=True))
    key = "dataset.t_start_s" if cfg.t_start_s is not None else "dataset.t_end_s"
    window = f"[{'' if cfg.t_start_s is None else f'{cfg.t_start_s:g}'} .. " \
             f"{'' if cfg.t_end_s is None else f'{cfg.t_end_s:g}'}] s"
    if len(data.imu) < MIN_IMU_ROWS:
        raise ConfigError(f"config key '{key}': the window {window} holds {len(data.imu)} IMU row(s); {span} "
                          f"(seconds from the dataset's display zero)")
    if len(data.gnss) == 0:
        raise ConfigError(f"config key '{key}': the window {window} holds no GNSS fix ({span})")


def note_streams_past_imu(data: Dataset) -> None:
    """An :class:`fgnav.schema.InputWarning` when GNSS or truth go on past the IMU's end (a cut IMU file?)."""
    t_imu = data.imu[S.T].to_numpy(float)
    if not t_imu.size:
        return
    for what, df in (("GNSS", data.gnss), ("truth", data.truth)):
        if df is None or not len(df):
            continue
        t_last = float(df[S.T].iloc[-1])
        if t_last > t_imu[-1] + STREAM_PAST_IMU_NOTE_S:
            z = data.t_display0_s
            warnings.warn(f"{data.name}: the {what} data continue to t = {t_last - z:.3f} s, past the IMU's last row "
                          f"at t = {t_imu[-1] - z:.3f} s ({t_last - t_imu[-1]:.1f} s more; is the IMU file cut?): the "
                          f"run ends with the IMU", S.InputWarning, stacklevel=3)


def check_truth_overlap(data: Dataset, source: str = "") -> None:
    """:class:`fgnav.schema.InputError` when the truth never overlaps the IMU's time span (a GPS week that
    disagrees, a truth file of another drive): every metric would be null (``fgnav evaluate`` refuses the same)."""
    if data.truth is None or not len(data.truth) or not len(data.imu):
        return
    t_i = data.imu[S.T].to_numpy(float)
    t_r = data.truth[S.T].to_numpy(float)
    if not ((t_r >= t_i[0]) & (t_r <= t_i[-1])).any():
        raise S.InputError(f"no truth epoch ({t_r[0]:.3f} .. {t_r[-1]:.3f} s) inside the IMU's time span "
                           f"({t_i[0]:.3f} .. {t_i[-1]:.3f} s, GPS seconds): a GPS week that disagrees with the "
                           f"truth's, or the truth of another drive?", source or f"{data.name} truth", S.T)
