"""`dynaflow run`'s work: the scenario checked as far as it can be before anything is built or started, then
built, simulated and written (also for jobs that run a scenario, e.g. benchmark.mocap_demo)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from dynaflow_drake.composition import runner
from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.composition import station
from dynaflow_drake.composition.station import initial_state
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import check_output_folder, resolve_checkpoint, resolve_path
from dynaflow_drake.systems.visualization import make_meshcat

CHECKPOINT_KEY = "controller.planner.checkpoint"


def load_runnable(scenario_path: Path, overrides=(), scenario_text=None):
    """The scenario of `dynaflow run`, checked as far as it can be before anything is built or started: schema
    and values, then every file it names (robot model, initial-state dataset, the planner checkpoint whole: kind,
    method, weights against their hashes) and the hardware settings. Raises UserInputError naming the file and key."""
    scenario = sc.load_scenario(scenario_path, scenario_text=scenario_text, overrides=overrides)
    robot = scenario.robot
    try:
        cfg = sc.robot_config(scenario)
        if getattr(robot, "initial_state", None) is not None:
            initial_state(robot, cfg)  # the dataset entry exists and fits the model
        if hasattr(robot, "validate"):  # the robot's own settings (hardware network and limits, Drake plant)
            robot.validate()
        if isinstance(scenario.controller, sc.Expert):
            resolve_path(scenario.controller.policy, "controller.policy", "expert policy")
        elif not isinstance(scenario.controller, sc.HoldPose):
            checkpoint = resolve_checkpoint(scenario.controller.planner.checkpoint, CHECKPOINT_KEY)
            _check_checkpoint(checkpoint)
    except UserInputError as e:
        made_by = f" (its inputs are made by: {scenario.inputs_made_by})" if scenario.inputs_made_by else ""
        raise UserInputError(f"{scenario_path}: {e}{made_by}") from None
    return scenario


def _check_checkpoint(path: Path) -> None:
    from dynaflow_drake.flow.planner import check_planner_checkpoint  # JAX/flax: only when a planner is named

    try:
        check_planner_checkpoint(path)
    except UserInputError as e:
        raise UserInputError(f"{CHECKPOINT_KEY}: {e}") from None


def run_scenario(scenario_path: Path, out: Path, overrides=(), scenario_text=None, meshcat_live: bool = False,
                 meshcat_host: str | None = None, meshcat_port: int | None = None, progress: bool = True) -> dict:
    """Load and check, build, simulate, write outputs; returns the summary. Nothing is written unless the run
    completes, and no viewer starts unless the checks pass."""
    scenario = load_runnable(scenario_path, overrides, scenario_text)
    check_output_folder(out)
    meshcat = None
    if meshcat_live:
        meshcat = make_meshcat(meshcat_host or scenario.visualization.host, meshcat_port or scenario.visualization.port)
    elif scenario.visualization.replay_html:
        meshcat = make_meshcat("localhost", None)
    built = station.build_diagram(scenario, meshcat=meshcat, progress=progress)  # looked up here: tests stand in for it
    result = runner.simulate(built, progress=progress, live=meshcat_live)
    summary = runner.summarize(built, result)
    files = runner.write_outputs(out, built, result, summary, sc.dump_scenario(scenario))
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
