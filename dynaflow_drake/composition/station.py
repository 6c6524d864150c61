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
import math
import time
from pathlib import Path

import numpy as np
from pydrake.geometry import Meshcat
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.composition.path_chain import chain_steering
from dynaflow_drake.data.conditioning import gait_id
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import resolve_checkpoint, resolve_path
from dynaflow_drake.hardware.station import make_hardware_station
from dynaflow_drake.physics.model import keyframe_state, load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.control.observation import noise_parts, state_noise_row
from dynaflow_drake.disturbances import registry
from dynaflow_drake.systems.command_source import COMMAND_SIZE, CommandSchedule, Segment, command_at
from dynaflow_drake.systems.disturbances import WRENCH_SIZE, CommandLinkSystem, ObservationSystem, WrenchSchedule, table_noise
from dynaflow_drake.systems.logger import TickLogger
from dynaflow_drake.robot.low_level import LOW_STATE_SIZE
from dynaflow_drake.systems.drake_go1 import DrakeGo1Plant
from dynaflow_drake.systems.mujoco_plant import MujocoGo1Plant
from dynaflow_drake.systems.open_loop import Chain, OpenLoopActionSource, chain_plans
from dynaflow_drake.systems.planner_system import DynaFlowPlanner
from dynaflow_drake.systems.visualization import MujocoMeshcatVisualizer, draw_corridor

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
    expert_system: object | None = None
    pushes: list = dataclasses.field(default_factory=list)  # the drawn !Push entries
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
    from dynaflow_drake.data.start_state import dataset_state  # matplotlib (data.mocap_diagnostics): only for a dataset initial_state

    path = resolve_path(init.dataset, "robot.initial_state.dataset", "dataset")
    return dataset_state(path, init.trajectory, init.step, cfg, key="robot.initial_state")


def run_ticks(scenario: sc.Scenario, cfg: Go1Config) -> int:
    """Control ticks a run's per-tick tables cover: the scenario's, and the final instant."""
    return math.ceil(scenario.duration / cfg.control_dt - 1e-9) + 1


def make_station(robot, cfg: Go1Config, seed: int = 0, x0: np.ndarray | None = None, meshcat: Meshcat | None = None,
                 publish_period: float | None = None, model_edits=()) -> Diagram:
    """The station of a scenario's `robot:` entry (sim: MuJoCo or Drake plant starting at x0, default the keyframe;
    hardware: the Go1 over UDP). The Drake plant draws itself into `meshcat` every publish_period (default control_dt).
    model_edits: (kind, drawn entry) edits of the simulated plant's model (disturbances.registry; MuJoCo or Drake: both
    build from the edited model)."""
    if isinstance(robot, (sc.MujocoGo1, sc.DrakeGo1)):
        return _make_sim_station(robot, cfg, seed, keyframe_state(cfg) if x0 is None else x0, meshcat, publish_period,
                                 model_edits)
    if isinstance(robot, sc.Go1Hardware):
        return make_hardware_station(robot, cfg)
    raise UserInputError(f"robot: no station for !{type(robot).__name__}")


def observer_noise_std(robot) -> np.ndarray:
    """(37,) the sim observer's noise standard deviation per state component (robot.observation.noise_std)."""
    std = np.zeros(S.STATE_DIM)
    for group, value in robot.observation.noise_std.items():
        std[S.GROUPS[group]] = value
    return std


def _make_sim_station(robot, cfg: Go1Config, seed: int, x0: np.ndarray, meshcat: Meshcat | None,
                      publish_period: float | None, model_edits=()) -> Diagram:
    b = DiagramBuilder()
    model = registry.edit_model(load_model(cfg), model_edits) if model_edits else None
    if isinstance(robot, sc.DrakeGo1):
        plant = b.AddNamedSystem("go1_drake", DrakeGo1Plant(robot, cfg, x0, meshcat, publish_period, model=model))
    else:
        plant = b.AddNamedSystem("go1_mujoco", MujocoGo1Plant(cfg, initial_state=x0, model=model,
                                                              compensation=sc.friction_compensation(robot)))
    b.ExportInput(plant.GetInputPort("action"), "action")
    b.ExportInput(plant.GetInputPort("applied_wrench"), "applied_wrench")
    latency, std = robot.observation.latency_ticks, observer_noise_std(robot)
    if latency or std.any():
        noise = (lambda k: (state_noise_row(std, seed, k), np.zeros(3))) if std.any() else None
        observer = b.AddNamedSystem("observer", ObservationSystem(latency, noise, cfg.control_dt, x0))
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


def realize_disturbances(scenario: sc.Scenario, cfg: Go1Config, ticks: int | None = None) -> registry.Realized:
    """The scenario's disturbances drawn and realized per attach point (disturbances.registry) over `ticks` control
    ticks (default: the run's)."""
    ticks = run_ticks(scenario, cfg) if ticks is None else ticks
    return registry.realize(scenario.disturbances, scenario.random_seed, cfg.control_dt, ticks)


def _planner_input(b: DiagramBuilder, port, realized: registry.Realized, x0: np.ndarray, cfg: Go1Config):
    """The planner's `state_estimated` source: the station's, delayed and corrupted as the disturbances say."""
    noise = realized.observation_noise
    if not realized.observation_delay and noise is None:
        return port
    system = b.AddNamedSystem("planner_input", ObservationSystem(
        realized.observation_delay, None if noise is None else table_noise(*noise_parts(noise)), cfg.control_dt, x0))
    b.Connect(port, system.get_input_port())
    return system.get_output_port()


def _plant_action(b: DiagramBuilder, port, realized: registry.Realized, cfg: Go1Config):
    """The action the station applies: the controller's, through the command link if there is one."""
    if realized.command_arrivals is None:
        return port
    link = b.AddNamedSystem("command_link", CommandLinkSystem(realized.command_arrivals, cfg.control_dt))
    b.Connect(port, link.get_input_port())
    return link.get_output_port()


def load_scenario_expert(controller: sc.Expert, cfg: Go1Config, structure_only: bool = False):
    """The expert policy an !Expert controller names (structure_only: the scripted expert, nothing loaded)."""
    if structure_only:
        from dynaflow_drake.expert.scripted import ScriptedExpert  # JAX: only for an !Expert controller

        return ScriptedExpert(cfg)
    from dynaflow_drake.expert.policy import load_expert  # JAX: only for an !Expert controller

    return load_expert(resolve_path(controller.policy, "controller.policy", "expert policy"), cfg)


class _StructureOnlyPlanner:
    """Stands in for the planner when only the diagram's structure is wanted (`dynaflow diagram`)."""

    def __init__(self, cfg: Go1Config):
        self.cfg, self.horizon, self.flow_steps = cfg, cfg.horizon, 0

    def plan(self, x0, c, key=None):
        raise RuntimeError("a structure-only diagram has no planner; build it without structure_only to run it")


def load_scenario_planner(config: sc.PlannerConfig):
    """The DynaFlow planner named by a scenario's planner section, and its resolved checkpoint path."""
    path = resolve_checkpoint(config.checkpoint, "controller.planner.checkpoint")
    from dynaflow_drake.flow.planner import load_planner  # JAX/flax: only where a planner runs

    return load_planner(path, flow_steps=config.flow_steps, fixed_noise_seed=config.fixed_noise_seed,
                        oscillation_gain=config.gains()), path


def build_diagram(scenario: sc.Scenario, planner=None, meshcat: Meshcat | None = None,
                  structure_only: bool = False, progress: bool = True, expert=None) -> BuiltDiagram:
    """The whole diagram of a scenario. `planner`: any object of the planner contract (default: loaded from
    the scenario's checkpoint); `expert`: an Expert for an !Expert controller (default: loaded from its policy).
    `meshcat`: draw and record into it. `structure_only`: no planner or expert is loaded or called, and the
    initial state is the keyframe (for pictures of the diagram)."""
    t0 = time.perf_counter()
    cfg = sc.robot_config(scenario)
    sc.validate(scenario, cfg=cfg)
    x0 = keyframe_state(cfg) if structure_only else initial_state(scenario.robot, cfg)
    segments = command_segments(scenario)
    b = DiagramBuilder()
    drake_plant = isinstance(scenario.robot, sc.DrakeGo1)  # draws itself (MeshcatVisualizer, ContactVisualizer)
    period = scenario.visualization.publish_period or cfg.control_dt
    ticks = run_ticks(scenario, cfg)
    disturbances = realize_disturbances(scenario, cfg, ticks)
    station = b.AddNamedSystem("station", make_station(scenario.robot, cfg, scenario.random_seed, x0,
                                                       meshcat if drake_plant else None, period, disturbances.model_edits))
    commands = b.AddNamedSystem("commands", CommandSchedule(segments))
    built = dict(planner_system=None, planner=None, checkpoint=None, chain=None, expert_system=None)
    controller = scenario.controller
    if isinstance(controller, (sc.DynaFlow, sc.OpenLoopChain)):
        if structure_only:
            planner = _StructureOnlyPlanner(cfg)
        elif planner is None:
            planner, built["checkpoint"] = load_scenario_planner(controller.planner)
        if not structure_only:
            from dynaflow_drake.flow.planner import check_planner_robot  # JAX: only where a planner runs

            check_planner_robot(planner.cfg, planner.horizon, cfg, "controller.planner.checkpoint")
        built["planner"] = planner
    if isinstance(controller, sc.DynaFlow):
        warm = not structure_only
        system = b.AddNamedSystem("dynaflow_planner", DynaFlowPlanner(
            planner, cfg, controller.actions_per_plan, controller.latency_ticks, controller.max_latency_ms,
            seed=scenario.random_seed, warm_up_state=x0 if warm else None,
            warm_up_command=command_at(segments, 0.0) if warm else None, ensemble_plans=controller.ensemble_plans,
            command_feedback=controller.feedback_gains()))
        b.Connect(_planner_input(b, station.GetOutputPort("state_estimated"), disturbances, x0, cfg),
                  system.GetInputPort("state_estimated"))
        b.Connect(commands.get_output_port(), system.GetInputPort("command"))
        action_port = system.GetOutputPort("action")
        built["planner_system"] = system
    elif isinstance(controller, sc.Expert):
        from dynaflow_drake.systems.expert_policy import ExpertPolicy  # JAX: only for an !Expert controller

        if expert is None:
            expert = load_scenario_expert(controller, cfg, structure_only)
        system = b.AddNamedSystem("expert_policy", ExpertPolicy(expert, cfg, scenario.random_seed, compile=not structure_only))
        b.Connect(_planner_input(b, station.GetOutputPort("state_estimated"), disturbances, x0, cfg),
                  system.GetInputPort("state_estimated"))
        b.Connect(commands.get_output_port(), system.GetInputPort("command"))
        action_port = system.GetOutputPort("action")
        built["expert_system"] = system
    elif isinstance(controller, sc.OpenLoopChain):
        if structure_only:
            actions = np.zeros((controller.num_actions, S.ACTION_DIM))
        else:
            chain = chain_plans(planner, x0, lambda t: command_at(segments, t), controller.num_actions, cfg,
                                controller.actions_per_segment, scenario.random_seed, progress,
                                steer=chain_steering(controller, x0, segments, cfg))
            built["chain"], actions = chain, chain.actions
        action_port = b.AddNamedSystem("open_loop_actions", OpenLoopActionSource(actions, cfg.control_dt)).get_output_port()
    else:
        action_port = b.AddNamedSystem("hold_pose", ConstantVectorSource(np.zeros(S.ACTION_DIM))).get_output_port()
    b.Connect(_plant_action(b, action_port, disturbances, cfg), station.GetInputPort("action"))
    pushes = disturbances.pushes()
    channels = {"state_estimated": S.STATE_DIM, "low_state": LOW_STATE_SIZE, "action": S.ACTION_DIM, "command": COMMAND_SIZE}
    sources = {"state_estimated": station.GetOutputPort("state_estimated"), "low_state": station.GetOutputPort("low_state"),
               "action": action_port, "command": commands.get_output_port()}
    if station.HasOutputPort("true_state"):
        channels["true_state"], sources["true_state"] = S.STATE_DIM, station.GetOutputPort("true_state")
    if disturbances.wrench is not None:
        wrench = b.AddNamedSystem("disturbance_wrench", WrenchSchedule(disturbances.wrench, cfg.control_dt)).get_output_port()
        b.Connect(wrench, station.GetInputPort("applied_wrench"))
        channels["wrench"], sources["wrench"] = WRENCH_SIZE, wrench
    logger = b.AddNamedSystem("logger", TickLogger(channels, cfg.control_dt))
    for name, port in sources.items():
        b.Connect(port, logger.GetInputPort(name))
    if meshcat is not None:
        if not drake_plant:
            vis = b.AddNamedSystem("meshcat_go1", MujocoMeshcatVisualizer(cfg, meshcat, period))
            b.Connect(sources.get("true_state", sources["state_estimated"]), vis.GetInputPort("state"))
            for name in ("command", "wrench"):  # the arrows (no wrench without pushes)
                if name in sources:
                    b.Connect(sources[name], vis.GetInputPort(name))
        if scenario.corridor is not None:
            draw_corridor(meshcat, x0, scenario.corridor.length, scenario.corridor.width)
    diagram = b.Build()
    diagram.set_name("dynaflow")
    return BuiltDiagram(scenario=scenario, cfg=cfg, diagram=diagram, station=station, logger=logger, x0=x0,
                        pushes=pushes, meshcat=meshcat, build_s=time.perf_counter() - t0, **built)

