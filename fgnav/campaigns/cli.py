"""The ``fgnav sweep`` and ``fgnav tune`` commands (argument handling and the printed summary)."""

from __future__ import annotations

import sys
from pathlib import Path

from ..config import ConfigError
from .engine import EngineOptions


def _opts(args) -> EngineOptions:
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers must be >= 1")
    return EngineOptions(scheduler=args.scheduler, workers=args.workers, progress=not args.quiet)


def _print_rows(res) -> int:
    ok = sum(r.get("status") == "ok" for r in res.rows)
    print(f"{len(res.rows)} tasks: {ok} ok, {len(res.failed)} not ok ({res.n_skipped} finished earlier, skipped)")
    for r in res.failed:
        print(f"fgnav: error: task {r['task_id']} {r.get('status')}: {r.get('error')}", file=sys.stderr)
    print(f"table: {res.out_dir / 'campaign.parquet'} (and .csv); report: {res.out_dir / 'report.html'}")
    return 1 if res.failed else 0


def sweep_command(args) -> int:
    from .spec import EXAMPLE_SPEC, load_spec

    if args.example:
        print(EXAMPLE_SPEC, end="")
        return 0
    if args.spec is None:
        raise ConfigError("fgnav sweep needs a campaign spec (SPEC.toml), --monte-carlo N CONFIG, or --example")
    if args.monte_carlo is not None:
        from .montecarlo import MonteCarloSpec, run_monte_carlo

        backends = tuple(b.strip() for b in args.backends.split(",") if b.strip())
        mc = MonteCarloSpec(config=args.spec, n_runs=args.monte_carlo, backends=backends)
        out = Path(args.out) if args.out else Path("runs") / f"{Path(args.spec).stem}-montecarlo"
        res = run_monte_carlo(mc, out, _opts(args))
        print(res.summary_markdown)
        return _print_rows(res.sweep)
    from .sweep import run_sweep

    spec = load_spec(args.spec)
    out = Path(args.out) if args.out else Path("runs") / f"{spec.name}-campaign"
    return _print_rows(run_sweep(spec, out, _opts(args)))


def tune_command(args) -> int:
    from .tune import TuneSpec, parse_params, run_tune

    out = Path(args.out) if args.out else Path("runs") / f"{Path(args.config).stem}-tune"
    out.mkdir(parents=True, exist_ok=True)
    spec = TuneSpec(config=args.config, params=parse_params(args.config, args.params, args.backend, out),
                    n_trials=args.trials, objective=args.objective or "nll", backend=args.backend, seed=args.seed)
    res = run_tune(spec, out, _opts(args))
    print(res.summary)
    return 0 if res.best_value is not None else 1
