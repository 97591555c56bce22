"""Result folders (fgnav.outfolder): staged and committed whole, never mixed, never clobbering a user's files.

Small data: 60 s of the simulated drive, the ``gnss`` backend (no figures unless a case needs them); the dataset
is loaded once per module.
"""

from __future__ import annotations

import io
import json
import os
from pathlib import Path

import pytest

from fgnav.cli import EXIT_BAD_INPUT, main
from fgnav.datasets import load_dataset
from fgnav.outfolder import MANIFEST, begin, commit
from fgnav.pipeline import default_out_dir, get_config, run

REPO = Path(__file__).resolve().parents[1]


def short_config_text(duration_s: float = 60.0, backend: str = "gnss") -> str:
    return (f'extends = "{REPO / "configs" / "sim-noise-free.toml"}"\nbackend = "{backend}"\n[dataset]\n'
            f'options = {{ seed = 1, duration_s = {duration_s}, imu_grade = "perfect", gnss_model = "perfect" }}\n'
            f'[evaluation]\nfigures = false\n')


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    folder = tmp_path_factory.mktemp("folders")
    p = folder / "short.toml"
    p.write_text(short_config_text())
    cfg = get_config(str(p))
    return {"config": p, "cfg": cfg, "data": load_dataset(cfg.dataset)}


def _run(sim, out, **kw):
    return run(sim["cfg"], out, progress=False, data=sim["data"], **kw)


def assert_consistent(folder: Path) -> dict:
    """metrics.json present; manifest lists exactly the files there; one run id in manifest, metrics, config."""
    manifest = json.loads((folder / MANIFEST).read_text())
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["run_id"] == manifest["run_id"]
    for rel in manifest["files"]:
        assert (folder / rel).is_file(), rel
    if manifest["command"] == "run":
        assert (folder / "config.toml").read_text().splitlines()[0] == f"# fgnav run {manifest['run_id']}"
    leftovers = [p for p in folder.rglob(".*") if p.name != MANIFEST]
    assert not leftovers
    return manifest


def test_run_writes_a_consistent_folder_and_leaves_no_staging(sim, tmp_path):
    res = _run(sim, tmp_path / "X")
    m = assert_consistent(tmp_path / "X")
    assert sorted(m["files"]) == ["config.toml", "metrics.json", "solution.csv", "table.md"]
    assert res.out_dir == (tmp_path / "X").resolve() and all(p.is_file() for p in res.files)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X"]


def test_second_run_refused_and_overwrite_clears_only_the_earlier_runs_files(sim, tmp_path):
    out = tmp_path / "X"
    _run(sim, out, figures=True)
    assert (out / "figures" / "trajectory.png").is_file()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError, match="already holds results"):
        _run(sim, out)
    _run(sim, out, figures=False, overwrite=True)
    m = assert_consistent(out)
    assert not (out / "figures").exists()            # the earlier run's figures went with it
    assert (out / "notes.txt").read_text() == "mine"  # a user's file stays
    assert "notes.txt" not in m["files"]


def test_folder_with_the_input_config_or_user_files_is_refused(sim, tmp_path):
    (tmp_path / "config.toml").write_text(sim["config"].read_text())
    (tmp_path / "solution.csv").write_text("my solution")
    for overwrite in (False, True):
        with pytest.raises(FileExistsError, match="no fgnav command wrote"):
            _run(sim, tmp_path, overwrite=overwrite)
    assert (tmp_path / "solution.csv").read_text() == "my solution"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.toml", "solution.csv"]


def test_an_empty_existing_folder_is_used(sim, tmp_path):
    (tmp_path / "X").mkdir()
    _run(sim, tmp_path / "X")
    assert_consistent(tmp_path / "X")


def test_evaluate_never_replaces_a_runs_metrics(sim, tmp_path, capsys):
    out = tmp_path / "X"
    _run(sim, out)
    before = {p: p.read_bytes() for p in out.iterdir()}
    rc = main(["evaluate", str(out / "solution.csv"), str(out / "solution.csv"), "--out", str(out)])
    assert rc == EXIT_BAD_INPUT
    assert "fgnav run" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in out.iterdir()} == before
    assert main(["evaluate", str(out / "solution.csv"), str(out / "solution.csv"), "--out", str(tmp_path / "E")]) == 0
    assert assert_consistent(tmp_path / "E")["command"] == "evaluate"


def test_concurrent_runs_one_wins_the_other_is_refused(sim, tmp_path):
    """Two runs staged at the same time into one new folder: the first commit wins whole, the second is refused
    (its staging folder removed); with overwrite the second replaces the first whole."""
    out = tmp_path / "X"
    a, b = begin(out, "run"), begin(out, "run")
    for st in (a, b):
        (st.path / "metrics.json").write_text(json.dumps({"run_id": st.run_id}))
        (st.path / "config.toml").write_text(f"# fgnav run {st.run_id}\n")
    commit(a)
    with pytest.raises(FileExistsError, match=r"already holds results .* \(written while this command ran"):
        commit(b)
    assert not b.path.exists()
    assert assert_consistent(out)["run_id"] == a.run_id
    c, d = begin(out, "run", overwrite=True), begin(out, "run", overwrite=True)
    for st in (c, d):
        (st.path / "metrics.json").write_text(json.dumps({"run_id": st.run_id}))
        (st.path / "config.toml").write_text(f"# fgnav run {st.run_id}\n")
    commit(c)
    commit(d)
    assert assert_consistent(out)["run_id"] == d.run_id
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X"]


def test_leftovers_of_a_killed_run_are_removed_by_the_next(sim, tmp_path):
    out = tmp_path / "X"
    _run(sim, out)
    (out / ".table.md.k3j2.tmp").write_text("half")
    (out / "figures").mkdir()
    (out / "figures" / ".trajectory.png.x1.tmp").write_bytes(b"half")
    dead = tmp_path / ".X.staging-999999999-abcdef"   # no such process
    dead.mkdir()
    (dead / "solution.csv").write_text("half")
    _run(sim, out, overwrite=True)
    assert_consistent(out)
    assert not dead.exists() and not list(out.rglob("*.tmp"))


def test_interrupted_run_keeps_the_earlier_results_whole(sim, tmp_path, monkeypatch):
    out = tmp_path / "X"
    _run(sim, out)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr("fgnav.pipeline.write_metrics_json", boom)
    with pytest.raises(KeyboardInterrupt):
        _run(sim, out, overwrite=True)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["X"]


@pytest.mark.parametrize("name", ["../../x", "/tmp/abs", "..", "a/../../b"])
def test_default_out_dir_stays_under_runs(sim, name):
    from dataclasses import replace  # noqa: PLC0415
    cfg = replace(sim["cfg"], dataset=replace(sim["cfg"].dataset, name=name))
    p = default_out_dir(cfg)
    assert p.parent == Path("runs") and ".." not in p.parts and "/" not in p.name and not p.name.startswith(".")


def _bad_replay_config(tmp_path: Path) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(f'[dataset]\nname = "x"\nkind = "kfgins"\noptions = {{ imu = "{tmp_path / "none.txt"}", '
                 f'gnss = "{tmp_path / "none2.txt"}", week = 2300 }}\n')
    return p


def test_replay_out_file_untouched_by_a_bad_input(tmp_path, capsys):
    f = tmp_path / "live.jsonl"
    f.write_text("earlier replay\n")
    rc = main(["replay", str(_bad_replay_config(tmp_path)), "--backend", "ekf", "--out", str(f),
               "--as-fast-as-possible"])
    assert rc == EXIT_BAD_INPUT
    assert capsys.readouterr().err.startswith("fgnav: error:")
    assert f.read_text() == "earlier replay\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml", "live.jsonl"]


def test_replay_backend_failure_is_one_error_line(sim, tmp_path, monkeypatch, capsys):
    from fgnav import replay as R  # noqa: PLC0415

    def failing(*a, **k):
        yield {"type": "estimate"}
        raise R.ReplayError("backend failed during replay: LinAlgError: Singular matrix")

    monkeypatch.setattr(R, "replay", failing)
    f = tmp_path / "live.jsonl"
    rc = main(["replay", str(sim["config"]), "--backend", "ekf", "--out", str(f), "--as-fast-as-possible"])
    err = capsys.readouterr().err
    assert rc == EXIT_BAD_INPUT and err.count("\n") == 1 and "Singular matrix" in err
    assert not f.exists()


def test_replay_refuses_a_run_folders_file(sim, tmp_path, capsys):
    _run(sim, tmp_path / "X")
    rc = main(["replay", str(sim["config"]), "--backend", "ekf", "--out", str(tmp_path / "X" / "metrics.json")])
    assert rc == EXIT_BAD_INPUT and "fgnav run" in capsys.readouterr().err
    assert_consistent(tmp_path / "X")


def test_closed_stdout_pipe_exits_quietly(monkeypatch, capsys):
    class Closed(io.StringIO):
        def write(self, s):
            raise BrokenPipeError(32, "Broken pipe")

    monkeypatch.setattr("sys.stdout", Closed())
    assert main(["datasets", "--brief"]) == 0
    assert capsys.readouterr().err == ""


def test_default_out_dirs_of_one_second_are_distinct(sim, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    first = default_out_dir(sim["cfg"])
    first.mkdir(parents=True)
    second = default_out_dir(sim["cfg"])
    assert second != first and second.parent == Path("runs")
