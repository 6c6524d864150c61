"""Stations and whole diagrams built from a scenario.

`make_station(robot, cfg)` returns the robot side with the port names of docs/CONTRACTS.md (inputs
`action`, outputs `state_estimated`, `low_state`; the sim station also has input `applied_wrench` and
output `true_state`). `build_diagram(scenario, planner=None, meshcat=None)` adds the controller side
(command schedule, planner / open-loop source / hold, pushes, logger, meshcat) and wires it by port
name, so the same controller runs on any station. No global state: the Monte Carlo runner calls it
once per trial with a per-trial random_seed.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dynaflow_drake import scenario as sc
from dynaflow_drake.data.conditioning import gait_id
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.model import keyframe_state, model_hash
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.systems.command_source import COMMAND_SIZE, CommandSchedule, Segment, command_at
from dynaflow_drake.systems.disturbances import WRENCH_SIZE, PushDisturbance, PushSpec, sample_push
from dynaflow_drake.systems.logger import TickLogger
from dynaflow_drake.systems.mujoco_plant import LOW_STATE_SIZE, MujocoGo1Plant
from dynaflow_drake.systems.observer import StateObserver
from dynaflow_drake.systems.open_loop import Chain, OpenLoopActionSource, chain_plans
from dynaflow_drake.systems.planner_system import DynaFlowPlanner
from dynaflow_drake.systems.visualization import MujocoMeshcatVisualizer, draw_corridor

_PUSH_STREAM = 1  # keeps the push draws' seed sequence apart from the planner keys'


@dataclasses.dataclass
class BuiltDiagram:
    """A built diagram and the handles a runner needs."""

    scenario: sc.Scenario
    cfg: Go1Config
    diagram: Diagram
    station: Diagram
    logger: TickLogger
    x0: np.ndarray
    planner_system: DynaFlowPlanner | None = None
    planner: object | None = None
    checkpoint: Path | None = None
    chain: Chain | None = None
    pushes: list[PushSpec] = dataclasses.field(default_factory=list)
    meshcat: Meshcat | None = None
    build_s: float = 0.0

    @property
    def is_sim(self) -> bool:
        """True when the station has the sim-only ports."""
        return self.station.HasOutputPort("true_state")


def initial_state(robot, cfg: Go1Config) -> np.ndarray:
    """The run's initial state: the robot's `initial_state` dataset entry (lifted above the floor), else the keyframe."""
    init = getattr(robot, "initial_state", None)
    if init is None:
        return keyframe_state(cfg)
    from dynaflow_drake.data.start_state import dataset_state

    path = sc.resolve_path(init.dataset, "robot.initial_state.dataset", "dataset")
    return dataset_state(path, init.trajectory, init.step, cfg, key="robot.initial_state")


def make_station(robot, cfg: Go1Config, seed: int = 0, x0: np.ndarray | None = None) -> Diagram:
    """The station of a scenario's `robot:` entry (sim: MuJoCo plant starting at x0, default the keyframe;
    hardware: the Go1 over UDP)."""
    if isinstance(robot, sc.MujocoGo1):
        return _make_sim_station(robot, cfg, seed, keyframe_state(cfg) if x0 is None else x0)
    if isinstance(robot, sc.Go1Hardware) and sc.HARDWARE_AVAILABLE:
        from dynaflow_drake.hardware.station import make_hardware_station

        return make_hardware_station(robot, cfg)
    raise UserInputError(f"robot: no station for !{type(robot).__name__}")


def _make_sim_station(robot: sc.MujocoGo1, cfg: Go1Config, seed: int, x0: np.ndarray) -> Diagram:
    b = DiagramBuilder()
    plant = b.AddNamedSystem("go1_mujoco", MujocoGo1Plant(cfg, initial_state=x0))
    b.ExportInput(plant.GetInputPort("action"), "action")
    b.ExportInput(plant.GetInputPort("applied_wrench"), "applied_wrench")
    obs = robot.observation
    noise = np.zeros(S.STATE_DIM)
    for group, std in obs.noise_std.items():
        noise[S.GROUPS[group]] = std
    if obs.latency_ticks or noise.any():
        observer = b.AddNamedSystem("observer", StateObserver(obs.latency_ticks, noise, seed, cfg.control_dt, x0))
        b.Connect(plant.GetOutputPort("state"), observer.get_input_port())
        b.ExportOutput(observer.get_output_port(), "state_estimated")
    else:
        b.ExportOutput(plant.GetOutputPort("state"), "state_estimated")
    b.ExportOutput(plant.GetOutputPort("low_state"), "low_state")
    b.ExportOutput(plant.GetOutputPort("state"), "true_state")
    station = b.Build()
    station.set_name("sim_station")
    return station


def command_segments(scenario: sc.Scenario) -> list[Segment]:
    """The scenario's command schedule with gait names resolved to ids."""
    return [Segment(s.start_time, gait_id(s.gait), tuple(s.velocity), s.ramp_time) for s in scenario.commands]


def realize_pushes(scenario: sc.Scenario) -> list[PushSpec]:
    """Concrete pushes: fixed ones as given, random ones drawn from their seed (or random_seed and index)."""
    out = []
    for i, d in enumerate(scenario.disturbances):
        if isinstance(d, sc.Push):
            out.append(PushSpec(d.start_time, d.duration, d.magnitude, d.direction_deg))
        else:
            seed = d.seed if d.seed is not None else [scenario.random_seed, _PUSH_STREAM, i]
            out.append(sample_push(np.random.default_rng(seed), d.magnitude, d.direction_deg, d.start_time, d.duration))
    return out


class _StructureOnlyPlanner:
    """Stands in for the planner when only the diagram's structure is wanted (`dynaflow diagram`)."""

    def __init__(self, cfg: Go1Config):
        self.cfg, self.horizon, self.flow_steps = cfg, cfg.horizon, 0

    def plan(self, x0, c, key=None):
        raise RuntimeError("a structure-only diagram has no planner; build it without structure_only to run it")


def load_scenario_planner(config: sc.PlannerConfig):
    """The DynaFlow planner named by a scenario's planner section, and its resolved checkpoint path."""
    path = sc.resolve_path(config.checkpoint, "controller.planner.checkpoint", "DynaFlow checkpoint")
    from dynaflow_drake.flow.planner import load_planner

    return load_planner(path, flow_steps=config.flow_steps, fixed_noise_seed=config.fixed_noise_seed), path


def _check_planner_robot(planner, cfg: Go1Config) -> None:
    planner_cfg = dataclasses.replace(planner.cfg, keyframe=cfg.keyframe)
    if model_hash(planner_cfg) != model_hash(cfg):
        diffs = [f.name for f in dataclasses.fields(Go1Config) if getattr(planner_cfg, f.name) != getattr(cfg, f.name)]
        raise UserInputError(f"controller.planner.checkpoint: the planner's robot model/conventions differ from robot.model "
                             f"(fields: {diffs or ['model file contents']})")
    if planner.horizon != cfg.horizon:
        raise UserInputError(f"controller.planner.checkpoint: expected horizon {cfg.horizon}, got {planner.horizon}")


def build_diagram(scenario: sc.Scenario, planner=None, meshcat: Meshcat | None = None,
                  structure_only: bool = False, progress: bool = True) -> BuiltDiagram:
    """The whole diagram of a scenario. `planner`: any object of the planner contract (default: loaded from
    the scenario's checkpoint). `meshcat`: draw and record into it. `structure_only`: no planner is loaded or
    called, and the initial state is the keyframe (for pictures of the diagram)."""
    t0 = time.perf_counter()
    cfg = sc.robot_config(scenario)
    sc.validate(scenario, cfg=cfg)
    x0 = keyframe_state(cfg) if structure_only else initial_state(scenario.robot, cfg)
    segments = command_segments(scenario)
    b = DiagramBuilder()
    station = b.AddNamedSystem("station", make_station(scenario.robot, cfg, scenario.random_seed, x0))
    commands = b.AddNamedSystem("commands", CommandSchedule(segments))
    built = dict(planner_system=None, planner=None, checkpoint=None, chain=None)
    controller = scenario.controller
    if not isinstance(controller, sc.HoldPose):
        if structure_only:
            planner = _StructureOnlyPlanner(cfg)
        elif planner is None:
            planner, built["checkpoint"] = load_scenario_planner(controller.planner)
        if not structure_only:
            _check_planner_robot(planner, cfg)
        built["planner"] = planner
    if isinstance(controller, sc.DynaFlow):
        warm = not structure_only
        system = b.AddNamedSystem("dynaflow_planner", DynaFlowPlanner(
            planner, cfg, controller.actions_per_plan, controller.latency_ticks, controller.max_latency_ms,
            seed=scenario.random_seed, warm_up_state=x0 if warm else None,
            warm_up_command=command_at(segments, 0.0) if warm else None))
        b.Connect(station.GetOutputPort("state_estimated"), system.GetInputPort("state_estimated"))
        b.Connect(commands.get_output_port(), system.GetInputPort("command"))
        action_port = system.GetOutputPort("action")
        built["planner_system"] = system
    elif isinstance(controller, sc.OpenLoopChain):
        if structure_only:
            actions = np.zeros((controller.num_actions, S.ACTION_DIM))
        else:
            chain = chain_plans(planner, x0, lambda t: command_at(segments, t), controller.num_actions, cfg,
                                controller.actions_per_segment, scenario.random_seed, progress)
            built["chain"], actions = chain, chain.actions
        action_port = b.AddNamedSystem("open_loop_actions", OpenLoopActionSource(actions, cfg.control_dt)).get_output_port()
    else:
        action_port = b.AddNamedSystem("hold_pose", ConstantVectorSource(np.zeros(S.ACTION_DIM))).get_output_port()
    b.Connect(action_port, station.GetInputPort("action"))
    pushes = realize_pushes(scenario)
    channels = {"state_estimated": S.STATE_DIM, "low_state": LOW_STATE_SIZE, "action": S.ACTION_DIM, "command": COMMAND_SIZE}
    sources = {"state_estimated": station.GetOutputPort("state_estimated"), "low_state": station.GetOutputPort("low_state"),
               "action": action_port, "command": commands.get_output_port()}
    if station.HasOutputPort("true_state"):
        channels["true_state"], sources["true_state"] = S.STATE_DIM, station.GetOutputPort("true_state")
    if pushes:
        wrench = b.AddNamedSystem("pushes", PushDisturbance(pushes, cfg.control_dt)).get_output_port()
        b.Connect(wrench, station.GetInputPort("applied_wrench"))
        channels["wrench"], sources["wrench"] = WRENCH_SIZE, wrench
    logger = b.AddNamedSystem("logger", TickLogger(channels, cfg.control_dt))
    for name, port in sources.items():
        b.Connect(port, logger.GetInputPort(name))
    if meshcat is not None:
        period = scenario.visualization.publish_period or cfg.control_dt
        vis = b.AddNamedSystem("meshcat_go1", MujocoMeshcatVisualizer(cfg, meshcat, period))
        b.Connect(sources.get("true_state", sources["state_estimated"]), vis.get_input_port())
        if scenario.corridor is not None:
            draw_corridor(meshcat, x0, scenario.corridor.length, scenario.corridor.width)
    diagram = b.Build()
    diagram.set_name("dynaflow")
    return BuiltDiagram(scenario=scenario, cfg=cfg, diagram=diagram, station=station, logger=logger, x0=x0,
                        pushes=pushes, meshcat=meshcat, build_s=time.perf_counter() - t0, **built)

