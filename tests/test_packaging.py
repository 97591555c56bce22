"""The package is self-contained: a wheel built from the repository, installed into a fresh virtual environment
(``--system-site-packages`` only to reuse the installed numpy/gtsam/... wheels), finds its configs and the shipped
real drives from an empty folder — ``fgnav datasets`` lists every config and ``fgnav run`` runs one by name and one
``extends``-ing a packaged config."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: the configs the repository ships (each must be listed by the installed package)
SHIPPED = sorted(p.stem for p in (REPO / "fgnav" / "configs").glob("*.toml"))


def _run(cmd, cwd, timeout_s=120):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "FGNAV_DATA")}
    env["MPLBACKEND"] = "Agg"
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.slow
def test_wheel_installs_and_runs_from_an_empty_folder(tmp_path):
    wheels = tmp_path / "wheels"
    r = _run([sys.executable, "-m", "pip", "wheel", str(REPO), "--no-deps", "-q", "-w", str(wheels)], cwd=tmp_path,
             timeout_s=300)
    assert r.returncode == 0, r.stderr
    (whl,) = wheels.glob("fgnav-*.whl")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    r = _run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(whl)], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    empty = tmp_path / "empty"
    empty.mkdir()
    r = _run([str(py), "-c", "import fgnav, fgnav.datasets as d; print(fgnav.__file__); print(d.data_dir())"], empty)
    pkg_file, data = r.stdout.split()
    assert Path(pkg_file).is_relative_to(env_dir), "the venv imported another fgnav"
    assert (Path(data) / "rtklib_car" / "LICENSE_BSD3.txt").is_file()
    assert (Path(data) / "nagoya_urban" / "LICENSE_MIT.txt").is_file()

    fgnav = str(env_dir / "bin" / "fgnav")
    r = _run([fgnav, "datasets", "--brief"], empty)
    assert r.returncode == 0, r.stderr
    table, hint = r.stdout.split("\n\n", 1)
    assert sorted(line.split()[0] for line in table.splitlines()) == SHIPPED
    assert "fgnav inspect" in hint and 'kind = "files"' in hint

    # a packaged config by name (the shipped Boulder car data), raw GNSS backend
    r = _run([fgnav, "run", "rtklib-car", "--backend", "gnss", "--no-figures", "--quiet", "--out", "r1"], empty)
    assert r.returncode == 0, r.stderr
    m = json.loads((empty / "r1" / "metrics.json").read_text())
    # the raw fixes of the set carry the SPP error model: about 1.1 m / 2.2 m sigmas, so metres, not 0 and not 100
    assert 0.3 < m["errors"]["all"]["horizontal_m"]["rms"] < 5.0
    # a user's config extending a packaged one by its installed path, cut to 2 minutes, EKF
    base = Path(pkg_file).parent / "configs" / "rtklib-car.toml"
    (empty / "short.toml").write_text(f'extends = "{base.as_posix()}"\n[dataset]\nt_end_s = 120.0\n')
    r = _run([fgnav, "run", "short.toml", "--backend", "ekf", "--no-figures", "--quiet", "--out", "r2"], empty)
    assert r.returncode == 0, r.stderr
    m = json.loads((empty / "r2" / "metrics.json").read_text())
    assert m["data_duration_s"] == pytest.approx(120.0, abs=1.0)
    assert m["errors"]["all"]["horizontal_m"]["rms"] < 5.0
