"""CLI `dynaflow montecarlo SCENARIO.yaml`: robustness Monte Carlo (results.jsonl, summary.json, survival.png, curves.png)."""

from __future__ import annotations

from pathlib import Path

from dynaflow_drake.errors import UserInputError


def register(subparsers, bench) -> None:
    p = subparsers.add_parser("montecarlo", help="robustness Monte Carlo over methods x grid cells x disturbance sweeps (resumable)")
    p.add_argument("scenario", type=Path, help="scenario YAML (trot with failure: push)")
    p.add_argument("--spec", type=Path, default=None,
                   help="Monte Carlo spec YAML (default: <scenario dir>/montecarlo/<scenario file name>)")
    p.add_argument("--method", dest="methods", action="append", default=[], metavar="NAME=PATH",
                   help="a method (dynaflow or sa) and its checkpoint, replacing the spec's `methods` (repeatable)")
    p.add_argument("--trials", type=int, default=None, help="trials per configuration and sweep point (default: the spec's)")
    p.add_argument("--workers", type=int, default=None,
                   help="worker processes (drake backend, default 1) or Ray CPUs/tasks in flight (ray: local default 1, "
                        "cluster default all its CPUs)")
    p.add_argument("--backend", choices=("drake", "batched", "ray"), default="drake",
                   help="drake: a Drake diagram per trial in spawned workers (default); batched: chunks of trials as "
                        "JAX/MJX batches; ray: chunks as Ray tasks (`ray` extra)")
    p.add_argument("--engine", choices=("drake", "batched"), default="drake", help="what runs a Ray task's chunk (default drake)")
    p.add_argument("--chunk", type=int, default=None,
                   help="(sweep point, trial) items per batch or Ray task (batched default: all of a configuration's; "
                        "ray with the drake engine: 4); batched records are bit-identical for the same --chunk")
    p.add_argument("--address", default=None, metavar="auto|HOST:PORT",
                   help="Ray cluster to join (default: start a local Ray instance)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/montecarlo/<scenario stem>)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="scenario override, as in `dynaflow run` (repeatable)")
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bar")
    p.set_defaults(func=_cmd)


def _cmd(args) -> int:
    from dynaflow_drake.commands.eval import parse_checkpoints  # commands.eval imports the evaluation (JAX): not at CLI startup
    from dynaflow_drake.montecarlo.run import run_montecarlo  # pydrake: only for this command

    for name in ("trials", "workers", "chunk"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise UserInputError(f"--{name}: expected an integer >= 1, got {value}")
    if args.backend != "ray" and (args.address is not None or args.engine != "drake"):
        raise UserInputError("--address and --engine: only with --backend ray")
    out = args.out if args.out is not None else Path("runs") / "montecarlo" / args.scenario.stem
    methods = parse_checkpoints(args.methods, "--method")
    summary, text = run_montecarlo(args.scenario, out, spec_path=args.spec, trials=args.trials, workers=args.workers,
                                   overrides=args.overrides, methods=methods, progress=args.progress, backend=args.backend,
                                   engine=args.engine, chunk=args.chunk, address=args.address)
    print(text)
    figures = "survival.png" + (" and curves.png" if "curves" in summary else "")
    print(f"wrote {out / 'summary.json'}, {figures}")
    return 0
