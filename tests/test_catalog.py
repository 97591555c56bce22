"""fgnav datasets: the catalogue lines are cached under a fingerprint of what they depend on."""

import os
import subprocess
import sys
from pathlib import Path

from fgnav import catalog
from fgnav.config import load_config

CONFIGS = Path(catalog.__file__).parent / "configs"


def _configs():
    return [(n, load_config(CONFIGS / f"{n}.toml")) for n in ("hguide-hill", "rtklib-car")]


def test_second_call_reads_the_cache_and_refresh_reloads(tmp_path, monkeypatch):
    monkeypatch.setenv("FGNAV_CACHE_DIR", str(tmp_path))
    calls = []
    monkeypatch.setattr(catalog, "_load_line", lambda cfg: calls.append(cfg.dataset.name) or f"line {len(calls)}")
    first = catalog.catalogue_lines(_configs())
    assert calls == ["hguide-hill", "rtklib-car"] and (tmp_path / catalog.CACHE_FILE).is_file()
    assert catalog.catalogue_lines(_configs()) == first and len(calls) == 2
    catalog.catalogue_lines(_configs(), refresh=True)
    assert len(calls) == 4


def test_a_changed_named_file_or_option_invalidates_its_line(tmp_path, monkeypatch):
    monkeypatch.setenv("FGNAV_CACHE_DIR", str(tmp_path / "cache"))
    f = tmp_path / "imu.csv"
    f.write_text("t_s\n")
    cfg = load_config(CONFIGS / "rtklib-car.toml")
    from fgnav.config import replace
    cfg = replace(cfg, dataset=replace(cfg.dataset, options={**cfg.dataset.options, "note_path": str(f)}))
    token = catalog._package_token()
    k1 = catalog.fingerprint(cfg, token)
    os.utime(f, ns=(1, 1))
    k2 = catalog.fingerprint(cfg, token)
    cfg2 = replace(cfg, dataset=replace(cfg.dataset, options={**cfg.dataset.options, "seed": 7}))
    assert len({k1, k2, catalog.fingerprint(cfg2, token)}) == 3


def test_unreadable_cache_is_ignored_and_rewritten(tmp_path, monkeypatch):
    monkeypatch.setenv("FGNAV_CACHE_DIR", str(tmp_path))
    (tmp_path / catalog.CACHE_FILE).write_text("{not json")
    monkeypatch.setattr(catalog, "_load_line", lambda cfg: "fresh")
    assert catalog.catalogue_lines(_configs()[:1]) == [("hguide-hill", "fresh")]
    assert "fresh" in (tmp_path / catalog.CACHE_FILE).read_text()


def test_cached_datasets_command_imports_no_loader(tmp_path):
    """A cache hit prints the list without pandas, scipy.signal, gtsam or numba."""
    root = str(Path(catalog.__file__).resolve().parents[1])
    env = {**os.environ, "FGNAV_CACHE_DIR": str(tmp_path),
           "PYTHONPATH": root + os.pathsep + os.environ.get("PYTHONPATH", "")}
    code = ("import sys, fgnav.catalog as c; c._load_line = lambda cfg: 'x'; from fgnav.cli import main; "
            "sys.argv = ['fgnav', 'datasets']; main()")
    subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, cwd=tmp_path)
    code = ("import sys; from fgnav.cli import main; sys.argv = ['fgnav', 'datasets']\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\n"
            "bad = [m for m in ('pandas', 'scipy.signal', 'gtsam', 'numba') if m in sys.modules]\n"
            "print('HEAVY', bad)")
    out = subprocess.run([sys.executable, "-c", code], env=env, check=True, capture_output=True, text=True,
                         cwd=tmp_path).stdout
    assert "HEAVY []" in out and "hguide-hill" in out
