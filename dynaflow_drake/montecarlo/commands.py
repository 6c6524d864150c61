"""CLI `dynaflow montecarlo SCENARIO.yaml`: push-recovery Monte Carlo (results.jsonl, summary.json, survival.png)."""

from __future__ import annotations

from pathlib import Path

from dynaflow_drake.errors import UserInputError


def register(subparsers, bench) -> None:
    p = subparsers.add_parser("montecarlo", help="push-recovery Monte Carlo over methods x grid cells (resumable)")
    p.add_argument("scenario", type=Path, help="scenario YAML (trot with failure: push)")
    p.add_argument("--spec", type=Path, default=None,
                   help="Monte Carlo spec YAML (default: <scenario dir>/montecarlo/<scenario file name>)")
    p.add_argument("--trials", type=int, default=None, help="trials per configuration (default: the spec's)")
    p.add_argument("--workers", type=int, default=1, help="worker processes of the drake backend (default 1)")
    p.add_argument("--backend", choices=("drake", "batched"), default="drake",
                   help="drake: a Drake diagram per trial (default); batched: a cell's trials as one JAX/MJX batch")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/montecarlo/<scenario stem>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario override, as in `dynaflow run` (repeatable)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    from dynaflow_drake.montecarlo.run import run_montecarlo

    if args.trials is not None and args.trials < 1:
        raise UserInputError(f"--trials: expected an integer >= 1, got {args.trials}")
    if args.workers < 1:
        raise UserInputError(f"--workers: expected an integer >= 1, got {args.workers}")
    out = args.out if args.out is not None else Path("runs") / "montecarlo" / args.scenario.stem
    summary, text = run_montecarlo(args.scenario, out, spec_path=args.spec, trials=args.trials, workers=args.workers,
                                   overrides=args.overrides, progress=args.progress, backend=args.backend)
    print(text)
    print(f"wrote {out / 'summary.json'} and {out / 'survival.png'}")
    return 0
