"""The scenario of `dynaflow run`, checked as far as it can be before anything is built or started."""

from __future__ import annotations

from pathlib import Path

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.composition.station import initial_state
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import resolve_checkpoint, resolve_path
from dynaflow_drake.flow.checkpoint import read_manifest

CHECKPOINT_KEY = "controller.planner.checkpoint"


def load_runnable(scenario_path: Path, overrides=(), scenario_text=None):
    """The scenario of `dynaflow run`, checked as far as it can be before anything is built or started: schema
    and values, then every file it names (robot model, initial-state dataset, planner checkpoint manifest) and
    the hardware settings. Raises UserInputError naming the file and key."""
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
        raise UserInputError(f"{scenario_path}: {e}") from None
    return scenario


def _check_checkpoint(path: Path) -> None:
    try:
        read_manifest(path)
    except UserInputError as e:
        raise UserInputError(f"{CHECKPOINT_KEY}: {e}") from None
