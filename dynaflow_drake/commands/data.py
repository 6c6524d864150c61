"""CLI: `dynaflow data generate | info | convert`."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from dynaflow_drake.config_schema import quote
from dynaflow_drake.data.coverage import coverage_report, format_coverage, read_states
from dynaflow_drake.data.dataset import load_dataset
from dynaflow_drake.data.generation_spec import PRESETS, GenerationSpec, make_spec, resolve_expert
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.expert import get_expert
from dynaflow_drake.robot.config import COMMAND_ENVELOPE, GO1


def register(subparsers, bench) -> None:
    d = GenerationSpec(trajectories=1)
    data = subparsers.add_parser("data", help="datasets: generate, inspect, convert").add_subparsers(dest="data_command", metavar="ACTION", required=True)

    gen = data.add_parser("generate", help="generate trot/bound trajectories with an expert in MJX (resumable)")
    gen.add_argument("--trajectories", type=int, required=True)
    gen.add_argument("--out", type=Path, required=True, help="a directory (chunks + manifest) or a .npz file")
    gen.add_argument("--preset", choices=sorted(PRESETS), help="named settings (docs/data.md); the flags below override them. "
                     + "; ".join(f"{k}: {v}" for k, v in PRESETS.items()))
    # Every setting defaults to None here: the preset's value, else GenerationSpec's default, applies.
    gen.add_argument("--seconds", type=float, help=f"recorded seconds per trajectory (default {d.seconds})")
    gen.add_argument("--expert", help="'ppo' (the shipped trained policy, the default), 'scripted' (CPG, no training) or a policy path")
    gen.add_argument("--seed", type=int)
    gen.add_argument("--batch", type=int, help=f"trajectories simulated together and per chunk (default {d.batch}; e.g. 2048 on a GPU)")
    gen.add_argument("--warmup-seconds", type=float, help=f"walking before recording starts (default {d.warmup_seconds})")
    gen.add_argument("--change-prob", type=float, help=f"probability of a second command mid-way (default {d.change_prob}; "
                     "0 with --command-period)")
    gen.add_argument("--command-period", type=float, nargs=2, metavar=("A", "B"),
                     help="draw a new command every U(A, B) seconds instead of the single mid-way change")
    gen.add_argument("--gait-switch-prob", type=float,
                     help=f"with --command-period: probability that the gait switches at a resample (default {d.gait_switch_prob})")
    gen.add_argument("--gait-switch-vx", type=float, nargs=2, metavar=("LO", "HI"),
                     help=f"m/s: gaits switch only between commands with v_x in [LO, HI] (default {d.gait_switch_vx[0]} {d.gait_switch_vx[1]})")
    gen.add_argument("--standing-start-prob", type=float,
                     help=f"fraction of trajectories recorded from the standing keyframe, without warm-up (default {d.standing_start_prob})")
    gen.add_argument("--init-noise", type=float, help=f"rad, uniform joint offsets added to the start pose (default {d.init_noise})")
    gen.add_argument("--gaits", nargs="+", help=f"default {' '.join(d.gaits)}")
    gen.add_argument("--vx", type=float, nargs=2, metavar=("LO", "HI"), help=f"default {d.command_low[0]} {d.command_high[0]}")
    gen.add_argument("--vy", type=float, nargs=2, metavar=("LO", "HI"), help=f"default {d.command_low[1]} {d.command_high[1]}")
    gen.add_argument("--wz", type=float, nargs=2, metavar=("LO", "HI"), help=f"default {d.command_low[2]} {d.command_high[2]}")
    gen.add_argument("--no-progress", action="store_true")
    gen.set_defaults(func=_generate)

    info = data.add_parser("info", help="counts, fall rate, tracking error, command ranges and replay error of a dataset")
    info.add_argument("path", type=Path)
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.add_argument("--replay", type=int, default=16, help="trajectories to replay through Φ (0: none, -1: all)")
    info.add_argument("--horizon", type=int, default=GO1.horizon, help=f"open-loop replay window (default {GO1.horizon})")
    info.add_argument("--coverage", type=Path, metavar="STATES.npz",
                      help="also report how near the data's states come to these (an npz with `states` (M, 37), e.g. the "
                           "closed_loop_states.npz of `dynaflow benchmark recovery-data`)")
    info.add_argument("--no-check-model", action="store_true", help="load data made for another model or conventions")
    info.set_defaults(func=_info)

    conv = data.add_parser("convert", help="convert a plain .npz of states (+ actions) into a dataset, checking its conventions")
    conv.add_argument("src", type=Path)
    conv.add_argument("--out", type=Path, required=True, help="output .npz")
    conv.add_argument("--gait", help="gait of every trajectory when the file has no 'gait' array (trot, bound, gallop or an id)")
    conv.add_argument("--command", nargs="+", metavar="VX VY WZ | mean",
                      help="when the file has no 'commands': every step's command, or 'mean' for each trajectory's mean "
                           "heading-frame velocity and yaw rate")
    conv.add_argument("--states-key", default="states")
    conv.add_argument("--actions-key", default="actions")
    conv.add_argument("--source", help="text for meta.source")
    conv.add_argument("--controller", help="the source controller's kp, kd, action_scale, nominal_pose, control_dt: a YAML "
                      "file, or 'project' if it used this project's (default: recorded as unknown)")
    conv.add_argument("--quaternion-order", choices=("wxyz", "xyzw"), default="wxyz", help="of the source's base quaternion")
    conv.add_argument("--linear-velocity-frame", choices=("world", "body"), default="world",
                      help="frame of the source's base linear velocity")
    conv.add_argument("--ignore-extra", action="store_true", help="convert a file holding arrays of other names without them")
    conv.set_defaults(func=_convert)


def _generate(args) -> int:
    from dynaflow_drake.data.generate import generate  # JAX: only for this command

    d = GenerationSpec(trajectories=1)
    box = [b or (lo, hi) for b, lo, hi in zip((args.vx, args.vy, args.wz), d.command_low, d.command_high)]  # unset: the default
    low, high = tuple(b[0] for b in box), tuple(b[1] for b in box)
    tup = lambda v: None if v is None else tuple(v)
    spec = make_spec(args.preset, trajectories=args.trajectories, seconds=args.seconds, seed=args.seed, expert=args.expert,
                     batch=args.batch, warmup_seconds=args.warmup_seconds, change_prob=args.change_prob,
                     command_period=tup(args.command_period), gait_switch_prob=args.gait_switch_prob,
                     gait_switch_vx=tup(args.gait_switch_vx),
                     standing_start_prob=args.standing_start_prob, init_noise=args.init_noise,
                     command_low=low, command_high=high, gaits=tup(args.gaits))
    t = time.perf_counter()
    expert = get_expert(resolve_expert(spec.expert), GO1)
    out = generate(args.out, spec, GO1, expert, progress=not args.no_progress)
    print(f"wrote {out} ({args.trajectories} trajectories, {time.perf_counter() - t:.1f} s this run)")
    return 0


def _info(args) -> int:
    from dynaflow_drake.data.info import dataset_info, format_info  # JAX: only for this command

    ds = load_dataset(args.path, GO1, check_model=not args.no_check_model)
    queries = None if args.coverage is None else read_states(args.coverage)
    info = dataset_info(ds, GO1, replay=args.replay, horizon=args.horizon, progress=not args.json)
    if queries is not None:
        info["closed_loop_coverage"] = {"source": str(args.coverage), **coverage_report(ds.states, queries)}
    text = format_info(info, str(args.path))
    if queries is not None:
        text += "\n" + format_coverage(info["closed_loop_coverage"], str(args.coverage))
    print(json.dumps(info) if args.json else text)
    return 0


def _command_arg(values: list[str] | None):
    """--command: None, 'mean', or three numbers within robot.config.COMMAND_ENVELOPE."""
    from dynaflow_drake.data.convert import MEAN_VELOCITY  # yaml: only for this command

    if values is None or values == [MEAN_VELOCITY]:
        return values and MEAN_VELOCITY
    try:
        numbers = [float(v) for v in values]
    except ValueError:
        numbers = []
    if len(numbers) != 3 or not all(lo <= v <= hi for v, (lo, hi) in zip(numbers, COMMAND_ENVELOPE)):
        envelope = ", ".join(f"{name} in [{lo:g}, {hi:g}]" for name, (lo, hi) in zip(("VX", "VY", "WZ"), COMMAND_ENVELOPE))
        raise UserInputError(f"--command: expected {MEAN_VELOCITY!r} or VX VY WZ with {envelope} (the Go1's command "
                             f"envelope), got {quote(' '.join(values))}")
    return tuple(numbers)


def _convert(args) -> int:
    from dynaflow_drake.data.convert import convert_npz, source_controller  # yaml: only for this command

    ds = convert_npz(args.src, args.out, GO1, gait=args.gait, command=_command_arg(args.command), states_key=args.states_key,
                     actions_key=args.actions_key, source=args.source, controller=source_controller(args.controller, GO1),
                     quaternion_order=args.quaternion_order, linear_velocity_frame=args.linear_velocity_frame,
                     ignore_extra=args.ignore_extra)
    for warning in ds.meta["convention_warnings"] + [ds.meta["actions_warning"]] * bool(ds.meta["actions_warning"]):
        print(f"dynaflow: warning: {warning}", file=sys.stderr)
    print(f"wrote {args.out} ({ds.n_trajectories} trajectories x {ds.n_steps} steps, actions: {'yes' if ds.actions is not None else 'no'})")
    return 0
