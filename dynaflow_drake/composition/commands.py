"""CLI: `dynaflow run SCENARIO.yaml`, `dynaflow diagram SCENARIO.yaml`, and `dynaflow stand` (the HoldPose scenario)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import check_output_folder, write_bytes_atomic
from dynaflow_drake.robot.config import REPO_ROOT

STAND_SCENARIO = REPO_ROOT / "scenarios" / "stand.yaml"
CHECKPOINT_KEY = "controller.planner.checkpoint"


def register(subparsers, bench) -> None:
    run = subparsers.add_parser("run", help="simulate a scenario; write summary.json, replay.html, plots.png, log.npz")
    run.add_argument("scenario", type=Path, help="scenario YAML file (see scenarios/)")
    run.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<scenario name>)")
    _add_override_args(run)
    run.add_argument("--meshcat", action="store_true", help="keep a live meshcat viewer open after the run until Ctrl-C")
    run.add_argument("--meshcat-host", default=None, help="live viewer address (default: the scenario's, localhost)")
    run.add_argument("--meshcat-port", type=int, default=None, help="live viewer port (default: first free from 7000)")
    run.add_argument("--no-progress", action="store_true", help="no progress bars")
    run.set_defaults(func=_run)

    diagram = subparsers.add_parser("diagram", help="write the Graphviz picture (.dot and .svg) of a scenario's Drake diagram")
    diagram.add_argument("scenarios", type=Path, nargs="+", help="scenario YAML file(s)")
    diagram.add_argument("--out", type=Path, default=Path("diagrams"), help="output folder (default: diagrams/)")
    _add_override_args(diagram)
    diagram.set_defaults(func=_diagram)

    stand = subparsers.add_parser("stand", help="run scenarios/stand.yaml (the Go1 holding its nominal pose)")
    stand.add_argument("--seconds", type=float, default=None, help="simulated seconds (default: the scenario's)")
    stand.add_argument("--out", type=Path, default=Path("runs/stand"))
    stand.add_argument("--no-progress", action="store_true", help="no progress bars")
    stand.set_defaults(func=_stand)


def _add_override_args(parser) -> None:
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE",
                        help="override one scenario field (YAML value), e.g. --set controller.latency_ticks=1; repeatable")
    parser.add_argument("--scenario-text", default=None, help="a YAML mapping merged over the file, e.g. '{duration: 2}'")


def load_runnable(scenario_path: Path, overrides=(), scenario_text=None):
    """The scenario of `dynaflow run`, checked as far as it can be before anything is built or started: schema
    and values, then every file it names (robot model, initial-state dataset, the planner checkpoint whole: kind,
    method, weights against their hashes) and the hardware settings. Raises UserInputError naming the file and key."""
    from dynaflow_drake.composition import scenario as sc  # pydrake: only for this command
    from dynaflow_drake.composition.station import initial_state  # pydrake: only for this command

    scenario = sc.load_scenario(scenario_path, scenario_text=scenario_text, overrides=overrides)
    robot = scenario.robot
    try:
        cfg = sc.robot_config(scenario)
        if getattr(robot, "initial_state", None) is not None:
            initial_state(robot, cfg)  # the dataset entry exists and fits the model
        if hasattr(robot, "validate"):  # the robot's own settings (hardware network and limits, Drake plant)
            robot.validate()
        if not isinstance(scenario.controller, sc.HoldPose):
            checkpoint = sc.resolve_path(scenario.controller.planner.checkpoint, CHECKPOINT_KEY, "DynaFlow checkpoint")
            _check_checkpoint(checkpoint)
    except UserInputError as e:
        made_by = f" (its inputs are made by: {scenario.inputs_made_by})" if scenario.inputs_made_by else ""
        raise UserInputError(f"{scenario_path}: {e}{made_by}") from None
    return scenario


def _check_checkpoint(path: Path) -> None:
    from dynaflow_drake.flow.planner import check_planner_checkpoint  # JAX/flax: only for this command

    try:
        check_planner_checkpoint(path)
    except UserInputError as e:
        raise UserInputError(f"{CHECKPOINT_KEY}: {e}") from None


def run_scenario(scenario_path: Path, out: Path, overrides=(), scenario_text=None, meshcat_live: bool = False,
                 meshcat_host: str | None = None, meshcat_port: int | None = None, progress: bool = True) -> dict:
    """Load and check, build, simulate, write outputs; returns the summary. Nothing is written unless the run
    completes, and no viewer starts unless the checks pass."""
    from dynaflow_drake.composition.scenario import dump_scenario  # pydrake: only for this command
    from dynaflow_drake.composition.station import build_diagram  # pydrake: only for this command
    from dynaflow_drake.composition import runner  # pydrake: only for this command
    from dynaflow_drake.systems.visualization import make_meshcat  # pydrake: only for this command

    scenario = load_runnable(scenario_path, overrides, scenario_text)
    check_output_folder(out)
    meshcat = None
    if meshcat_live:
        meshcat = make_meshcat(meshcat_host or scenario.visualization.host, meshcat_port or scenario.visualization.port)
    elif scenario.visualization.replay_html:
        meshcat = make_meshcat("localhost", None)
    built = build_diagram(scenario, meshcat=meshcat, progress=progress)
    result = runner.simulate(built, progress=progress, live=meshcat_live)
    summary = runner.summarize(built, result)
    files = runner.write_outputs(out, built, result, summary, dump_scenario(scenario))
    print(json.dumps({k: summary[k] for k in ("survived", "duration", "distance", "lateral_deviation", "mean_forward_speed",
                                              "commanded_forward_speed", "realtime_factor", "planner_latency_ms_p50",
                                              "planner_latency_ms_p95")}))
    for name, path in files.items():
        print(f"{name:>9}: {path}")
    if meshcat_live:
        print(f"meshcat: {meshcat.web_url()} (the recording replays there; Ctrl-C to quit)", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return summary


def _run(args) -> int:
    out = args.out or Path("runs") / args.scenario.stem
    run_scenario(args.scenario, out, args.overrides, args.scenario_text, args.meshcat, args.meshcat_host,
                 args.meshcat_port, progress=not args.no_progress)
    return 0


def _stand(args) -> int:
    overrides = [] if args.seconds is None else [f"duration={args.seconds}"]
    run_scenario(STAND_SCENARIO, args.out, overrides, progress=not args.no_progress)
    return 0


def _diagram(args) -> int:
    from dynaflow_drake.composition.scenario import load_scenario  # pydrake: only for this command
    from dynaflow_drake.composition.station import build_diagram  # pydrake: only for this command
    from dynaflow_drake.systems.diagrams import diagram_dot, render_svg  # pydrake: only for this command

    pictures = {}
    for path in args.scenarios:
        scenario = load_scenario(path, scenario_text=args.scenario_text, overrides=args.overrides)
        dot = diagram_dot(build_diagram(scenario, structure_only=True).diagram)
        pictures[path.stem] = (dot, render_svg(dot))
    for stem, (dot, svg) in pictures.items():
        write_bytes_atomic(args.out / f"{stem}.dot", dot.encode())
        write_bytes_atomic(args.out / f"{stem}.svg", svg)
        print(f"wrote {args.out / stem}.dot and .svg")
    return 0
