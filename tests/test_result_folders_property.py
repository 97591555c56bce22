"""Property: whatever sequence of result-folder operations runs into one place (run, run --overwrite, evaluate,
replay --out into the folder), each possibly interrupted at a random file operation, the folder is always either
complete and consistent (metrics.json present, the manifest's files all there, one run id in manifest, metrics.json
and config.toml) or visibly incomplete (no metrics.json).

Interruption: the n-th ``os.replace``/``os.rename`` of the operation (the step that publishes a written file or a
staged folder) raises, as a ``kill -9`` at that moment would leave things. Small data (60 s of the simulated drive,
the ``gnss`` backend, no figures); the replay stream is a stub (the CLI's file handling is what is tested).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fgnav.cli import main
from fgnav.datasets import load_dataset
from fgnav.evaluation import evaluate_files
from fgnav.outfolder import MANIFEST
from fgnav.pipeline import get_config, run

REPO = Path(__file__).resolve().parents[1]


def short_config_text() -> str:
    return (f'extends = "{REPO / "configs" / "sim-noise-free.toml"}"\nbackend = "gnss"\n[dataset]\n'
            'options = { seed = 1, duration_s = 60.0, imu_grade = "perfect", gnss_model = "perfect" }\n'
            '[evaluation]\nfigures = false\n')


class Interrupted(BaseException):
    """Stands for the process dying (BaseException: no ``except Exception`` may swallow it)."""


@pytest.fixture(scope="module")
def env(tmp_path_factory):
    folder = tmp_path_factory.mktemp("prop")
    p = folder / "short.toml"
    p.write_text(short_config_text())
    cfg = get_config(str(p))
    data = load_dataset(cfg.dataset)
    res = run(cfg, folder / "seed", progress=False, data=data)
    return {"folder": folder, "config": p, "cfg": cfg, "data": data, "sol": res.out_dir / "solution.csv"}


def check_folder(out: Path) -> None:
    """Complete and consistent, or visibly incomplete."""
    if not (out / "metrics.json").exists():
        return
    manifest = json.loads((out / MANIFEST).read_text())
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["run_id"] == manifest["run_id"]
    assert "metrics.json" in manifest["files"]
    for rel in manifest["files"]:
        assert (out / rel).is_file(), rel
    if manifest["command"] == "run":
        assert (out / "config.toml").read_text().splitlines()[0] == f"# fgnav run {manifest['run_id']}"
        assert metrics["dataset"] == "sim-noise-free"
    else:
        assert manifest["command"] == "evaluate" and "solution_file" in metrics


def _op(env, out: Path, kind: str):
    if kind == "run":
        run(env["cfg"], out, progress=False, data=env["data"], figures=False)
    elif kind == "overwrite":
        run(env["cfg"], out, progress=False, data=env["data"], figures=False, overwrite=True)
    elif kind == "evaluate":
        evaluate_files(env["sol"], env["sol"], out_dir=out)
    else:  # replay --out into the folder (a file of the user's as far as the run is concerned)
        main(["replay", str(env["config"]), "--backend", "ekf", "--as-fast-as-possible", "--out",
              str(out / "live.jsonl")])


@contextlib.contextmanager
def interrupt_at(n: int | None):
    """Make the n-th os.replace / os.rename raise :class:`Interrupted` (None: never)."""
    real = {"replace": os.replace, "rename": os.rename}
    calls = [0]

    def wrap(name):
        def f(*a, **k):
            calls[0] += 1
            if n is not None and calls[0] == n:
                raise Interrupted
            return real[name](*a, **k)
        return f

    os.replace, os.rename = wrap("replace"), wrap("rename")
    try:
        yield
    finally:
        os.replace, os.rename = real["replace"], real["rename"]


OPS = st.lists(st.tuples(st.sampled_from(["run", "overwrite", "evaluate", "replay"]),
                         st.one_of(st.none(), st.integers(1, 12))), min_size=1, max_size=4)


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=OPS)
def test_folder_is_complete_and_consistent_or_visibly_incomplete(env, ops, monkeypatch, capsys):
    from fgnav import replay as R  # noqa: PLC0415

    def stub(*a, **k):
        yield {"type": "estimate", "t_s": 1.0}
        yield {"type": "summary", "dataset": "x", "backend": "ekf", "n_estimates": 1, "wall_time_s": 0.1,
               "latency_s": {"p50": None, "p95": None, "max": None},
               "messages": {"gnss": 0, "gnss_late_used": 0, "gnss_dropped": 0}}

    monkeypatch.setattr(R, "replay", stub)
    place = env["folder"] / "place"
    shutil.rmtree(place, ignore_errors=True)
    for p in env["folder"].glob(".place.staging-*"):
        shutil.rmtree(p)
    out = place / "X"
    for kind, n in ops:
        with interrupt_at(n), contextlib.suppress(Interrupted, FileExistsError):
            _op(env, out, kind)
        check_folder(out)
    capsys.readouterr()


@pytest.mark.parametrize("second", ["overwrite", "evaluate"])
def test_every_interruption_point_of_a_second_operation(env, second):
    """Exhaustively: a complete run, then ``second`` interrupted at each of its file operations in turn."""
    completed = False
    for n in range(1, 30):
        out = env["folder"] / f"every-{second}-{n}"
        _op(env, out, "run")
        with interrupt_at(n), contextlib.suppress(Interrupted):
            try:
                _op(env, out, second)
            except FileExistsError:  # evaluate into a run's folder: refused before any write
                pass
            completed = True
        check_folder(out)
        if completed:
            break
    assert completed  # every point up to the end was tried
