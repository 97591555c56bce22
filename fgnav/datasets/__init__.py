"""Dataset registry: ``load_dataset(cfg.dataset) -> Dataset``.

A loader kind (``DatasetConfig.kind``) maps to a function ``load(cfg: DatasetConfig) -> Dataset`` in one of
the modules below: real drives in :mod:`fgnav.datasets.real`, simulated/semi-synthetic sets in
:mod:`fgnav.datasets.synthetic`, a user's own files (``kind = "files"``) in :mod:`fgnav.datasets.files`. Injected outages (``[dataset.outages]``) are applied here, once, for every kind.
"""

from __future__ import annotations

import importlib
import os
from pathlib import Path

from .. import schema as S
from ..catalog import ADD_A_DRIVE  # noqa: F401 (re-exported: the text of fgnav datasets)
from ..config import DatasetConfig
from ..io.checks import check_imu_gnss
from ..types import Dataset
from .physics import check_gyro_axes
from .window import check_truth_overlap, cut_to_window, note_streams_past_imu

#: loader kind -> "module:function"
_LOADERS: dict[str, str] = {
    "hguide": "fgnav.datasets.real:load_hguide",
    "rtklib-car": "fgnav.datasets.real:load_rtklib_car",
    "kitti": "fgnav.datasets.real:load_kitti",
    "kfgins": "fgnav.datasets.real:load_kfgins",
    "nagoya": "fgnav.datasets.synthetic:load_nagoya",
    "hguide-motox": "fgnav.datasets.synthetic:load_hguide_motox",
    "sim": "fgnav.datasets.synthetic:load_sim",
    "scenario": "fgnav.datasets.synthetic:load_scenario",
    "rtklib-car-spp": "fgnav.datasets.synthetic:load_rtklib_car_spp",
    "files": "fgnav.datasets.files:load_files",
}


#: the real drives shipped as package data (the repository's top-level ``data/`` points here)
PACKAGE_DATA = Path(__file__).resolve().parents[1] / "data"


def data_dir() -> Path:
    """The folder of the shipped real drives (``rtklib_car/``, ``nagoya_urban/``): ``$FGNAV_DATA`` if set, else the
    installed package's ``fgnav/data`` (the repository's ``data/``)."""
    env = os.environ.get("FGNAV_DATA")
    return Path(env) if env else PACKAGE_DATA


def outage_windows(first_fix_s: float, t_end_s: float, start_after_s: float, duration_s: float,
                   period_s: float, count: int = 0) -> list[tuple[float, float]]:
    """Outage windows ``duration_s`` long every ``period_s``, the first ``start_after_s`` after the first fix."""
    out = []
    if duration_s <= 0:
        return out
    t = first_fix_s + start_after_s
    while t + duration_s <= t_end_s and (count == 0 or len(out) < count):
        out.append((t, t + duration_s))
        t += period_s
    return out


def load_dataset(cfg: DatasetConfig) -> Dataset:
    """Load, validate and (if configured) cut and outage-inject the dataset ``cfg`` describes."""
    if cfg.kind not in _LOADERS:
        raise ValueError(f"config key 'dataset.kind': unknown dataset kind {cfg.kind!r}; "
                         f"choose one of {sorted(_LOADERS)}")
    mod, fn = _LOADERS[cfg.kind].split(":")
    data: Dataset = getattr(importlib.import_module(mod), fn)(cfg)
    data.name = cfg.name
    check_truth_overlap(data)
    cut_to_window(data, cfg)
    note_streams_past_imu(data)
    # the gyro's turning must match the GNSS course (catches deg/s data, sign errors and clock mix-ups)
    course = check_imu_gnss(data.imu, data.gnss, f"{cfg.name} IMU", f"{cfg.name} GNSS", strict=False)
    check_gyro_axes(data)
    data.meta["gyro_course_ratio"] = None if course is None else float(course.ratio)
    p = cfg.outages
    if p.duration_s > 0:
        t_fix = float(data.gnss[S.T].iloc[0])
        t_end = float(data.imu[S.T].iloc[-1])
        data.outages = sorted(data.outages + outage_windows(t_fix, t_end, p.start_after_first_fix_s, p.duration_s,
                                                           p.period_s, p.count))
    return data


def known_kinds() -> list[str]:
    return sorted(_LOADERS)
