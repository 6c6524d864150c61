"""CLI `dynaflow benchmark closed-loop`: checkpoints side by side under receding-horizon control over a grid."""

from __future__ import annotations

import json
from pathlib import Path

from dynaflow_drake.benchmark.grid import GRIDS, controller, describe, with_seeds
from dynaflow_drake.commands.eval import parse_checkpoints
from dynaflow_drake.data.generation_spec import resolve_expert
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import GO1


def register(subparsers, bench) -> None:
    grids = "; ".join(describe(g) for g in GRIDS.values())
    p = subparsers.add_parser("benchmark", help="closed-loop benchmarks of trained checkpoints")
    sub = p.add_subparsers(dest="benchmark_command", metavar="WHAT", required=True)
    c = sub.add_parser("closed-loop", help="survival, speed tracking, drift and gait pattern under receding-horizon control",
                       description="Run each checkpoint's receding-horizon controller from standing over a grid of cells "
                                   "and seeds; write results.json, table.md and speed.png into --out. Grids: " + grids + ".")
    c.add_argument("--checkpoint", action="append", default=[], metavar="NAME=PATH",
                   help="a checkpoint folder and its label (repeat to compare; a dynaflow or sa model)")
    c.add_argument("--expert", action="append", default=[], metavar="NAME=POLICY",
                   help="an expert policy (expert_policy.npz or its folder) run as an !Expert controller (repeat; no "
                        "corridor cells: they are open loop)")
    c.add_argument("--disturbance", action="append", default=[], metavar="YAML",
                   help="a disturbance entry added to every trial, e.g. '!JointFriction {frictionloss: [0.3, 0.3, 1.0]}'")
    c.add_argument("--backend", choices=("batched", "drake"), default="batched",
                   help="batched: a cell's seeds as one JAX/MJX batch (default); drake: a Drake diagram per trial")
    c.add_argument("--grid", choices=tuple(GRIDS), default="full", help="which grid (default full; quick runs in a few "
                   "minutes on a 2-core CPU with the 10.3 M model)")
    c.add_argument("--seeds", type=int, default=None, metavar="N",
                   help="trials per cell (default: the grid's, 10 full, 3 quick); each trial's random seed keys its "
                        "planner's noise")
    c.add_argument("--first-seed", type=int, default=None, metavar="S",
                   help="the first trial's seed (default 0): --first-seed 10 runs seeds 10 .. 10+N-1, fresh trials for "
                        "judging a choice made on seeds 0 .. 9")
    c.add_argument("--actions-per-plan", type=int, default=None, metavar="N",
                   help="control ticks executed per plan in the tracking, switch and push cells (default 2: 25 Hz "
                        "replanning, as the shipped scenarios; the corridor keeps its open loop)")
    c.add_argument("--ensemble-plans", type=int, default=None, metavar="M",
                   help="average each tick's action over the last M plans (temporal ensembling; default 2, as the "
                        "shipped scenarios; 1: the newest plan alone)")
    c.add_argument("--flow-steps", type=int, default=None, metavar="K",
                   help="Euler steps of the flow per plan (default 1, as the shipped scenarios; the corridor too)")
    c.add_argument("--oscillation-gain", action="append", default=None, metavar="GAIT.LEGS=K",
                   help="scale each plan's actions about their mean for that gait's front or rear legs (repeat; "
                        "'none': plans as sampled; default bound.front=1.2, as the shipped scenarios; the corridor "
                        "keeps its chain's planner)")
    c.add_argument("--command-feedback", action="store_true",
                   help="condition each plan on the command plus an integral of its tracking error (the scenarios' "
                        "default controller.command_feedback)")
    c.add_argument("--friction-compensation", default=None, metavar="A,H,K",
                   help="the robot's motors add a feed-forward torque against this much dry joint friction (N·m: one "
                        "value, or abduction,hip,knee; robot.friction_compensation), e.g. 0.3,0.3,1.0 beside "
                        "--disturbance '!JointFriction {frictionloss: [0.3, 0.3, 1.0]}'")
    c.add_argument("--out", type=Path, required=True, help="output folder")
    c.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    c.set_defaults(func=_closed_loop)
    d = sub.add_parser("recovery-data", help="states a checkpoint's controller visits in the grid, continued by the expert",
                       description="Run the grid's tracking, switch and push cells in closed loop with --checkpoint, draw "
                                   "--per-trial states from each trial (before any fall), continue each with the expert "
                                   "(its gait-clock phase recovered from the state) and write OUT/recovery.npz (a dataset "
                                   "for `dynaflow train --mix`) and OUT/closed_loop_states.npz (for `dynaflow data info "
                                   "--coverage`).")
    d.add_argument("--checkpoint", type=Path, required=True, help="a dynaflow or sa checkpoint folder")
    d.add_argument("--out", type=Path, required=True, help="output folder")
    d.add_argument("--grid", choices=tuple(GRIDS), default="full")
    d.add_argument("--actions-per-plan", type=int, default=None, metavar="N", help="as for closed-loop (default 2)")
    d.add_argument("--ensemble-plans", type=int, default=None, metavar="M", help="as for closed-loop (default 2)")
    d.add_argument("--per-trial", type=int, default=8, help="start states drawn per trial (default 8)")
    d.add_argument("--seconds", type=float, default=2.0, help="recorded seconds of each continuation (default 2)")
    d.add_argument("--before-fall", type=float, default=None, metavar="S",
                   help="a trial that fell draws its states from the last S seconds before the fall (default: "
                        "uniform over the whole run, like a trial that stayed up)")
    d.add_argument("--expert", default="ppo", help="'ppo' (the shipped policy) or a policy path")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")
    d.set_defaults(func=_recovery_data)
    r = sub.add_parser("command-response", help="how far single plans' speed follows the commanded v_x, from dataset states")
    r.add_argument("--checkpoint", type=Path, required=True)
    r.add_argument("--dataset", type=Path, required=True, help="states to plan from (trot and bound)")
    r.add_argument("--states", type=int, default=48, help="states per gait (default 48)")
    r.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    r.set_defaults(func=_command_response)


def _closed_loop(args) -> int:
    from dynaflow_drake.benchmark.run import load_checkpoints, load_experts, run_benchmark  # pydrake, JAX: only for this command
    from dynaflow_drake.composition.scenario import parse_entry_text  # pydrake: only for this command

    control = controller(args.actions_per_plan, args.ensemble_plans, args.command_feedback, args.flow_steps,
                         parse_gain(args.oscillation_gain))
    grid = with_seeds(GRIDS[args.grid], args.seeds, args.first_seed)
    named, experts = parse_checkpoints(args.checkpoint), parse_checkpoints(args.expert)
    if not named and not experts:
        raise UserInputError("expected at least one --checkpoint NAME=PATH or --expert NAME=POLICY")
    if set(named) & set(experts):
        raise UserInputError(f"--expert: name {sorted(set(named) & set(experts))[0]!r} is also a --checkpoint's; pick distinct names")
    checkpoints = load_checkpoints(named) + load_experts(experts)
    disturbances = tuple(parse_entry_text(text, f"--disturbance {text}") for text in args.disturbance)
    compensation = parse_compensation(args.friction_compensation)
    results = run_benchmark(checkpoints, grid, args.backend, args.out, args.progress, control, disturbances, compensation)
    print((Path(args.out) / "table.md").read_text(), end="")
    print(f"{len(results['trials'])} trials in {results['wall_s']:.1f} s; wrote {args.out}/results.json, table.md, speed.png")
    return 0


def parse_compensation(text: str | None) -> list[float] | None:
    """--friction-compensation '0.3,0.3,1.0' -> [0.3, 0.3, 1.0] (one or three torques in [0, 10] N·m); None -> None."""
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (1, 3) or not all(0.0 <= v <= 10.0 for v in values):
        raise UserInputError(f"--friction-compensation: expected one or three torques in [0, 10] N·m (abduction,hip,knee), "
                             f"got {text!r}")
    return values


def parse_gain(values: list[str] | None) -> dict | None:
    """--oscillation-gain values ['bound.front=1.2', ...] -> {gait: {legs: gain}}; ['none'] -> {}; None -> None."""
    if values is None:
        return None
    if values == ["none"]:
        return {}
    spec: dict = {}
    for text in values:
        name, _, value = text.partition("=")
        gait, _, legs = name.partition(".")
        try:
            gain = float(value)
        except ValueError:
            gain = None
        if not gait or not legs or gain is None:
            raise UserInputError(f"--oscillation-gain: expected GAIT.LEGS=K (e.g. bound.front=1.2) or 'none', got {text!r}")
        spec.setdefault(gait, {})[legs] = gain
    return spec


def _recovery_data(args) -> int:
    from dynaflow_drake.benchmark.recovery import recovery_data  # pydrake, JAX: only for this command
    from dynaflow_drake.expert import get_expert  # JAX: only for this command

    if args.per_trial < 1 or not args.seconds > 0:
        raise UserInputError(f"--per-trial >= 1 and --seconds > 0 expected, got {args.per_trial}, {args.seconds}")
    if args.before_fall is not None and not args.before_fall > 0:
        raise UserInputError(f"--before-fall: expected seconds > 0, got {args.before_fall}")
    control = controller(args.actions_per_plan, args.ensemble_plans)
    expert = get_expert(resolve_expert(args.expert), GO1)
    counts = recovery_data(args.checkpoint, expert, args.out, GRIDS[args.grid], control, args.per_trial, args.seconds,
                           args.seed, args.before_fall, args.progress)
    print(json.dumps(counts))
    print(f"wrote {args.out}/recovery.npz and {args.out}/closed_loop_states.npz")
    return 0


def _command_response(args) -> int:
    from dynaflow_drake.benchmark.command_response import command_response, format_response  # JAX: only for this command

    r = command_response(args.checkpoint, args.dataset, n_states=args.states)
    print(json.dumps(r) if args.json else format_response(r))
    return 0
