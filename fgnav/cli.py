"""Command-line interface: ``fgnav run | compare | replay | datasets | evaluate | sweep | tune``.

Bad input and bad configuration end with one line ``fgnav: error: ...`` naming the file, key, column or row,
and exit status 2 — never a traceback (``--debug`` shows it).
"""

from __future__ import annotations

import argparse
import contextlib
import gc
import logging
import os
import re
import sys
import warnings
from dataclasses import replace
from pathlib import Path

from .backends import BACKEND_NAMES, CATALOGUE, ONLINE_BACKENDS
from .config import ConfigError

# start-up: this module imports no numpy/pandas (``fgnav --help`` stays fast); each command imports what it uses

EXIT_BAD_INPUT = 2
#: Arrow's allocator in a command's process unless the environment names one (``ARROW_DEFAULT_MEMORY_POOL``, read
#: when pyarrow loads: pandas loads it): the system allocator hands the text writer's freed chunks back to the heap
#: the rest of the run reuses; with pyarrow's default (mimalloc) a full-rate run's peak was ≈ 40 MB higher
ARROW_MEMORY_POOL = "system"
#: a run stopped by SIGINT/SIGTERM (128 + SIGINT, the shell's convention); its partial results are written
EXIT_INTERRUPTED = 130


def _cmd_run(args) -> int:
    from .evaluation import comparison_table_markdown  # noqa: PLC0415 (pandas-heavy paths load per command)
    from .pipeline import default_out_dir, get_config, run  # noqa: PLC0415 (as above)

    cfg = get_config(args.config, args.backend)
    if args.format is not None:
        cfg = replace(cfg, evaluation=replace(cfg.evaluation, solution_format=args.format))
    out = Path(args.out) if args.out else default_out_dir(cfg)
    res = run(cfg, out, progress=not args.quiet, figures=False if args.no_figures else None,
              overwrite=args.overwrite)
    rows = {"gnss (raw fixes)": res.gnss_metrics} if cfg.backend != "gnss" else {}
    rows[cfg.backend] = res.metrics
    print(comparison_table_markdown(rows, "all"))
    print()
    print(comparison_table_markdown(rows, "converged"))
    if res.gnss_metrics is not None:
        print(f"\nraw GNSS evaluated at the antenna; lever arm: {res.gnss_metrics.get('lever_arm_source')}")
    print(f"\nresults in {res.out_dir}")
    if res.metrics.get("partial"):
        print(f"fgnav: interrupted: partial results (to t = {res.metrics.get('partial_t_end_s')} s) in "
              f"{res.out_dir}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


def _cmd_compare(args) -> int:
    from .compare import compare, row_label, timing_table_markdown  # noqa: PLC0415 (pandas-heavy, per command)
    from .evaluation import comparison_table_markdown  # noqa: PLC0415 (as above)
    from .pipeline import get_config  # noqa: PLC0415 (as above)

    cfg = get_config(args.config)
    backends = [b.strip() for b in args.backends.split(",") if b.strip()]
    bad = [b for b in backends if b not in BACKEND_NAMES]
    if bad or not backends:
        raise ConfigError(f"--backends: unknown backend(s) {bad}; choose from {list(BACKEND_NAMES)}")
    out = Path(args.out) if args.out else Path("runs") / f"{cfg.dataset.name}-compare"
    res = compare(cfg, backends, out, progress=not args.quiet, overwrite=args.overwrite)
    rows = {row_label(k): m for k, m in res.metrics.items()}
    print(comparison_table_markdown(rows, "converged"))
    print()
    print(timing_table_markdown(res.timing))
    g = res.metrics.get("gnss")
    if g is not None:
        print(f"\nraw GNSS evaluated at the antenna; lever arm: {g.get('lever_arm_source')}")
    print(f"\nreport: {res.out_dir / 'report.html'}")
    for name, msg in res.failed.items():
        print(f"fgnav: error: backend {name} failed: {msg}", file=sys.stderr)
    if res.partial:
        print(f"fgnav: interrupted: partial comparison in {res.out_dir}", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 1 if res.failed else 0


def _cmd_datasets(args) -> int:
    from .catalog import ADD_A_DRIVE, catalogue_lines, config_folders  # noqa: PLC0415 (data only on a miss)
    from .config import load_config  # noqa: PLC0415

    seen = {}
    for folder in config_folders():
        for p in sorted(folder.glob("*.toml")) if folder.is_dir() else []:
            seen.setdefault(p.stem, p)
    rows, loadable = [], []
    for name, path in sorted(seen.items()):
        try:
            cfg = load_config(path)
        except ConfigError as e:
            rows.append((name, f"bad config: {e}"))
            continue
        if args.brief:
            rows.append((name, f"kind={cfg.dataset.kind} ({path})"))
        else:
            loadable.append((name, cfg))
    rows = sorted(rows + catalogue_lines(loadable, refresh=args.refresh))
    width = max(len(r[0]) for r in rows) if rows else 0
    for name, text in rows:
        print(f"{name:<{width}}  {text}")
    print(f"\n{ADD_A_DRIVE}")
    return 0


def _cmd_inspect(args) -> int:
    from .inspect_report import run_inspect

    return run_inspect(args.paths, args.week, args.write_config, args.name)


def _cmd_evaluate(args) -> int:
    from .evaluation import evaluate_files, section_table_markdown  # noqa: PLC0415 (pandas-heavy, per command)

    metrics = evaluate_files(args.solution, args.reference, out_dir=args.out)
    print(section_table_markdown(metrics))
    return 0


def _cmd_replay(args) -> int:
    from .pipeline import get_config  # noqa: PLC0415 (pandas-heavy, per command)
    from .replay import LatencyModel, replay  # noqa: PLC0415 (as above)
    from .util import atomic_open  # noqa: PLC0415 (numpy: as above)

    cfg = get_config(args.config)
    latency = LatencyModel(gnss_delay_s=args.gnss_delay_s, gnss_jitter_s=args.gnss_jitter_s,
                           max_delay_s=args.max_delay_s, in_order=not args.out_of_order, seed=args.seed)
    speed = None if args.as_fast_as_possible else args.speed
    stream = replay(cfg, args.backend, latency=latency, speed=speed)
    if args.out:
        _check_replay_out(Path(args.out))
        # a temporary file renamed at the end: an existing FILE is replaced only by a complete replay
        with atomic_open(args.out, "w") as out:
            summary = _stream_replay(stream, out)
    else:
        summary = _stream_replay(stream, sys.stdout)
    if summary is not None:
        lat, m = summary["latency_s"], summary["messages"]

        def ms(v):
            return "—" if v is None else f"{1e3 * v:.1f}"

        print(f"fgnav replay {summary['dataset']} {summary['backend']}: {summary['n_estimates']} estimates; latency "
              f"p50 {ms(lat['p50'])} ms, p95 {ms(lat['p95'])} ms, max {ms(lat['max'])} ms; GNSS {m['gnss']} fixes, "
              f"{m['gnss_late_used']} late but used, {m['gnss_dropped']} dropped (later than {latency.max_delay_s} s); "
              f"{summary['wall_time_s']:.1f} s wall", file=sys.stderr)
    return 0


def _cmd_warm_up(args) -> int:
    from .backends.ekf.warmup import warm_up_kernels  # noqa: PLC0415 (deferred: numba loads only here)

    print(f"numba kernels compiled or loaded from the cache in {warm_up_kernels():.1f} CPU s")
    return 0


def _cmd_sweep(args) -> int:
    from .campaigns.cli import sweep_command  # deferred: dask is imported only by the campaign commands

    return sweep_command(args)


def _cmd_tune(args) -> int:
    from .campaigns.cli import tune_command  # deferred: dask and optuna only for the campaign commands

    return tune_command(args)


def _check_replay_out(path: Path) -> None:
    """Refuse a folder, or a file a result folder's manifest lists (a run's ``metrics.json`` ...)."""
    from .outfolder import target_file_of_result  # noqa: PLC0415 (per command, as the other imports here)

    if path.is_dir():
        raise IsADirectoryError(f"--out {path}: is a folder; give a file name")
    owner = target_file_of_result(path)
    if owner is not None:
        raise FileExistsError(f"--out {path}: the file belongs to the results of 'fgnav {owner}'; choose another")


def _stream_replay(stream, out) -> dict | None:
    """Write each replayed message as one JSON line to ``out``; returns the summary (None if none came)."""
    from .replay import ReplayError  # noqa: PLC0415 (per command)
    from .runctl import install_stop_handlers  # noqa: PLC0415 (tqdm: per command)
    from .schema import InputError  # noqa: PLC0415 (pandas: per command)
    from .util import dumps_json  # noqa: PLC0415 (numpy: per command)

    summary = None
    # a first SIGINT/SIGTERM ends the replay cleanly with a summary marked partial; a second aborts
    with install_stop_handlers():
        try:
            for d in stream:
                out.write(dumps_json(d, indent=None))
                out.flush()                     # each estimate leaves the moment it exists
                if d["type"] == "summary":
                    summary = d
        except ReplayError as e:
            raise InputError(str(e)) from e
    return summary


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fgnav", description="GNSS/INS navigation: EKF and factor-graph backends.")
    p.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run one backend on a dataset and evaluate it")
    r.add_argument("config", nargs="?", default=None,
                   help="TOML config path or dataset name (default: hguide-hill, the HGuide n380 hill drive)")
    r.add_argument("--backend", choices=BACKEND_NAMES, default=None,
                   help="override the config's backend: " + "; ".join(f"{e.name}: {e.description}" for e in CATALOGUE))
    r.add_argument("--out", default=None, help="output folder (default runs/<dataset>-<backend>-<time>)")
    r.add_argument("--overwrite", action="store_true", help="allow writing into a folder with earlier results")
    r.add_argument("--no-figures", action="store_true", help="skip the figures")
    r.add_argument("--format", choices=("csv", "parquet"), default=None,
                   help="solution file format (default: config evaluation.solution_format, csv)")
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    r.set_defaults(func=_cmd_run)

    c = sub.add_parser("compare", help="run several backends on the same data and write one report")
    c.add_argument("config", nargs="?", default=None, help="TOML config path or dataset name")
    c.add_argument("--backends", default=",".join(BACKEND_NAMES), help="comma-separated backend names")
    c.add_argument("--out", default=None, help="output folder (default runs/<dataset>-compare)")
    c.add_argument("--overwrite", action="store_true")
    c.add_argument("--quiet", action="store_true")
    c.set_defaults(func=_cmd_compare)

    rp = sub.add_parser("replay", help="replay a drive as a live stream through an online backend (JSON lines)")
    rp.add_argument("config", nargs="?", default=None, help="TOML config path or dataset name")
    rp.add_argument("--backend", choices=ONLINE_BACKENDS, default="isam2")
    pace = rp.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=float, default=1.0, help="× real time (default 1: live)")
    pace.add_argument("--as-fast-as-possible", action="store_true",
                      help="no pacing; latencies from a simulated 1× clock with the measured compute times")
    rp.add_argument("--gnss-delay-s", type=float, default=0.1, help="fixed GNSS latency [s] (default 0.1)")
    rp.add_argument("--gnss-jitter-s", type=float, default=0.0, help="mean extra exponential GNSS delay [s]")
    rp.add_argument("--max-delay-s", type=float, default=1.0,
                    help="fixes later than this after their stamp are dropped [s] (default 1)")
    rp.add_argument("--out-of-order", action="store_true", help="fixes may overtake each other (no serial link)")
    rp.add_argument("--seed", type=int, default=0, help="seed of the jitter")
    rp.add_argument("--out", default=None, help="JSON-lines file (default: stdout)")
    rp.add_argument("--quiet", action="store_true")
    rp.set_defaults(func=_cmd_replay)

    ins = sub.add_parser("inspect", help="report on a drive's files and write a starter config (kind = \"files\")")
    ins.add_argument("paths", nargs="+", metavar="PATH[=FORMAT]", help="IMU, GNSS (and truth) files")
    ins.add_argument("--week", type=int, default=None, help="GPS week of KF-GINS seconds of week")
    ins.add_argument("--write-config", default=None, metavar="FILE", help="write a starter config")
    ins.add_argument("--name", default=None, help="dataset name in the config (default: the file's stem)")
    ins.set_defaults(func=_cmd_inspect)

    d = sub.add_parser("datasets", help="list the datasets the configs know")
    d.add_argument("--brief", action="store_true", help="names only; do not load the data")
    d.add_argument("--refresh", action="store_true",
                   help="load every set again instead of the cached lines (see fgnav.catalog)")
    d.set_defaults(func=_cmd_datasets)

    e = sub.add_parser("evaluate", help="evaluate a solution CSV against a reference")
    e.add_argument("solution")
    e.add_argument("reference")
    e.add_argument("--out", default=None, help="folder for metrics.json and table.md")
    e.set_defaults(func=_cmd_evaluate)

    w = sub.add_parser("warm-up", help="compile the numba kernels now (once per install; else the first run does)")
    w.set_defaults(func=_cmd_warm_up)

    sw = sub.add_parser("sweep", help="run a campaign (spec TOML, or --monte-carlo N CONFIG) on a dask cluster")
    sw.add_argument("spec", nargs="?", default=None, help="campaign spec TOML (or the CONFIG with --monte-carlo)")
    sw.add_argument("--example", action="store_true", help="print a small spec that runs as it is, and exit")
    sw.add_argument("--monte-carlo", type=int, default=None, metavar="N",
                    help="N seeds of a simulated set: NEES/NIS consistency with chi-square bounds")
    sw.add_argument("--backends", default="ekf,isam2", help="backends of --monte-carlo (comma-separated)")
    tu = sub.add_parser("tune", help="tune noise parameters with Optuna, trials as dask tasks")
    tu.add_argument("config", help="TOML config path or dataset name")
    tu.add_argument("--params", required=True,
                    help="comma-separated dotted keys, each optionally KEY=LOW:HIGH (default: value/10 .. value*10)")
    tu.add_argument("--trials", type=int, default=40)
    tu.add_argument("--objective", default=None,
                    help="nll (innovation likelihood, no truth; default), nis, or a converged-section error "
                         "column with truth (horiz_rms_m, up_rms_m, heading_rms_deg ...)")
    tu.add_argument("--backend", choices=BACKEND_NAMES, default=None, help="override the config's backend")
    tu.add_argument("--seed", type=int, default=0, help="seed of the sampler")
    for q in (sw, tu):
        q.add_argument("--scheduler", default=None, help="dask scheduler address (default: an embedded LocalCluster)")
        q.add_argument("--workers", type=int, default=None, help="workers of the embedded cluster (default: CPUs)")
        q.add_argument("--out", default=None, help="campaign folder (default runs/<name>-campaign)")
        q.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=_cmd_sweep)
    tu.set_defaults(func=_cmd_tune)
    return p


#: ``np.float64(1.5)`` in a message (a numpy scalar formatted with ``!r``) -> ``1.5``
_NUMPY_REPR = re.compile(r"np\.(?:float|int|uint)\d+\(([^()]*)\)")


def _one_line(e: BaseException | str) -> str:
    return _NUMPY_REPR.sub(r"\1", " ".join(str(e).split()))


def _format_warning(message, category, filename, lineno, line=None) -> str:
    return f"fgnav: warning: {_one_line(message)}\n"


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", ARROW_MEMORY_POOL)
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO if not getattr(args, "quiet", False) else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    previous_format = warnings.formatwarning
    if not args.debug:
        warnings.formatwarning = _format_warning  # one line per warning, no source line
    try:
        return args.func(args)
    except BrokenPipeError:
        # the reader went away (``fgnav datasets | head -1``): not an input error; silence the final flush
        with contextlib.suppress(OSError, ValueError):
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (ConfigError, OSError, NotImplementedError, ValueError) as e:  # fgnav.schema.InputError is a ValueError
        # OSError covers FileNotFoundError, FileExistsError, IsADirectoryError, PermissionError (they name the path)
        if args.debug:
            raise
        print(f"fgnav: error: {_one_line(e)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (RuntimeError, ArithmeticError) as e:  # numpy's LinAlgError is a ValueError (above)
        # a backend's numerical failure (solver, factorisation, overflow) on data that passed the checks
        if args.debug:
            raise
        print(f"fgnav: error: {type(e).__name__}: {_one_line(e)} (--debug shows where)", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("fgnav: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    finally:
        warnings.formatwarning = previous_format


def command() -> int:
    """The ``fgnav`` command (the console script, ``python -m fgnav``): :func:`main` on ``sys.argv``, then the
    objects left are frozen out of the garbage collector (``gc.freeze``) for the interpreter's shutdown, whose
    collections would otherwise traverse every object of pandas, numba, scipy (≈ 0.3 s after a run). Not in
    :func:`main`: a caller's process (tests, notebooks) keeps its collector as it was."""
    code = main()
    gc.freeze()
    return code


if __name__ == "__main__":
    sys.exit(command())
