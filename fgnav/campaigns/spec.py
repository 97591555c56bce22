"""Campaign specs: a TOML file -> the list of tasks (one pipeline run each).

A spec (``fgnav sweep --example`` prints one)::

    [campaign]
    name = "example"
    configs = ["hguide-hill"]          # dataset names or config paths (relative to the spec file)
    backends = ["ekf", "isam2"]
    seeds = [1, 2]                     # dataset.options.seed; omit to keep each config's own
    [overrides]                        # applied to every task
    "dataset.t_end_s" = 200.0
    [grid]                             # every combination
    "imu.gyro_arw_deg_rthr" = [0.2, 0.3]
    [[cases]]                          # an explicit list (combined with each grid point)
    "aiding.gnss.pos_sigma_scale" = 1.0
    [random]                           # n seeded draws (combined with each grid point and case)
    n = 4
    seed = 0
    params = { "imu.acc_vrw_mps_rthr" = { low = 0.05, high = 0.2, log = true } }

Overrides are dotted config keys applied to the config's TOML dict *before* the typed loader, so that a bad key
or value gives the usual :class:`~fgnav.config.ConfigError` naming the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import BACKENDS, Config, ConfigError, config_from_dict
# the config reader with ``extends`` resolved (the typed loader's own first step)
from ..config import read_toml
from ..pipeline import resolve_config_path

SPEC_SECTIONS = ("campaign", "overrides", "grid", "cases", "random")
CAMPAIGN_KEYS = ("name", "configs", "backends", "seeds")


@dataclass(frozen=True)
class Task:
    """One pipeline run of a campaign: a config file, a backend, an optional seed and dotted-key overrides."""

    config_path: str
    backend: str
    seed: int | None = None
    overrides: dict = field(default_factory=dict)

    @property
    def task_id(self) -> str:
        """Stable id from the inputs: ``<config>-<backend>[-s<seed>]-<hash of the overrides>``."""
        text = json.dumps(self.overrides, sort_keys=True)
        digest = hashlib.sha1(f"{self.config_path}|{self.backend}|{self.seed}|{text}".encode()).hexdigest()[:8]
        seed = f"-s{self.seed}" if self.seed is not None else ""
        return f"{Path(self.config_path).stem}-{self.backend}{seed}-{digest}"

    def as_row(self) -> dict:
        """The task's input columns of the campaign table (overrides as ``set.<key>`` columns)."""
        row = {"task_id": self.task_id, "config": Path(self.config_path).stem, "backend": self.backend,
               "seed": self.seed}
        row.update({f"set.{k}": v for k, v in self.overrides.items()})
        return row


@dataclass(frozen=True)
class CampaignSpec:
    """A parsed spec: its name and the expanded tasks."""

    name: str
    tasks: tuple[Task, ...]
    source: str = ""


def set_dotted(data: dict, key: str, value) -> None:
    """Set ``a.b.c = value`` in a nested TOML dict (creating tables); a non-table on the way is a ConfigError."""
    parts = key.split(".")
    node = data
    for i, p in enumerate(parts[:-1]):
        nxt = node.setdefault(p, {})
        if not isinstance(nxt, dict):
            raise ConfigError(f"config key '{'.'.join(parts[:i + 1])}' is not a table (override '{key}')")
        node = nxt
    node[parts[-1]] = value


def config_dict(task: Task) -> dict:
    """The task's TOML dict: the config file (``extends`` resolved), backend, seed and overrides applied."""
    data = read_toml(Path(task.config_path))
    data["backend"] = task.backend
    if task.seed is not None:
        set_dotted(data, "dataset.options.seed", task.seed)
    for key, value in task.overrides.items():
        set_dotted(data, key, value)
    return data


def build_config(task: Task) -> Config:
    """The typed config of a task; errors name the key and the task."""
    return config_from_dict(config_dict(task), f"task {task.task_id} ({task.config_path})")


def _random_draws(section: dict, source: str) -> list[dict]:
    """``n`` seeded draws of ``params`` (``{low, high, log}`` each; log draws are uniform in log space)."""
    n = section.get("n", 0)
    params = section.get("params", {})
    if not isinstance(n, int) or n < 0 or not isinstance(params, dict):
        raise ConfigError(f"{source}: campaign key 'random': needs an integer n >= 0 and a table params")
    rng = np.random.default_rng(section.get("seed", 0))
    draws = [{} for _ in range(n)]
    for key, p in params.items():
        lo, hi, log = (p.get("low"), p.get("high"), bool(p.get("log", False))) if isinstance(p, dict) else (0, 0, 0)
        if not (isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and lo < hi and (lo > 0 or not log)):
            raise ConfigError(f"{source}: campaign key 'random.params.{key}': needs low < high (> 0 with log)")
        for d in draws:
            u = rng.uniform(math.log(lo), math.log(hi)) if log else rng.uniform(lo, hi)
            d[key] = float(math.exp(u) if log else u)
    return draws


def override_sets(data: dict, source: str = "") -> list[dict]:
    """Every override combination of a spec dict: common × grid product × cases × random draws."""
    common = data.get("overrides", {})
    grid = data.get("grid", {})
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{source}: campaign key 'grid.{key}': must be a non-empty list")
    points = [dict(zip(grid, combo)) for combo in itertools.product(*grid.values())] or [{}]
    cases = data.get("cases", [{}]) or [{}]
    draws = _random_draws(data["random"], source) if "random" in data else [{}]
    return [{**common, **p, **c, **r} for p in points for c in cases for r in draws]


def spec_from_dict(data: dict, base_dir: Path, source: str = "") -> CampaignSpec:
    """Validate a spec dict and expand it into tasks (configs × backends × seeds × override sets)."""
    unknown = sorted(set(data) - set(SPEC_SECTIONS))
    if unknown:
        raise ConfigError(f"{source}: unknown campaign section '{unknown[0]}'; allowed: {list(SPEC_SECTIONS)}")
    camp = data.get("campaign", {})
    bad = sorted(set(camp) - set(CAMPAIGN_KEYS))
    if bad:
        raise ConfigError(f"{source}: unknown campaign key 'campaign.{bad[0]}'; allowed: {list(CAMPAIGN_KEYS)}")
    configs, backends = camp.get("configs", []), camp.get("backends", [])
    if not configs or not backends:
        raise ConfigError(f"{source}: campaign keys 'campaign.configs' and 'campaign.backends' must be non-empty")
    wrong = [b for b in backends if b not in BACKENDS]
    if wrong:
        raise ConfigError(f"{source}: campaign key 'campaign.backends': unknown {wrong}; choose from {list(BACKENDS)}")
    paths = []
    for c in configs:
        p = base_dir / c if (base_dir / c).is_file() else None
        paths.append(str((p or resolve_config_path(c)).resolve()))
    seeds = camp.get("seeds") or [None]
    sets = override_sets(data, source)
    tasks = tuple(Task(p, b, s, o) for p in paths for b in backends for s in seeds for o in sets)
    ids = [t.task_id for t in tasks]
    if len(set(ids)) != len(ids):
        raise ConfigError(f"{source}: the spec lists the same task twice")
    return CampaignSpec(camp.get("name", Path(source).stem or "campaign"), tasks, source)


def load_spec(path: str | Path) -> CampaignSpec:
    """Read a campaign spec file (TOML)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"campaign spec {path} does not exist")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"{path}: not valid TOML: {e}") from None
    return spec_from_dict(data, path.parent, str(path))


EXAMPLE_SPEC = '''# fgnav sweep example: two backends x four noise settings on the first 200 s of the HGuide hill drive
[campaign]
name = "example"
configs = ["hguide-hill"]
backends = ["ekf", "isam2"]

[overrides]
"dataset.t_end_s" = 200.0
"evaluation.converged_after_alignment_s" = 30.0
"evaluation.figures" = false

[grid]
"imu.gyro_arw_deg_rthr" = [0.15, 0.3]
"aiding.gnss.pos_sigma_scale" = [1.0, 2.0]
'''
