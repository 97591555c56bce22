"""Regenerate a benchmark set and write it in KF-GINS text formats for outside tools (a bench tool: it sits above
fgnav's config, dataset and pipeline layers, so it lives outside the package; ``bench/make_datasets.py`` runs it).

``generate(name, seed, out_dir)`` loads the set ``configs/<name>.toml`` (seed overridden where the kind has one),
and writes into ``out_dir/<name>/``:

- ``imu.txt``      KF-GINS IMU increments (seconds of week, Δθ [rad], Δv [m/s], body FRD), :mod:`fgnav.io.kfgins`
- ``gnss.txt``     KF-GINS GNSS (7 columns, or 13 with velocity)
- ``truth.nav``    KF-GINS truth (only if the truth has velocity and attitude)
- ``gnss.csv``, ``truth.csv``  every column of the fgnav streams (phone columns, sigmas ...)
- ``outages.txt``  one outage window per line (t_start_s t_end_s, GPS seconds)
- ``meta.json``    the dataset's meta plus lever arms, GPS week of the text files and the config used
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from fgnav import schema as S
from fgnav.config import load_config
from fgnav.datasets import load_dataset
from fgnav.io import kfgins
from fgnav.pipeline import resolve_config_path
from fgnav.util import write_json

#: loader kinds whose sets take ``options.seed``
SEEDED_KINDS = ("sim", "nagoya", "hguide-motox", "rtklib-car-spp")


def load_set(name: str, seed: int | None = None):
    """The :class:`fgnav.types.Dataset` of config ``name`` (seed overridden for seeded kinds) and the config."""
    cfg = load_config(resolve_config_path(name))
    dcfg = cfg.dataset
    if seed is not None:
        if dcfg.kind not in SEEDED_KINDS:
            raise ValueError(f"dataset {name!r} (kind {dcfg.kind!r}) is real data and takes no seed")
        dcfg = replace(dcfg, options={**dcfg.options, "seed": int(seed)})
        cfg = replace(cfg, dataset=dcfg)
    return load_dataset(dcfg), cfg


def generate(name: str, seed: int | None = None, out_dir: str | Path = "runs/datasets") -> dict:
    """Regenerate set ``name`` (a config name or a ``.toml`` path) and write it to ``out_dir/<name>`` (see the module
    docstring); returns the paths."""
    data, cfg = load_set(name, seed)
    name = Path(name).stem if name.endswith(".toml") else name
    folder = Path(out_dir) / name
    folder.mkdir(parents=True, exist_ok=True)
    paths = {"imu": folder / "imu.txt", "gnss": folder / "gnss.txt", "gnss_csv": folder / "gnss.csv",
             "outages": folder / "outages.txt", "meta": folder / "meta.json"}
    week = kfgins.write_kfgins_imu(paths["imu"], data.imu, rate_hz=data.imu_rate_hz)
    kfgins.write_kfgins_gnss(paths["gnss"], data.gnss)
    data.gnss.to_csv(paths["gnss_csv"], index=False, float_format="%.12g")
    if data.truth is not None:
        paths["truth_csv"] = folder / "truth.csv"
        data.truth.to_csv(paths["truth_csv"], index=False, float_format="%.12g")
        if all(c in data.truth.columns for c in S.VEL + S.ATT):
            paths["truth_nav"] = folder / "truth.nav"
            kfgins.write_kfgins_nav(paths["truth_nav"], data.truth)
    np.savetxt(paths["outages"], np.array(data.outages, float).reshape(-1, 2), fmt="%.6f")
    meta = dict(data.meta)
    meta.update({
        "name": name, "kfgins_gps_week": week,
        "lever_arm_b_m": None if data.lever_arm_b_m is None else np.asarray(data.lever_arm_b_m).tolist(),
        "truth_lever_arm_b_m": np.asarray(data.truth_lever_arm_b_m).tolist(),
        "t_display0_s": data.t_display0_s, "duration_s": data.duration_s, "imu_rows": len(data.imu),
        "gnss_rows": len(data.gnss), "dataset_config": {"kind": cfg.dataset.kind, "options": cfg.dataset.options},
    })
    write_json(paths["meta"], meta)
    return {k: str(v) for k, v in paths.items()}
