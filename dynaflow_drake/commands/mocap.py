"""CLI: `dynaflow mocap retarget | poses | info | compare | replay` (retargeted motion capture as a state-only dataset).

The `add_*_arguments` / `run_*` pairs are public so another command group (e.g. `dynaflow data`)
can expose the same subcommands.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.data.dataset import load_dataset, save_dataset
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import GO1


def register(subparsers, bench) -> None:
    mocap = subparsers.add_parser("mocap", help="motion capture: retarget dog markers to the Go1, diagnostics, replay")
    actions = mocap.add_subparsers(dest="mocap_command", metavar="ACTION", required=True)
    add_retarget_arguments(actions.add_parser("retarget", help="retarget a marker file (27 markers, 60 Hz, Y-up) to a state-only dataset"))
    add_poses_arguments(actions.add_parser("poses", help="a motion_imitation pose file (root, quaternion, 12 joints) to a state-only dataset"))
    add_info_arguments(actions.add_parser("info", help="SAE under Φ, foot penetration, pitch oscillation and contact sequence of a dataset"))
    add_compare_arguments(actions.add_parser("compare", help="penetration, pitch and contacts of several datasets side by side, one PNG"))
    add_replay_arguments(actions.add_parser("replay", help="self-contained meshcat HTML replay of a dataset trajectory"))
    add_demo_arguments(actions.add_parser("demo", help="the paper's gallop in one command: retarget, train, chain, closed loop, compare"))


def add_retarget_arguments(p) -> None:
    p.add_argument("markers", type=Path, help="marker file, e.g. mocap/dog_run01_joint_pos.txt (the dog clips of motion_imitation, retarget_motion/data)")
    p.add_argument("--out", type=Path, required=True, help="output dataset (.npz)")
    p.add_argument("--start", type=int, help="first marker frame (default 0)")
    p.add_argument("--end", type=int, help="marker frame after the last one (exclusive; default: the file's end)")
    p.add_argument("--scale", type=float, help="body scale dog -> Go1 (default 0.825)")
    p.add_argument("--frame-rate", type=float, default=60.0, help="marker frame rate in Hz (default 60)")
    p.add_argument("--gait", default="gallop", choices=GAITS, help="gait id stored for every step (default gallop)")
    p.add_argument("--no-align", action="store_true", help="keep the clip's own position and heading (default: start at x=y=0 facing +x)")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run_retarget)


def run_retarget(args) -> int:
    from dynaflow_drake.data.retarget import RetargetConfig, retarget_file  # pydrake: only for this command

    rcfg = RetargetConfig()
    if args.scale is not None:
        rcfg = dataclasses.replace(rcfg, scale=args.scale)
    if args.no_align:
        rcfg = dataclasses.replace(rcfg, align_start=False)
    ds, stats = retarget_file(args.markers, GO1, rcfg, args.start, args.end, args.frame_rate, args.gait, progress=not args.no_progress)
    save_dataset(args.out, ds)
    print(f"wrote {args.out}: {ds.n_steps} steps at {GO1.control_dt} s ({(ds.n_steps - 1) * GO1.control_dt:.2f} s), "
          f"command v_x {ds.commands[0, 0, 0]:.2f} m/s, IK foot error mean {1000 * stats['foot_error_mean_m']:.2f} mm "
          f"(max {1000 * stats['foot_error_max_m']:.2f} mm, {stats['solver']})")
    return 0


def add_poses_arguments(p) -> None:
    p.add_argument("poses", type=Path, help="JSON pose file with FrameDuration and Frames (19 values each)")
    p.add_argument("--out", type=Path, required=True, help="output dataset (.npz)")
    p.add_argument("--gait", default="gallop", choices=GAITS, help="gait id stored for every step (default gallop)")
    p.add_argument("--ignore-extra", action="store_true", help="import a file holding keys of other names without them")
    p.set_defaults(func=run_poses)


def run_poses(args) -> int:
    from dynaflow_drake.data.mocap import pose_dataset  # not at CLI startup: only for this command

    ds = pose_dataset(args.poses, GO1, args.gait, args.ignore_extra)
    save_dataset(args.out, ds)
    print(f"wrote {args.out}: {ds.n_steps} steps at {GO1.control_dt} s, command v_x {ds.commands[0, 0, 0]:.2f} m/s")
    return 0


def add_info_arguments(p) -> None:
    p.add_argument("path", type=Path, help="dataset (.npz or chunk directory)")
    p.add_argument("--trajectory", type=int, default=0, help="trajectory index (default 0)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=Path, help="write a PNG of clearance/penetration, pitch, contacts and SAE over time")
    p.add_argument("--no-sae", action="store_true", help="skip the SAE (its inverse dynamics compile for minutes on CPU)")
    p.add_argument("--sae-iterations", type=int, help="inverse-dynamics iterations (default: dynaflow_drake.eval.sae.ITERATIONS)")
    p.add_argument("--sae-restarts", type=int, help="random restarts per transition (default: dynaflow_drake.eval.sae.RESTARTS)")
    p.add_argument("--no-check-model", action="store_true", help="load data made for another model or conventions")
    p.set_defaults(func=run_info)


def run_info(args) -> int:
    from dynaflow_drake.data.mocap_diagnostics import plot_diagnostics  # matplotlib: only for this command
    from dynaflow_drake.eval.mocap import mocap_diagnostics  # JAX: only for this command

    ds = load_dataset(args.path, GO1, check_model=not args.no_check_model)
    solver = {k: v for k, v in (("iterations", args.sae_iterations), ("restarts", args.sae_restarts)) if v is not None}
    summary, ser = mocap_diagnostics(ds, GO1, args.trajectory, with_sae=not args.no_sae, solver=solver, progress=not args.json)
    if args.plot:
        plot_diagnostics(ser, args.plot, f"{args.path.name} [{args.trajectory}]: {ds.meta.get('source', '')}")
    print(json.dumps(summary) if args.json else format_summary(summary, str(args.path)))
    return 0


def format_summary(s: dict, path: str) -> str:
    """Human-readable lines of a mocap_diagnostics summary."""
    pen, pitch, con = s["penetration"], s["pitch"], s["contacts"]
    lines = [f"{path}: {s['n_steps']} steps, {s['duration_s']:.2f} s",
             f"  foot penetration: max {100 * pen['max_m']:.2f} cm ({pen['leg']}, frame {pen['frame']}), "
             f"mean {100 * pen['mean_m']:.2f} cm, {100 * pen['frames_penetrating_fraction']:.0f} % of frames",
             f"  pitch: {pitch['min_deg']:.1f} to {pitch['max_deg']:.1f} deg (peak to peak {pitch['peak_to_peak_deg']:.1f} deg)",
             f"  contacts (clearance < {100 * con['clearance_threshold_m']:.0f} cm): duty "
             + ", ".join(f"{k} {v:.2f}" for k, v in con["duty_factor"].items())
             + f"; flight {100 * con['flight_fraction']:.0f} %; touchdowns {con['touchdown_sequence']}"]
    if "gait" in s:
        g = s["gait"]
        lines.append(f"  up {s['up_s']:.2f} s; {g['strides_in_order']:.2f} strides in the order {g['reference_order']}; "
                     f"{g['flight_phases']} flight phases")
    if s["sae"] is not None:
        sae = s["sae"]
        lines.append(f"  SAE under Φ: mean {sae['mean']:.3f}, median {sae['median']:.3f}, max {sae['max']:.3f} "
                     f"over {sae['n_transitions']} transitions; mean per group: "
                     + ", ".join(f"{g} {v:.3f}" for g, v in sae.get("group_mean", {}).items()))
    return "\n".join(lines)


def add_compare_arguments(p) -> None:
    p.add_argument("paths", type=Path, nargs="+", help="datasets (.npz or chunk directory; trajectory 0 of each), e.g. the clip, then rollouts from its x0")
    p.add_argument("--labels", nargs="+", help="one label per dataset (default: the file names)")
    p.add_argument("--end", type=int, help="only frames [0, END) of each (e.g. those before a fall)")
    p.add_argument("--plot", type=Path, help="write a PNG of lowest foot clearance, pitch and contacts of all of them")
    p.add_argument("--json", action="store_true", help="print one JSON object {label: summary}")
    p.add_argument("--no-check-model", action="store_true", help="load data made for another model or conventions")
    p.set_defaults(func=run_compare)


def run_compare(args) -> int:
    from dynaflow_drake.data.mocap_compare import compare, plot_comparison  # matplotlib: only for this command

    labels = args.labels or [p.stem for p in args.paths]
    if len(labels) != len(args.paths) or len(set(labels)) != len(labels):
        raise UserInputError(f"--labels: expected {len(args.paths)} distinct labels (one per dataset), got {labels}")
    if args.end is not None and args.end < 2:
        raise UserInputError(f"--end: expected at least 2 frames, got {args.end}")
    states = {label: load_dataset(p, GO1, check_model=not args.no_check_model).states[0, :args.end] for label, p in zip(labels, args.paths)}
    summaries, ser = compare(GO1, states)
    if args.plot:
        plot_comparison(ser, args.plot)
    print(json.dumps(summaries) if args.json else "\n".join(format_summary(s, label) for label, s in summaries.items()))
    return 0


def add_replay_arguments(p) -> None:
    p.add_argument("path", type=Path, help="dataset (.npz or chunk directory)")
    p.add_argument("--out", type=Path, required=True, help="output HTML")
    p.add_argument("--trajectory", type=int, default=0, help="trajectory index (default 0)")
    p.add_argument("--no-check-model", action="store_true", help="load data made for another model or conventions")
    p.set_defaults(func=run_replay)


def run_replay(args) -> int:
    from dynaflow_drake.data.mocap_diagnostics import write_replay  # matplotlib: only for this command

    ds = load_dataset(args.path, GO1, check_model=not args.no_check_model)
    if not 0 <= args.trajectory < ds.n_trajectories:
        raise UserInputError(f"--trajectory: expected an index in [0, {ds.n_trajectories}), got {args.trajectory}")
    write_replay(GO1, ds.states[args.trajectory], args.out, ds.meta["control_dt"])
    print(f"wrote {args.out} ({ds.n_steps} frames)")
    return 0


def add_demo_arguments(p) -> None:
    p.add_argument("markers", type=Path, help="the dog marker file, e.g. mocap/dog_run01_joint_pos.txt (motion_imitation, retarget_motion/data)")
    p.add_argument("--out", type=Path, required=True, help="output folder (rerun the same command to continue a stopped run)")
    p.add_argument("--config", default="gallop", help="training preset or YAML file (default gallop)")
    p.add_argument("--steps", type=int, help="overrides the config's training steps")
    p.add_argument("--end", type=int, default=154, help="marker frame after the clip's last (default 154: 128 states, 2.54 s)")
    p.add_argument("--seconds", type=float, default=10.0, help="closed-loop duration (default 10 s)")
    p.add_argument("--max-minutes", type=float, help="stop training (with a checkpoint) after this much wall time")
    p.add_argument("--cpu-devices", type=int, metavar="N", help="train on N CPU devices (as dynaflow train)")
    p.add_argument("--checkpoint", type=Path, help="skip training: chain and closed loop with this DynaFlow checkpoint")
    p.add_argument("--no-progress", action="store_true")
    p.set_defaults(func=run_demo)


def run_demo(args) -> int:
    from dynaflow_drake.jax_setup import use_cpu_devices  # JAX: only for this command

    if args.cpu_devices is not None:
        use_cpu_devices(args.cpu_devices)  # before any JAX computation starts the backend
    from dynaflow_drake.benchmark.mocap_demo import check_demo, demo, format_demo  # pydrake, JAX: only for this command

    check_demo(args.markers, args.out, args.config, args.steps, args.end, args.seconds, args.checkpoint)
    result = demo(args.markers, args.out, args.config, args.steps, args.end, args.seconds, args.max_minutes, args.checkpoint,
                  progress=not args.no_progress)
    if not result:
        print(f"training stopped at --max-minutes; rerun the same command to continue ({args.out / 'dynaflow'})")
        return 0
    print(format_demo(result, args.out))
    return 0
