"""The dataset catalogue of ``fgnav datasets``: one line per config the CLI knows, cached on disk.

A line needs the whole data set loaded (rows, rates, outages, truth source); the simulated sets are generated
to get there (tens of seconds). The lines are therefore kept in ``<cache>/datasets.json`` (``FGNAV_CACHE_DIR``,
else ``$XDG_CACHE_HOME/fgnav``, else ``~/.cache/fgnav``), each under a fingerprint of everything it depends on:

- the config's resolved TOML (the dataset section, its options and outages);
- the size and modification time of every file the config names and of every module of the package (a changed
  loader or simulator changes the line);
- the versions of the data packages (``onavdata`` ships the HGuide drives, ``gtsam`` the KITTI drive).

A hit costs a few stats and no heavy import (no pandas loaders, no scipy.signal, no gtsam); ``--refresh``
recomputes every line. The cache file is written atomically; an unreadable one is ignored and rewritten.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from importlib import metadata
from pathlib import Path

#: printed by ``fgnav datasets`` after the list
ADD_A_DRIVE = """Your own drive: point fgnav at its files and let it write a starter config,
    fgnav inspect imu.csv gnss.pos --write-config mydrive.toml && fgnav run mydrive.toml
or write [dataset] kind = "files" with one table per stream ([dataset.imu], [dataset.gnss], optional
[dataset.truth]), each with path and format (kfgins, rtklib-pos, gnsslogger, nmea, rosbag, csv, hguide, kitti);
README.md, section "Your own drive". Configs are found by name in ./configs and in the package."""

CACHE_FILE = "datasets.json"
#: the packages whose data some loaders read
DATA_PACKAGES = ("onavdata", "gtsam")
PACKAGE_DIR = Path(__file__).resolve().parent
#: the configs shipped in the package
REPO_CONFIGS = PACKAGE_DIR / "configs"


def config_folders() -> tuple[Path, Path]:
    """Where configs are found by name, first match wins: ``./configs``, then the package's."""
    return Path.cwd() / "configs", REPO_CONFIGS


def cache_dir() -> Path:
    """Where the catalogue cache lives (see the module docstring)."""
    if os.environ.get("FGNAV_CACHE_DIR"):
        return Path(os.environ["FGNAV_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fgnav"


def _stat_token(p: Path) -> str:
    st = p.stat()
    return f"{p}:{st.st_size}:{st.st_mtime_ns}"


def _named_files(obj) -> list[Path]:
    """Every existing file named by a string anywhere in a (nested) config value."""
    if dataclasses.is_dataclass(obj):
        obj = dataclasses.asdict(obj)
    if isinstance(obj, dict):
        return [p for v in obj.values() for p in _named_files(v)]
    if isinstance(obj, (list, tuple)):
        return [p for v in obj for p in _named_files(v)]
    if isinstance(obj, str) and obj and len(obj) < 4096:
        p = Path(obj).expanduser()
        return [p.resolve()] if p.is_file() else []
    return []


def _package_token() -> str:
    """Sizes and times of the package's modules and data files (a hash: one short string)."""
    h = hashlib.sha256()
    for p in sorted(PACKAGE_DIR.rglob("*")):
        if p.is_file() and "__pycache__" not in p.parts:
            h.update(_stat_token(p).encode())
    return h.hexdigest()


def _versions() -> str:
    out = []
    for name in DATA_PACKAGES:
        try:
            out.append(f"{name}={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            out.append(f"{name}=none")
    return ",".join(out)


def fingerprint(cfg, package_token: str) -> str:
    """The key of one catalogue line (see the module docstring)."""
    from .config import resolved_toml  # noqa: PLC0415 (config is light; kept local like the CLI's imports)

    h = hashlib.sha256(resolved_toml(cfg).encode())
    for p in _named_files(cfg.dataset):
        h.update(_stat_token(p).encode())
    h.update(package_token.encode())
    h.update(_versions().encode())
    return h.hexdigest()


def summary_line(d) -> str:
    """The catalogue line of a loaded :class:`fgnav.types.Dataset`."""
    truth = d.meta.get("truth_source", "none" if d.truth is None else "yes")
    return (f"{d.duration_s / 60:.1f} min, IMU {len(d.imu)} rows @ {d.imu_rate_hz:.1f} Hz, "
            f"GNSS {len(d.gnss)} fixes @ {d.gnss_rate_hz:.2f} Hz, outages {len(d.outages)}, truth: {truth}")


def _read_cache(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return data if isinstance(data, dict) else {}
    except (OSError, ValueError):
        return {}


def _load_line(cfg) -> str:
    import warnings  # noqa: PLC0415

    from .datasets import load_dataset  # noqa: PLC0415 (pandas-heavy: only on a cache miss)

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return summary_line(load_dataset(cfg.dataset))


def catalogue_lines(configs: list[tuple[str, object]], refresh: bool = False) -> list[tuple[str, str]]:
    """(name, line) per (name, Config); a set that cannot be loaded gets its error as its line (and is not
    cached). Lines are taken from the cache unless ``refresh``; new lines are written back."""
    from .util import atomic_write_text  # noqa: PLC0415

    path = cache_dir() / CACHE_FILE
    old = {} if refresh else _read_cache(path)
    token = _package_token()
    rows, cache = [], {}
    for name, cfg in configs:
        key = fingerprint(cfg, token)
        line = old.get(key)
        if line is None:
            try:
                line = _load_line(cfg)
            except Exception as e:  # report and go on: one broken set must not hide the others
                rows.append((name, f"cannot load: {type(e).__name__}: {e}"))
                continue
        cache[key] = line
        rows.append((name, line))
    if cache != old:  # only the current lines are kept: the file stays as small as the catalogue
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            atomic_write_text(path, json.dumps(cache, indent=0, sort_keys=True))
        except OSError:
            pass  # a read-only home: the catalogue still prints, it is only not kept
    return rows
