"""Section ``[dataset]``: which drive, where its files are, and injected GNSS outages."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .base import check


@dataclass(frozen=True)
class OutageProtocol:
    """GNSS outages injected by protocol: ``duration_s`` every ``period_s``, the first ``start_after_first_fix_s``
    after the first GNSS fix; ``count`` = 0 means as many as fit."""

    start_after_first_fix_s: float = 150.0
    duration_s: float = 0.0
    period_s: float = 180.0
    count: int = 0

    def __post_init__(self):
        check(self.duration_s >= 0, "dataset.outages.duration_s", "must be >= 0")
        check(self.period_s > 0, "dataset.outages.period_s", "must be > 0")
        check(self.duration_s <= self.period_s, "dataset.outages.duration_s", "must not exceed period_s")
        check(self.count >= 0, "dataset.outages.count", "must be >= 0")


@dataclass(frozen=True)
class DatasetConfig:
    """Which data to load. ``kind`` selects the loader in :mod:`fgnav.datasets`."""

    name: str = "hguide-hill"
    kind: str = "hguide"
    #: loader-specific options (drive name, file paths, grade, seed ...); keys are checked by the loader
    options: dict = field(default_factory=dict)
    outages: OutageProtocol = field(default_factory=OutageProtocol)
    #: use only data in [t_start_s, t_end_s] on the display clock (None = all)
    t_start_s: float | None = None
    t_end_s: float | None = None
    #: ``kind = "files"``: one table per stream (``path``, ``format`` and the format's options; keys are checked by
    #: :mod:`fgnav.datasets.files`); a relative ``path`` is relative to the config file that states it
    imu: dict = field(default_factory=dict)
    gnss: dict = field(default_factory=dict)
    truth: dict = field(default_factory=dict)
    #: optional wheel-speed stream (``Dataset.odometer``, used when ``aiding.odometer.use``)
    odometer: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in STREAMS:
            value = getattr(self, name)
            check(isinstance(value, dict), f"dataset.{name}",
                  f"must be a table (path = ..., format = ...), got {value!r}")
        if self.t_start_s is not None and self.t_end_s is not None:
            check(self.t_end_s > self.t_start_s, "dataset.t_end_s",
                  f"must be > dataset.t_start_s ({self.t_start_s:g} s), got {self.t_end_s:g} s")


#: the stream tables of ``kind = "files"``
STREAMS = ("imu", "gnss", "truth", "odometer")


def resolve_stream_paths(data: dict, folder: Path) -> dict:
    """Make the ``path`` of each ``[dataset.<stream>]`` table of a parsed config absolute, relative to ``folder``
    (the folder of the config file that states it; called before ``extends`` merging)."""
    ds = data.get("dataset")
    if not isinstance(ds, dict):
        return data
    for name in STREAMS:
        table = ds.get(name)
        if isinstance(table, dict) and isinstance(table.get("path"), str):
            table["path"] = str((folder / Path(table["path"]).expanduser()).resolve())
    return data
