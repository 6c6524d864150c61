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

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.composition.path_chain import chain_steering
from dynaflow_drake.data.conditioning import gait_id
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.hardware.station import make_hardware_station
from dynaflow_drake.physics.model import keyframe_state, load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.systems.command_source import COMMAND_SIZE, CommandSchedule, Segment, command_at
from dynaflow_drake.systems import disturbances as dist
from dynaflow_drake.systems.disturbances import WRENCH_SIZE, PushDisturbance, PushSpec, sample_push
from dynaflow_drake.systems.logger import TickLogger
from dynaflow_drake.robot.low_level import LOW_STATE_SIZE
from dynaflow_drake.systems.drake_go1 import DrakeGo1Plant
from dynaflow_drake.systems.mujoco_plant import MujocoGo1Plant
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
    from dynaflow_drake.data.start_state import dataset_state  # matplotlib (data.mocap_diagnostics): only for a dataset initial_state

    path = sc.resolve_path(init.dataset, "robot.initial_state.dataset", "dataset")
    return dataset_state(path, init.trajectory, init.step, cfg, key="robot.initial_state")


def make_station(robot, cfg: Go1Config, seed: int = 0, x0: np.ndarray | None = None, meshcat: Meshcat | None = None,
                 publish_period: float | None = None, plant_params: dist.PlantParams | None = None) -> Diagram:
    """The station of a scenario's `robot:` entry (sim: MuJoCo or Drake plant starting at x0, default the keyframe;
    hardware: the Go1 over UDP). The Drake plant draws itself into `meshcat` every publish_period (default control_dt).
    plant_params: disturbed model parameters of the simulated plant (MuJoCo or Drake: both build from the edited model)."""
    if isinstance(robot, (sc.MujocoGo1, sc.DrakeGo1)):
        return _make_sim_station(robot, cfg, seed, keyframe_state(cfg) if x0 is None else x0, meshcat, publish_period,
                                 plant_params)
    if isinstance(robot, sc.Go1Hardware):
        return make_hardware_station(robot, cfg)
    raise UserInputError(f"robot: no station for !{type(robot).__name__}")


def _make_sim_station(robot, cfg: Go1Config, seed: int, x0: np.ndarray, meshcat: Meshcat | None,
                      publish_period: float | None, plant_params: dist.PlantParams | None = None) -> Diagram:
    b = DiagramBuilder()
    model = None if plant_params is None else dist.apply_plant_params(load_model(cfg), plant_params)
    if isinstance(robot, sc.DrakeGo1):
        plant = b.AddNamedSystem("go1_drake", DrakeGo1Plant(robot, cfg, x0, meshcat, publish_period, model=model))
    else:
        plant = b.AddNamedSystem("go1_mujoco", MujocoGo1Plant(cfg, initial_state=x0, model=model))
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
        elif isinstance(d, sc.RandomPush):
            out.append(sample_push(_entry_rng(scenario, i), d.magnitude, d.direction_deg, d.start_time, d.duration))
    return out


@dataclasses.dataclass
class Disturbances:
    """A scenario's disturbances with the random entries drawn: the pushes, the state-estimate noise and the
    link as (entry index: their per-tick draw key, spec), the plant parameters; None where absent."""

    pushes: list[PushSpec]
    noise: tuple[int, dist.NoiseSpec] | None = None
    latency: tuple[int, dist.LatencySpec] | None = None
    plant: dist.PlantParams | None = None


def _entry_rng(scenario: sc.Scenario, i: int) -> np.random.Generator:
    seed = scenario.disturbances[i].seed
    return np.random.default_rng(seed if seed is not None else [scenario.random_seed, _PUSH_STREAM, i])


def draw_entry(scenario: sc.Scenario, i: int):
    """Entry i of the scenario's disturbances, a Random* one drawn as its fixed counterpart (a push stays)."""
    d = scenario.disturbances[i]
    if not type(d).__name__.startswith("Random") or isinstance(d, sc.RandomPush):
        return d
    rng = _entry_rng(scenario, i)
    uniform = lambda r: float(rng.uniform(*r))  # noqa: E731
    if isinstance(d, sc.RandomSensorNoise):
        kw = {}
        for ch, n, _ in dist.NOISE_CHANNELS:
            kw[f"{ch}_std"] = uniform(getattr(d, f"{ch}_std"))
            b = getattr(d, f"{ch}_bias")
            kw[f"{ch}_bias"] = [float(v) for v in rng.uniform(-b, b, n)] if b else []
        return sc.SensorNoise(scale=d.scale, **kw)
    if isinstance(d, sc.RandomLatency):
        ticks = lambda r: int(rng.integers(r[0], r[1], endpoint=True))  # noqa: E731
        return sc.Latency(ticks(d.observation_ticks), ticks(d.actuation_ticks), uniform(d.drop_probability),
                          uniform(d.late_probability), ticks(d.late_ticks))
    if isinstance(d, sc.RandomMotorStrength):
        return sc.MotorStrength([float(v) for v in rng.uniform(*d.strength, 12)],
                                [float(v) for v in rng.uniform(*d.torque_limit, 12)])
    if isinstance(d, sc.RandomPayload):
        return sc.Payload(uniform(d.mass), [float(rng.uniform(-c, c)) for c in d.com_offset])
    return sc.Ground(uniform(d.friction) if d.friction else None, uniform(d.slope_deg), uniform(d.slope_direction_deg))


def realize_disturbances(scenario: sc.Scenario) -> Disturbances:
    """The scenario's disturbances as the diagram (and the batched Monte Carlo backend) applies them."""
    out, plant = Disturbances(realize_pushes(scenario)), {}
    for i in range(len(scenario.disturbances)):
        d = draw_entry(scenario, i)
        if isinstance(d, sc.SensorNoise):
            std = [np.full(n, getattr(d, f"{ch}_std")) for ch, n, _ in dist.NOISE_CHANNELS]
            bias = [np.broadcast_to(np.asarray(getattr(d, f"{ch}_bias") or [0.0], float), n) for ch, n, _ in dist.NOISE_CHANNELS]
            out.noise = i, dist.NoiseSpec(d.scale * np.concatenate(std), d.scale * np.concatenate(bias))
        elif isinstance(d, sc.Latency):
            out.latency = i, dist.LatencySpec(d.observation_ticks, d.actuation_ticks, d.drop_probability,
                                              d.late_probability, d.late_ticks)
        elif isinstance(d, (sc.MotorStrength, sc.Payload, sc.Ground)):
            plant[type(d)] = d
    if plant:
        ms, pl, gr = (plant.get(t) for t in (sc.MotorStrength, sc.Payload, sc.Ground))
        out.plant = dist.PlantParams(
            strength=np.broadcast_to(np.asarray(ms.strength if ms else [1.0], float), 12),
            torque_limit=np.broadcast_to(np.asarray(ms.torque_limit if ms else [1.0], float), 12),
            payload_mass=pl.mass if pl else 0.0, com_offset=np.asarray(pl.com_offset if pl else [0.0] * 3, float),
            friction=gr.friction if gr else None, slope_deg=gr.slope_deg if gr else 0.0,
            slope_direction_deg=gr.slope_direction_deg if gr else 0.0)
    return out


def _planner_input(b: DiagramBuilder, port, disturbances: Disturbances, seed: int, x0: np.ndarray, cfg: Go1Config):
    """The planner's `state_estimated` source: the station's, delayed and corrupted as the disturbances say."""
    if disturbances.latency is not None and disturbances.latency[1].observation_ticks > 0:
        delay = b.AddNamedSystem("observation_delay", dist.ObservationDelay(disturbances.latency[1].observation_ticks, x0, cfg.control_dt))
        b.Connect(port, delay.get_input_port())
        port = delay.get_output_port()
    if disturbances.noise is not None:
        index, spec = disturbances.noise
        noise = b.AddNamedSystem("sensor_noise", dist.SensorNoiseSystem(spec, seed, index, cfg.control_dt))
        b.Connect(port, noise.get_input_port())
        port = noise.get_output_port()
    return port


def _plant_action(b: DiagramBuilder, port, disturbances: Disturbances, seed: int, cfg: Go1Config):
    """The action the station applies: the controller's, through the command link if there is one."""
    if disturbances.latency is None:
        return port
    index, spec = disturbances.latency
    link = b.AddNamedSystem("command_link", dist.CommandLinkSystem(spec, seed, index, cfg.control_dt))
    b.Connect(port, link.get_input_port())
    return link.get_output_port()


class _StructureOnlyPlanner:
    """Stands in for the planner when only the diagram's structure is wanted (`dynaflow diagram`)."""

    def __init__(self, cfg: Go1Config):
        self.cfg, self.horizon, self.flow_steps = cfg, cfg.horizon, 0

    def plan(self, x0, c, key=None):
        raise RuntimeError("a structure-only diagram has no planner; build it without structure_only to run it")


def load_scenario_planner(config: sc.PlannerConfig):
    """The DynaFlow planner named by a scenario's planner section, and its resolved checkpoint path."""
    path = sc.resolve_path(config.checkpoint, "controller.planner.checkpoint", "DynaFlow checkpoint")
    from dynaflow_drake.flow.planner import load_planner  # JAX/flax: only where a planner runs

    return load_planner(path, flow_steps=config.flow_steps, fixed_noise_seed=config.fixed_noise_seed), path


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
    drake_plant = isinstance(scenario.robot, sc.DrakeGo1)  # draws itself (MeshcatVisualizer, ContactVisualizer)
    period = scenario.visualization.publish_period or cfg.control_dt
    disturbances = realize_disturbances(scenario)
    station = b.AddNamedSystem("station", make_station(scenario.robot, cfg, scenario.random_seed, x0,
                                                       meshcat if drake_plant else None, period, disturbances.plant))
    commands = b.AddNamedSystem("commands", CommandSchedule(segments))
    built = dict(planner_system=None, planner=None, checkpoint=None, chain=None)
    controller = scenario.controller
    if not isinstance(controller, sc.HoldPose):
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
            warm_up_command=command_at(segments, 0.0) if warm else None, ensemble_plans=controller.ensemble_plans))
        b.Connect(_planner_input(b, station.GetOutputPort("state_estimated"), disturbances, scenario.random_seed, x0, cfg),
                  system.GetInputPort("state_estimated"))
        b.Connect(commands.get_output_port(), system.GetInputPort("command"))
        action_port = system.GetOutputPort("action")
        built["planner_system"] = system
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
    b.Connect(_plant_action(b, action_port, disturbances, scenario.random_seed, cfg), station.GetInputPort("action"))
    pushes = disturbances.pushes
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

