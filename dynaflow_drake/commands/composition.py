"""CLI: `dynaflow run SCENARIO.yaml`, `dynaflow diagram SCENARIO.yaml`, and `dynaflow stand` (the HoldPose scenario)."""

from __future__ import annotations

from pathlib import Path

from dynaflow_drake.io import write_bytes_atomic
from dynaflow_drake.robot.config import REPO_ROOT

STAND_SCENARIO = REPO_ROOT / "scenarios" / "stand.yaml"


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


def run_scenario(scenario_path: Path, out: Path, overrides=(), scenario_text=None, meshcat_live: bool = False,
                 meshcat_host: str | None = None, meshcat_port: int | None = None, progress: bool = True) -> dict:
    """composition.runnable.run_scenario: load and check, build, simulate, write outputs; returns the summary."""
    from dynaflow_drake.composition.runnable import run_scenario as run  # pydrake: only for this command

    return run(scenario_path, out, overrides, scenario_text, meshcat_live, meshcat_host, meshcat_port, progress)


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
