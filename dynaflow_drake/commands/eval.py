"""CLI `dynaflow evaluate` and `dynaflow table`: the SAE/TRE benchmark (eval.evaluate) of methods, and the paper's tables."""

from __future__ import annotations

from pathlib import Path

from dynaflow_drake.commands import baselines as baselines_commands
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.eval import tables
from dynaflow_drake.eval.evaluate import DATA_LABEL, WINDOW_SOURCES, evaluate
from dynaflow_drake.eval.methods import GUIDANCE_SCALE, GUIDANCE_STEPS, MethodSpec, methods_from_checkpoints, parse_method
from dynaflow_drake.io import write_bytes_atomic


def register(subparsers, bench) -> None:
    ev = subparsers.add_parser("evaluate", help="SAE/TRE benchmark of methods on held-out windows (results.json, box plot, tracking)")
    ev.add_argument("--checkpoint", action="append", default=[], metavar="NAME=PATH",
                    help="a checkpoint directory and its label, sampled with its own method (repeat); an 'sa' checkpoint "
                         "gives NAME-State and NAME-Rollout")
    ev.add_argument("--method", action="append", default=[], metavar="NAME=KIND:CHECKPOINT[,key=value...]",
                    help="any method of dynaflow_drake.eval.methods.KINDS on a checkpoint (repeat), e.g. "
                         "Guidance=guidance:runs/vanilla,scale=3e-5,steps=30 or Projection=projection:runs/vanilla")
    add_protocol_arguments(ev)
    ev.set_defaults(func=_evaluate)
    _register_table(subparsers)
    baselines_commands.register(subparsers, bench)


def add_protocol_arguments(ev, windows: str = "held-out") -> None:
    """The options `dynaflow evaluate` and `dynaflow table` share."""
    ev.add_argument("--dataset", type=Path, required=True, help="the dataset the checkpoints were trained on")
    ev.add_argument("--id-model", type=Path, help="inverse-dynamics checkpoint (`dynaflow train-id`) for guidance and tracker")
    ev.add_argument("--out", type=Path, required=True, help="folder for results.json, metrics.npz, sae_tre.png, tracking.png")
    ev.add_argument("--n", type=int, default=256, help="held-out windows (plans per method)")
    ev.add_argument("--seed", type=int, default=0, help="seed of the window draw")
    ev.add_argument("--windows", choices=WINDOW_SOURCES, default=windows,
                    help="draw from the checkpoints' held-out trajectories, or from all (a single-clip dataset has no held-out part)")
    ev.add_argument("--noise-seed", type=int, help="seed of the fixed initial Gaussian sample shared by all methods (default: --seed)")
    ev.add_argument("--flow-steps", type=int, default=1, help="Euler steps of the flow ODE")
    ev.add_argument("--sae-iterations", type=int, help="inverse-dynamics iteration budget (default: dynaflow_drake.eval.sae.ITERATIONS)")
    ev.add_argument("--sae-damping", type=float, help="inverse-dynamics initial Levenberg-Marquardt damping (default: dynaflow_drake.eval.sae.DAMPING)")
    ev.add_argument("--sae-tol", type=float, help="inverse-dynamics projected-gradient tolerance (default: dynaflow_drake.eval.sae.TOL)")
    ev.add_argument("--sae-batch", type=int, default=4096,
                    help="inverse-dynamics rows (transition x start) solved together on an accelerator (a CPU solves 32 at a time); the default covers n*H = 256*16 per start")
    ev.add_argument("--tracking", type=int, default=4, metavar="K", help="plans per entry tracked in simulation (0: skip)")
    ev.add_argument("--allow-dataset-mismatch", action="store_true",
                    help="evaluate checkpoints trained on another dataset (recorded; their held-out split is then not held out)")
    ev.add_argument("--log-y", action="store_true", help="log-scale axes in the box plot")


def parse_checkpoints(specs: list[str], flag: str = "--checkpoint") -> dict[str, Path]:
    """{NAME: PATH} from 'NAME=PATH' strings of option `flag`, with one-line errors for malformed or repeated names."""
    out: dict[str, Path] = {}
    for spec in specs:
        name, sep, path = spec.partition("=")
        if not sep or not name.strip() or not path.strip():
            raise UserInputError(f"{flag}: expected NAME=PATH, got {spec!r}")
        name = name.strip()
        if name in out or name == DATA_LABEL:
            raise UserInputError(f"{flag}: name {name!r} is {'reserved' if name == DATA_LABEL else 'given twice'}; pick distinct names")
        out[name] = Path(path.strip())
    return out


def parse_methods(checkpoints: list[str], methods: list[str]) -> dict[str, MethodSpec]:
    """The entries of `--checkpoint` and `--method` options, in order, with one-line errors for clashing labels."""
    out = methods_from_checkpoints(parse_checkpoints(checkpoints))
    for spec in methods:
        label, method = parse_method(spec)
        if label in out or label == DATA_LABEL:
            raise UserInputError(f"--method: name {label!r} is {'reserved' if label == DATA_LABEL else 'given twice'}; pick distinct names")
        out[label] = method
    if not out:
        raise UserInputError("expected at least one --checkpoint NAME=PATH or --method NAME=KIND:CHECKPOINT")
    return out


def run_from_args(args, methods: dict[str, MethodSpec]) -> dict:
    """evaluate() with the shared protocol options of `args`."""
    solver = {k: v for k, v in (("iterations", args.sae_iterations), ("damping", args.sae_damping), ("tol", args.sae_tol)) if v is not None}
    return evaluate(args.dataset, methods, args.out, n=args.n, seed=args.seed, windows_from=args.windows, noise_seed=args.noise_seed,
                    flow_steps=args.flow_steps, solver=solver, sae_batch=args.sae_batch, tracking=args.tracking,
                    allow_dataset_mismatch=args.allow_dataset_mismatch, log_y=args.log_y, id_model=args.id_model)


def _evaluate(args) -> int:
    results = run_from_args(args, parse_methods(args.checkpoint, args.method))
    print(_table(results))
    print(f"results: {Path(args.out) / 'results.json'}")
    return 0


def _table(results: dict) -> str:
    """A plain-text summary: SAE and TRE mean/median, mean speed bias and tracking survival per entry."""
    width = max([18] + [len(label) + 2 for label in results["entries"]])
    rows = [f"{'entry':<{width}}{'SAE mean':>11}{'SAE median':>12}{'TRE mean':>11}{'TRE median':>12}{'v_x bias':>10}{'survived':>10}"]
    nan = {"mean": float("nan"), "median": float("nan")}
    for label, e in results["entries"].items():
        tre, bias = e.get("tre") or nan, e.get("speed_bias") or nan
        trk = e.get("tracking")
        survived = f"{trk['survived']}/{trk['runs']}" if trk else "-"
        rows.append(f"{label:<{width}}{e['sae']['mean']:>11.4g}{e['sae']['median']:>12.4g}{tre['mean']:>11.4g}{tre['median']:>12.4g}"
                    f"{bias['mean']:>10.3f}{survived:>10}")
    return "\n".join(rows)


def _register_table(subparsers) -> None:
    table = subparsers.add_parser("table", help="the paper's comparison tables: sim-rollouts or mocap (one command each)")
    which = table.add_subparsers(dest="table", metavar="TABLE", required=True)
    for name, (title, rows, windows) in tables.TABLES.items():
        p = which.add_parser(name, help=f"{title}: {', '.join(['Data'] + [r[0] for r in rows])}")
        for option in sorted({r[2] for r in rows}):
            p.add_argument(f"--{option}", type=Path, required=True, metavar="CHECKPOINT", help=f"the {option} checkpoint")
        p.add_argument("--guidance-scale", type=float, default=GUIDANCE_SCALE, help="classifier-guidance scale (docs/evaluation.md)")
        p.add_argument("--guidance-steps", type=int, default=GUIDANCE_STEPS, help="guidance steps after each Euler step")
        add_protocol_arguments(p, windows=windows)
        p.set_defaults(func=_table_command)


def _table_command(args) -> int:
    title, rows, _ = tables.TABLES[args.table]
    checkpoints = {option: getattr(args, option) for option in {r[2] for r in rows}}
    guidance = {"scale": args.guidance_scale, "steps": args.guidance_steps}
    results = run_from_args(args, tables.table_methods(args.table, checkpoints, guidance))
    text = tables.markdown(results, title)
    write_bytes_atomic(Path(args.out) / tables.TABLE, text.encode())
    print(text, end="")
    print(f"results: {Path(args.out) / 'results.json'}, {Path(args.out) / tables.TABLE}")
    return 0
