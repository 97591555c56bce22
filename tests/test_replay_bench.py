"""bench/run_all.py: discovery, per-script arguments, timeouts and failures, and the Markdown summary.

The runner is exercised on small stand-in scripts written into a temporary ``bench`` folder (the real benchmarks
take minutes; they are run by ``python bench/run_all.py`` itself, not by the tests).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

RUN_ALL = Path(__file__).resolve().parents[1] / "bench" / "run_all.py"
#: a script that sleeps this long is stopped by a timeout this short [s]
SLEEP_S, TIMEOUT_S = 30.0, 2.0


@pytest.fixture()
def runner(tmp_path, monkeypatch):
    spec = importlib.util.spec_from_file_location("run_all_under_test", RUN_ALL)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    bench = tmp_path / "bench"
    bench.mkdir()
    monkeypatch.setattr(mod, "BENCH", bench)
    monkeypatch.setattr(mod, "ROOT", tmp_path)
    monkeypatch.setattr(mod, "RESULTS", bench / "results")
    (bench / "bench_alpha.py").write_text(
        "import sys\nRUN_ALL_ARGS = {'full': ['big'], 'quick': ['small', '--n', '3']}\n"
        "print('## alpha figures')\nprint('| what | value |')\nprint('|---|---|')\n"
        "print(f'| args | {\" \".join(sys.argv[1:])} |')\n")
    (bench / "bench_broken.py").write_text("import sys\nprint('partial figure 1.5')\n"
                                           "sys.stderr.write('Traceback: ValueError: bad thing\\n')\nsys.exit(3)\n")
    (bench / "bench_slow.py").write_text(f"import time\nprint('started', flush=True)\ntime.sleep({SLEEP_S})\n")
    (bench / "bench_quickflag.py").write_text("import sys\n# accepts --quick\nprint('argv', sys.argv[1:])\n")
    (bench / "common.py").write_text("raise SystemExit('common.py is a helper, not a benchmark')\n")
    return mod, bench


def test_discovery_finds_only_bench_scripts(runner):
    mod, _ = runner
    assert [p.name for p in mod.discover()] == ["bench_alpha.py", "bench_broken.py", "bench_quickflag.py",
                                                "bench_slow.py"]
    assert [p.name for p in mod.discover(["alpha", "bench_slow.py"])] == ["bench_alpha.py", "bench_slow.py"]


def test_arguments_come_from_the_script_then_the_table_then_quick_flag(runner, monkeypatch):
    mod, bench = runner
    assert mod.script_args(bench / "bench_alpha.py", quick=True) == ["small", "--n", "3"]
    assert mod.script_args(bench / "bench_alpha.py", quick=False) == ["big"]
    assert mod.script_args(bench / "bench_quickflag.py", quick=True) == ["--quick"]
    assert mod.script_args(bench / "bench_quickflag.py", quick=False) == []
    monkeypatch.setitem(mod.DEFAULT_ARGS, "bench_broken.py", {"full": ["x"], "quick": ["y"]})
    assert mod.script_args(bench / "bench_broken.py", quick=True) == ["y"]


def test_summary_holds_figures_failures_and_timeouts(runner, capsys):
    mod, bench = runner
    out = bench / "results" / "summary.md"
    rc = mod.main(["--quick", "--timeout", str(TIMEOUT_S), "--out", str(out)])
    assert rc == 1                                              # one script failed, one timed out
    text = out.read_text()
    assert text.strip() in capsys.readouterr().out              # the summary is also printed
    assert "| args | small --n 3 |" in text                     # the script's own table, its quick arguments
    assert "### alpha figures" in text                          # its headings one level down
    assert "failed (exit 3)" in text and "ValueError: bad thing" in text and "partial figure 1.5" in text
    assert f"timeout after {TIMEOUT_S:.0f} s" in text and "started" in text
    assert "argv ['--quick']" in text
    for name in ("bench_alpha.py", "bench_broken.py", "bench_quickflag.py", "bench_slow.py"):
        assert f"| {name} | `python {Path('bench') / name}" in text
    assert "common.py" not in text


def test_a_run_where_every_script_succeeds_exits_zero(runner):
    mod, bench = runner
    out = bench / "results" / "s.md"
    assert mod.main(["--only", "alpha", "quickflag", "--out", str(out)]) == 0
    text = out.read_text()
    assert "| bench_alpha.py |" in text and "| bench_quickflag.py |" in text and "bench_slow" not in text
    assert "failed" not in text and "timeout" not in text
