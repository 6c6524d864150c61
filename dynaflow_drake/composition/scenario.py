"""Typed scenario schema (dataclasses) loaded with pydrake's yaml_load_typed, with overrides.

A scenario file is one YAML mapping of `Scenario` fields. Variant fields are chosen by YAML tag:
`robot: !MujocoGo1 {...}` (later `!Go1Hardware {...}`), `controller: !DynaFlow {...}` /
`!OpenLoopChain {...}` / `!HoldPose {}`, `disturbances: [!Push {...}, !RandomPush {...}]`.
Before Drake builds the objects, the raw YAML is checked against the schema (config_schema, the checker
of every config file) so that every mistake (unknown key, wrong type, unknown tag) is one line naming
the file and the key path.
YAML is parsed with Drake's SafeLoader-based loader: no tag ever constructs a Python object.
"""

import dataclasses as dc
import math
import typing
from pathlib import Path
from typing import Annotated

import yaml
from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load_data, yaml_load_typed

from dynaflow_drake import yaml_input
from dynaflow_drake.config_schema import (DRAKE, NON_NEGATIVE, POSITIVE, PROBABILITY, SEED, Components, Range, check,
                                          describe, fail, hints, quote, strip_optional, union_options, violation)
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.hardware.config import Go1Hardware  # the `!Go1Hardware` robot is the hardware station's config
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import COMMAND_ENVELOPE, GO1, REPO_ROOT, Go1Config

FAILURE_CRITERIA = ("tracking", "push")  # -> Go1Config.fail_height_tracking / fail_height_push

# Value rules of the fields below (config_schema): finite always, and within what a Go1 can mean.
SECONDS = Range(0.0, 3600.0, "s")  # times within a run (an hour at most)
TICKS = Range(0, 1000)  # control ticks of delay (20 s)
ANGLE = Range(-360.0, 360.0, "deg")
FACTOR = Range(0.0, 10.0)  # motor strength and torque-limit factors
PUSH_N = Range(0.0, 1000.0, "N")  # a 1000 N push for 0.1 s gives the 12 kg trunk 8 m/s
NOISE = {"joint_position": Range(0.0, math.pi, "rad"), "joint_velocity": Range(0.0, 50.0, "rad/s"),
         "gyro": Range(0.0, 50.0, "rad/s"), "orientation": Range(0.0, math.pi, "rad"),
         "base_velocity": Range(0.0, 10.0, "m/s")}  # per sensor noise channel: stds and |bias|
BIAS = {ch: Range(-r.hi, r.hi, r.unit) for ch, r in NOISE.items()}
VELOCITY_COMMAND = Components(tuple((name, Range(lo, hi, unit)) for name, (lo, hi), unit in
                                    zip(("v_x", "v_y", "omega_z"), COMMAND_ENVELOPE, ("m/s", "m/s", "rad/s"))),
                              "the Go1's command envelope, robot.config.COMMAND_ENVELOPE")


@dc.dataclass
class Observation:
    """What `state_estimated` is in simulation: the true state `latency_ticks` control ticks ago, plus
    zero-mean Gaussian noise with a standard deviation per state group (keys of robot.state.GROUPS)."""

    latency_ticks: Annotated[int, TICKS] = 0
    noise_std: typing.Dict[str, Annotated[float, Range(0.0, 10.0)]] = dc.field(default_factory=dict)


@dc.dataclass
class InitialState:
    """The initial state `states[trajectory, step]` of a dataset file, with the base lifted so that no foot is
    below the floor (data.start_state)."""

    dataset: str = ""
    trajectory: Annotated[int, NON_NEGATIVE] = 0
    step: Annotated[int, NON_NEGATIVE] = 0


@dc.dataclass
class MujocoGo1:
    """The simulated Go1 (MuJoCo C plant). It starts at `keyframe`, or at `initial_state` if given.
    Relative paths: current directory first, then the repo root."""

    model: str = "models/go1/scene.xml"
    keyframe: str = "home"
    initial_state: typing.Optional[InitialState] = None
    observation: Observation = dc.field(default_factory=Observation)
    action_scale: str = "default"  # a name of robot.config.ACTION_SCALES; must be the planner checkpoint's


@dc.dataclass
class DrakeGo1:
    """The simulated Go1 as a Drake MultibodyPlant built from the same MJCF (systems.drake_go1), with the ports,
    state convention and observation of !MujocoGo1. It starts at rest at `keyframe` or `initial_state`
    (Drake has no default velocities). `contact_model`: point | hydroelastic | hydroelastic_with_fallback;
    `discrete_contact_approximation`: sap | lagged | similar; each foot sinks `static_penetration` m under
    its share of the weight (the contact stiffness); `motor_pd`: implicit (Drake's PD-controlled actuators)
    | explicit (the clipped PD torque from the state at each plant step, as MuJoCo). Defaults: the measured
    best fidelity per cost (docs/drake_plant.md)."""

    model: str = "models/go1/scene.xml"
    keyframe: str = "home"
    initial_state: typing.Optional[InitialState] = None
    observation: Observation = dc.field(default_factory=Observation)
    action_scale: str = "default"  # a name of robot.config.ACTION_SCALES; must be the planner checkpoint's
    time_step: float = 0.001
    contact_model: str = "point"
    discrete_contact_approximation: str = "sap"
    static_penetration: float = 0.001
    motor_pd: str = "implicit"

    def validate(self, key: str = "robot") -> None:
        """Raise UserInputError naming `key.field` for a plant setting out of range."""
        from dynaflow_drake.systems.drake_go1 import check_settings  # pydrake MultibodyPlant: only for a !DrakeGo1 robot

        check_settings(self, GO1, key)



@dc.dataclass
class PlannerConfig:
    """Where the trained DynaFlow planner comes from (see flow.planner.load_planner)."""

    checkpoint: str = "models/checkpoints/dynaflow_go1"
    flow_steps: Annotated[int, Range(1, 64)] = 1
    fixed_noise_seed: typing.Optional[Annotated[int, SEED]] = None


@dc.dataclass
class DynaFlow:
    """Receding-horizon control: every `actions_per_plan` control ticks (= `replan_period` s, which may be
    omitted) a plan is computed from the tick's `state_estimated`; it takes effect `latency_ticks` ticks
    later and executes its actions [latency_ticks, latency_ticks + actions_per_plan). A plan with a
    NaN/inf, or whose wall-clock planning time exceeds `max_latency_ms` (if set), is discarded.
    `ensemble_plans` > 1: each tick's action is the mean of the last that many plans' actions for that tick
    (temporal ensembling; 1: the newest plan alone)."""

    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    actions_per_plan: Annotated[int, Range(1)] = 5
    replan_period: typing.Optional[Annotated[float, Range(0.0, 60.0, "s", open="lo")]] = None
    latency_ticks: Annotated[int, NON_NEGATIVE] = 0
    max_latency_ms: typing.Optional[Annotated[float, POSITIVE]] = None
    ensemble_plans: Annotated[int, Range(1)] = 1


@dc.dataclass
class StraightLine:
    """The line through the chain's start position along its start heading."""


@dc.dataclass
class Waypoints:
    """The polyline from the chain's start position through `points` ([forward, left] m in the start-heading frame),
    continued along its last leg."""

    points: typing.List[list[float]] = dc.field(default_factory=lambda: [[1.0, 0.0]])  # pydrake: an inner typing.List fails


@dc.dataclass
class PathKeeping:
    """Each chain segment's command from the previous segment's planned end state (control.path_keeping): omega_z
    steers the heading towards the path point `lookahead` m ahead (`heading_gain` rad/s per rad), v_x makes up the
    lag behind the schedule's progress along the path (`progress_gain` m/s per m, at most `max_speed_change`); the
    schedule's values plus these, omega_z clipped to +-max_yaw_rate, v_x to >= 0; v_y stays the schedule's."""

    path: typing.Union[StraightLine, Waypoints] = dc.field(default_factory=StraightLine)
    heading_gain: float = 4.0
    lookahead: float = 1.0
    progress_gain: float = 0.5
    max_yaw_rate: float = 0.8
    max_speed_change: float = 0.2

    def check(self, need, key: str) -> None:
        """Value checks; `need(cond, key, expected, got)` raises."""
        for name in ("heading_gain", "progress_gain"):
            v = getattr(self, name)
            need(math.isfinite(v) and v >= 0, f"{key}.{name}", "a number >= 0", v)
        for name in ("lookahead", "max_yaw_rate", "max_speed_change"):
            v = getattr(self, name)
            need(math.isfinite(v) and v > 0, f"{key}.{name}", "a number > 0", v)
        if isinstance(self.path, Waypoints):
            pts = self.path.points
            ok = len(pts) > 0 and all(len(p) == 2 and all(map(math.isfinite, p)) for p in pts)
            need(ok, f"{key}.path.points", "a list of [forward, left] pairs (m)", pts)
            legs = zip([[0.0, 0.0]] + pts[:-1], pts)
            need(all(math.dist(a, b) > 0 for a, b in legs), f"{key}.path.points",
                 "points apart from each other and from the start [0, 0]", pts)


@dc.dataclass
class OpenLoopChain:
    """Open loop: `num_actions` actions built before the run by chaining plans (each segment starts at the
    previous segment's last planned state; `actions_per_segment` defaults to the planner horizon), then
    played with no replanning. Each segment's command: the schedule's (path_keeping null), or set by
    `path_keeping` from the previous segment's planned end state."""

    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    num_actions: Annotated[int, Range(1, 180_000)] = 450  # an hour of control ticks
    actions_per_segment: typing.Optional[Annotated[int, Range(1)]] = None
    path_keeping: typing.Optional[PathKeeping] = None


@dc.dataclass
class HoldPose:
    """No planner: the action is zero (the nominal pose) at every tick."""


@dc.dataclass
class CommandSegment:
    """From `start_time` on: gait name and velocity command (v_x, v_y, omega_z) in the base frame; the
    velocity ramps linearly from the previous segment's (zero before the first) over `ramp_time` s."""

    start_time: Annotated[float, SECONDS] = 0.0
    gait: str = "trot"
    velocity: Annotated[typing.List[float], VELOCITY_COMMAND] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    ramp_time: Annotated[float, SECONDS] = 0.0


@dc.dataclass
class Push:
    """A horizontal force of `magnitude` N on the trunk CoM, direction in the world xy plane (0 deg = +x,
    90 deg = +y), applied on the control ticks in [start_time, start_time + duration)."""

    start_time: Annotated[float, SECONDS] = 1.0
    duration: Annotated[float, Range(0.0, 3600.0, "s", open="lo")] = 0.1
    magnitude: Annotated[float, PUSH_N] = 50.0
    direction_deg: Annotated[float, ANGLE] = 90.0


@dc.dataclass
class RandomPush:
    """A Push whose values are drawn uniformly from [min, max] ranges. `seed` None: derived from the
    scenario's random_seed and the entry's index, so a trial is reproducible from random_seed alone."""

    magnitude: typing.List[Annotated[float, PUSH_N]] = dc.field(default_factory=lambda: [0.0, 50.0])
    direction_deg: typing.List[Annotated[float, ANGLE]] = dc.field(default_factory=lambda: [0.0, 360.0])
    start_time: typing.List[Annotated[float, SECONDS]] = dc.field(default_factory=lambda: [1.0, 2.0])
    duration: typing.List[Annotated[float, SECONDS]] = dc.field(default_factory=lambda: [0.1, 0.1])
    seed: typing.Optional[Annotated[int, SEED]] = None


@dc.dataclass
class SensorNoise:
    """Noise on the planner's state estimate only (plant, logger and failure test see the true state): at each
    control tick, per component, bias + N(0, std^2), all times `scale`. Channels: joint encoders (rad, rad/s),
    IMU gyro (body-frame base angular velocity, rad/s), orientation (a rotation vector in the body frame, rad,
    applied to the base quaternion), base linear velocity (m/s). A bias list: one value for all components, or
    one per component (12 joints, 3 axes); empty: 0."""

    scale: Annotated[float, Range(0.0, 100.0)] = 1.0
    joint_position_std: Annotated[float, NOISE["joint_position"]] = 0.0
    joint_velocity_std: Annotated[float, NOISE["joint_velocity"]] = 0.0
    gyro_std: Annotated[float, NOISE["gyro"]] = 0.0
    orientation_std: Annotated[float, NOISE["orientation"]] = 0.0
    base_velocity_std: Annotated[float, NOISE["base_velocity"]] = 0.0
    joint_position_bias: typing.List[Annotated[float, BIAS["joint_position"]]] = dc.field(default_factory=list)
    joint_velocity_bias: typing.List[Annotated[float, BIAS["joint_velocity"]]] = dc.field(default_factory=list)
    gyro_bias: typing.List[Annotated[float, BIAS["gyro"]]] = dc.field(default_factory=list)
    orientation_bias: typing.List[Annotated[float, BIAS["orientation"]]] = dc.field(default_factory=list)
    base_velocity_bias: typing.List[Annotated[float, BIAS["base_velocity"]]] = dc.field(default_factory=list)


@dc.dataclass
class RandomSensorNoise:
    """A SensorNoise drawn once per run: each std uniformly from its [min, max] range, each bias component
    uniformly from [-max, max] of its `*_bias` value. `seed` as in RandomPush."""

    scale: Annotated[float, Range(0.0, 100.0)] = 1.0
    joint_position_std: typing.List[Annotated[float, NOISE["joint_position"]]] = dc.field(default_factory=lambda: [0.0, 0.0])
    joint_velocity_std: typing.List[Annotated[float, NOISE["joint_velocity"]]] = dc.field(default_factory=lambda: [0.0, 0.0])
    gyro_std: typing.List[Annotated[float, NOISE["gyro"]]] = dc.field(default_factory=lambda: [0.0, 0.0])
    orientation_std: typing.List[Annotated[float, NOISE["orientation"]]] = dc.field(default_factory=lambda: [0.0, 0.0])
    base_velocity_std: typing.List[Annotated[float, NOISE["base_velocity"]]] = dc.field(default_factory=lambda: [0.0, 0.0])
    joint_position_bias: Annotated[float, NOISE["joint_position"]] = 0.0
    joint_velocity_bias: Annotated[float, NOISE["joint_velocity"]] = 0.0
    gyro_bias: Annotated[float, NOISE["gyro"]] = 0.0
    orientation_bias: Annotated[float, NOISE["orientation"]] = 0.0
    base_velocity_bias: Annotated[float, NOISE["base_velocity"]] = 0.0
    seed: typing.Optional[Annotated[int, SEED]] = None


@dc.dataclass
class Latency:
    """The link between planner and robot, in control ticks: the planner sees the state estimate of
    `observation_ticks` ticks ago; the action sent at tick k reaches the plant at tick k + `actuation_ticks`,
    or never (probability `drop_probability`), or `late_ticks` later still (probability `late_probability`).
    On each tick the plant applies the newest action arriving on it; with none arriving it keeps the last one,
    and a late action overwrites newer ones (the last command received stays applied, as in the Go1 emulator,
    hardware/emulator.py); 0 before the first arrives."""

    observation_ticks: Annotated[int, TICKS] = 0
    actuation_ticks: Annotated[int, TICKS] = 0
    drop_probability: Annotated[float, PROBABILITY] = 0.0
    late_probability: Annotated[float, PROBABILITY] = 0.0
    late_ticks: Annotated[int, Range(1, TICKS.hi)] = 1


@dc.dataclass
class RandomLatency:
    """A Latency drawn once per run: tick counts uniformly from integer [min, max] ranges (both included),
    probabilities uniformly from [min, max]. `seed` as in RandomPush."""

    observation_ticks: typing.List[Annotated[int, TICKS]] = dc.field(default_factory=lambda: [0, 0])
    actuation_ticks: typing.List[Annotated[int, TICKS]] = dc.field(default_factory=lambda: [0, 0])
    drop_probability: typing.List[Annotated[float, PROBABILITY]] = dc.field(default_factory=lambda: [0.0, 0.0])
    late_probability: typing.List[Annotated[float, PROBABILITY]] = dc.field(default_factory=lambda: [0.0, 0.0])
    late_ticks: typing.List[Annotated[int, Range(1, TICKS.hi)]] = dc.field(default_factory=lambda: [1, 1])
    seed: typing.Optional[Annotated[int, SEED]] = None


@dc.dataclass
class MotorStrength:
    """Each motor's torque times `strength` and its torque limit times `torque_limit` (factors: one for all
    joints or 12 in joint order FR, FL, RR, RL x hip, thigh, calf): tau = clip(strength (PD torque),
    +-torque_limit x the model's limit)."""

    strength: typing.List[Annotated[float, FACTOR]] = dc.field(default_factory=lambda: [1.0])
    torque_limit: typing.List[Annotated[float, FACTOR]] = dc.field(default_factory=lambda: [1.0])


@dc.dataclass
class RandomMotorStrength:
    """A MotorStrength drawn once per run, each joint's factors uniformly from the [min, max] ranges."""

    strength: typing.List[Annotated[float, FACTOR]] = dc.field(default_factory=lambda: [1.0, 1.0])
    torque_limit: typing.List[Annotated[float, FACTOR]] = dc.field(default_factory=lambda: [1.0, 1.0])
    seed: typing.Optional[Annotated[int, SEED]] = None


@dc.dataclass
class Payload:
    """`mass` kg fixed to the trunk as a point mass placed so that the trunk's centre of mass moves by
    `com_offset` (m, trunk frame); the trunk's inertia gains the point mass's. mass 0: the centre of mass
    moves and the inertia stays."""

    mass: Annotated[float, Range(0.0, 50.0, "kg")] = 0.0
    com_offset: typing.List[Annotated[float, Range(-1.0, 1.0, "m")]] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])


@dc.dataclass
class RandomPayload:
    """A Payload drawn once per run: mass uniformly from [min, max], each com_offset axis from [-max, max]."""

    mass: typing.List[Annotated[float, Range(0.0, 50.0, "kg")]] = dc.field(default_factory=lambda: [0.0, 0.0])
    com_offset: typing.List[Annotated[float, Range(-1.0, 1.0, "m")]] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    seed: typing.Optional[Annotated[int, SEED]] = None


@dc.dataclass
class Ground:
    """The sliding friction coefficient of the foot-floor contacts (None: the model's), and a slope of
    `slope_deg` going down towards `slope_direction_deg` (world xy plane, 0 = +x), simulated as gravity
    tilted by that angle: the state stays relative to the ground plane."""

    friction: typing.Optional[Annotated[float, Range(0.0, 10.0, open="lo")]] = None
    slope_deg: Annotated[float, Range(0.0, 45.0, "deg")] = 0.0
    slope_direction_deg: Annotated[float, ANGLE] = 0.0


@dc.dataclass
class RandomGround:
    """A Ground drawn once per run, each value uniformly from its [min, max] range (friction []: the model's)."""

    friction: typing.List[Annotated[float, Range(0.0, 10.0, open="lo")]] = dc.field(default_factory=list)
    slope_deg: typing.List[Annotated[float, Range(0.0, 45.0, "deg")]] = dc.field(default_factory=lambda: [0.0, 0.0])
    slope_direction_deg: typing.List[Annotated[float, ANGLE]] = dc.field(default_factory=lambda: [0.0, 360.0])
    seed: typing.Optional[Annotated[int, SEED]] = None


Disturbance = typing.Union[Push, RandomPush, SensorNoise, RandomSensorNoise, Latency, RandomLatency, MotorStrength,
                           RandomMotorStrength, Payload, RandomPayload, Ground, RandomGround]
# Entries of one kind (a fixed type and its Random variant): at most one per scenario, pushes excepted.
DISTURBANCE_KINDS = {SensorNoise: "sensor_noise", RandomSensorNoise: "sensor_noise", Latency: "latency",
                     RandomLatency: "latency", MotorStrength: "motor_strength", RandomMotorStrength: "motor_strength",
                     Payload: "payload", RandomPayload: "payload", Ground: "ground", RandomGround: "ground"}
PLANT_KINDS = ("motor_strength", "payload", "ground")  # change the MuJoCo model: !MujocoGo1 only
PLANNER_INPUT_KINDS = ("sensor_noise",)  # act on the planner's input: !DynaFlow only


@dc.dataclass
class Corridor:
    """A straight corridor from the start pose along the initial heading, checked in summary.json."""

    length: Annotated[float, Range(0.0, 1000.0, "m", open="lo")] = 4.0
    width: Annotated[float, Range(0.0, 1000.0, "m", open="lo")] = 1.0


@dc.dataclass
class Visualization:
    """Meshcat: the replay HTML is recorded at 1/publish_period frames per second (None: control_dt).
    The live server (`dynaflow run --meshcat`) binds `host` (localhost unless you ask otherwise)."""

    replay_html: bool = True
    publish_period: typing.Optional[Annotated[float, Range(0.0, 3600.0, "s", open="lo")]] = None
    host: str = "localhost"
    port: typing.Optional[Annotated[int, Range(1, 65535)]] = None


@dc.dataclass
class Scenario:
    """One run: the robot, the controller and what it is commanded, disturbances, and outputs."""

    description: str = ""
    inputs_made_by: str = ""  # the command that makes the files the scenario reads, named when one is missing
    random_seed: Annotated[int, SEED] = 0
    duration: Annotated[float, Range(0.0, 3600.0, "s", open="lo")] = 5.0
    target_realtime_rate: Annotated[float, Range(0.0, 100.0)] = 0.0  # 0: as fast as possible
    failure: str = "tracking"
    stop_on_failure: bool = True
    robot: typing.Union[MujocoGo1, Go1Hardware, DrakeGo1] = dc.field(default_factory=MujocoGo1)
    controller: typing.Union[DynaFlow, OpenLoopChain, HoldPose] = dc.field(default_factory=DynaFlow)
    commands: typing.List[CommandSegment] = dc.field(default_factory=lambda: [CommandSegment()])
    disturbances: typing.List[Disturbance] = dc.field(default_factory=list)
    corridor: typing.Optional[Corridor] = None
    visualization: Visualization = dc.field(default_factory=Visualization)
    plots: bool = True


def _resolve_field_types(cls, seen: set) -> None:
    """pydrake's yaml reads dataclasses.Field.type as is, so a schema class written under
    `from __future__ import annotations` (string annotations) would not load; store the resolved types."""
    if cls in seen or not dc.is_dataclass(cls):
        return
    seen.add(cls)
    hints = typing.get_type_hints(cls)
    for f in dc.fields(cls):
        f.type = hints[f.name]
        stack = [f.type]
        while stack:
            t = stack.pop()
            stack.extend(typing.get_args(t))
            _resolve_field_types(t, seen)


_resolve_field_types(Scenario, set())


# ---------------------------------------------------------------------------------------- loading


def load_scenario(path: str | Path | None = None, *, scenario_text: str | None = None,
                  overrides: typing.Sequence[str] = ()) -> Scenario:
    """Scenario from a file, then `scenario_text` (a YAML mapping), then each `--set key.path=value`."""
    scenario = Scenario()
    if path is not None:
        path = Path(path)
        scenario = _load_layer(yaml_input.read_text(path, "scenario file"), str(path), scenario, require_content=True)
    if scenario_text is not None:
        scenario = _load_layer(scenario_text, "--scenario-text", scenario, require_content=False)
    for item in overrides:
        scenario = _load_layer(override_yaml(item, scenario), f"--set {quote(item)}", scenario, require_content=False)
    validate(scenario, str(path) if path is not None else "scenario")
    return scenario


def dump_scenario(scenario: Scenario) -> str:
    """The realized scenario as YAML (loadable with load_scenario)."""
    return yaml_dump_typed(scenario)


def override_yaml(item: str, scenario: Scenario) -> str:
    """YAML text for one `key.path=value` override; variant fields on the path keep their current tag."""
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise UserInputError(f"--set {quote(item)}: expected key.path=value")
    parts = key.strip().split(".")
    lines, obj, schema = [], scenario, Scenario
    for depth, name in enumerate(parts):
        fields = {f.name: f for f in dc.fields(schema)} if dc.is_dataclass(schema) else {}
        if name not in fields:
            prefix = ".".join(parts[:depth]) or "scenario"
            raise UserInputError(f"--set {quote(item)}: {prefix} has no field {quote(repr(name))} (expected one of {sorted(fields)})")
        ftype = hints(schema)[name]
        obj = getattr(obj, name)
        last = depth == len(parts) - 1
        tag = f" !{type(obj).__name__}" if union_options(ftype) and not last else ""
        lines.append("  " * depth + f"{name}:{tag}" + (f" {value}" if last else ""))
        schema = type(obj) if union_options(ftype) else strip_optional(ftype)
        if obj is None and dc.is_dataclass(schema):  # an unset optional section, e.g. corridor
            obj = schema()
        if not last and not dc.is_dataclass(schema):
            raise UserInputError(f"--set {quote(item)}: {quote('.'.join(parts[:depth + 1]))} is not a mapping of fields")
    return "\n".join(lines) + "\n"


def _load_layer(text: str, source: str, defaults: Scenario, require_content: bool) -> Scenario:
    yaml_input.check_text(text, source)  # size, nesting, duplicate keys: before pydrake's loader sees the text
    try:
        raw = yaml_load_data(text, private=True)  # root `_` keys (anchors) are skipped by check
    except yaml.YAMLError as e:
        hint = ""
        if "mapping node" in str(getattr(e, "problem", "")):  # Drake's loader reads every tag as a variant
            hint = "a tag (!Name) must mark a mapping of fields, as in !Push {...}; "
        raise yaml_input.yaml_error(source, e, hint) from None
    if raw is None:
        if require_content:
            raise UserInputError(f"{source}: expected a mapping of scenario fields, got an empty document")
        return defaults
    if not isinstance(raw, dict) or "_tag" in raw:
        raise UserInputError(f"{source}: expected a mapping of scenario fields at the top level, got {describe(raw)}")
    for key in raw:
        if not isinstance(key, str):  # pydrake's loader needs text keys at the root
            fail(source, repr(key), "expected a field name (YAML reads on, off, yes, no, ~ and numbers as values: quote them)")
    check(raw, Scenario, "", source, scalars=DRAKE)
    try:
        return yaml_load_typed(schema=Scenario, data=text, defaults=defaults)
    except (RuntimeError, ValueError, TypeError) as e:  # a case the schema check above did not foresee
        raise UserInputError(f"{source}: {str(e).splitlines()[0]}") from None


# --------------------------------------------------------------------------- semantic checks


def resolve_path(value: str, key: str, what: str) -> Path:
    """An existing file or folder: absolute, or relative to the current directory, then the repo root."""
    p = Path(value).expanduser()
    candidates = [p] if p.is_absolute() else list(dict.fromkeys([Path.cwd() / p, REPO_ROOT / p]))  # cwd may be the root
    for c in candidates:
        if c.exists():
            return c.resolve()
    tried = " or ".join(str(c) for c in candidates)
    raise UserInputError(f"{key}: {what} not found: {value} (looked for {tried})")


def robot_config(scenario: Scenario) -> Go1Config:
    """The Go1Config of the scenario's robot (model file and keyframe from the scenario)."""
    robot = scenario.robot
    if isinstance(robot, (MujocoGo1, DrakeGo1)):
        model = resolve_path(robot.model, "robot.model", "MJCF model file")
        try:
            return dc.replace(GO1, model_path=str(model), keyframe=robot.keyframe).with_action_scale(robot.action_scale)
        except UserInputError as e:
            raise UserInputError(f"robot.{e}") from None
    return GO1


def _needs(source: str):
    """need(cond, key, expected, got): raise the one-line UserInputError of a failed check."""
    def need(cond: bool, key: str, expected: str, got) -> None:
        if not cond:
            raise UserInputError(f"{source}: {key}: expected {expected}, got {quote(repr(got))}")

    return need


def validate(scenario: Scenario, source: str = "scenario", cfg: Go1Config = GO1) -> None:
    """Check the fields' value rules (also of a scenario made in code) and the cross-field rules; raise
    UserInputError with the offending key."""
    need = _needs(source)
    bad = violation(scenario)
    if bad:
        need(False, *bad)
    need(scenario.failure in FAILURE_CRITERIA, "failure", f"one of {list(FAILURE_CRITERIA)}", scenario.failure)
    if isinstance(scenario.robot, (MujocoGo1, DrakeGo1)):
        init = scenario.robot.initial_state
        if init is not None:
            need(bool(init.dataset), "robot.initial_state.dataset", "a dataset file (.npz or chunk folder)", init.dataset)
        for group in scenario.robot.observation.noise_std:
            need(group in S.GROUPS, f"robot.observation.noise_std.{quote(group)}", f"a state group in {sorted(S.GROUPS)}", group)
    else:
        need(not scenario.disturbances, "disturbances", "an empty list with a hardware robot (pushes need !MujocoGo1)",
             f"{len(scenario.disturbances)} entries")
    _validate_controller(scenario.controller, need, cfg)
    need(len(scenario.commands) > 0, "commands", "at least one segment", [])

    last = -math.inf
    for i, seg in enumerate(scenario.commands):
        key = f"commands[{i}]"
        need(seg.gait in GAITS, f"{key}.gait", f"one of {list(GAITS)}", seg.gait)
        need(seg.start_time > last, f"{key}.start_time", "strictly increasing start times", seg.start_time)
        last = seg.start_time
    need(scenario.commands[0].start_time <= 0, "commands[0].start_time", "0 (the first segment starts the run)", scenario.commands[0].start_time)
    validate_disturbances(scenario, need)


def _validate_controller(c, need, cfg: Go1Config) -> None:
    if isinstance(c, HoldPose):
        return
    if isinstance(c, DynaFlow):
        if c.replan_period is not None:
            need(math.isclose(c.replan_period / cfg.control_dt, c.actions_per_plan), "controller.replan_period",
                 f"actions_per_plan * control_dt = {c.actions_per_plan * cfg.control_dt:g} s (or omit it)", c.replan_period)
        need(c.latency_ticks <= c.actions_per_plan, "controller.latency_ticks", "between 0 and actions_per_plan", c.latency_ticks)
        need(c.latency_ticks + c.actions_per_plan <= cfg.horizon, "controller.actions_per_plan",
             f"latency_ticks + actions_per_plan <= horizon ({cfg.horizon})", c.actions_per_plan)
        need(1 <= c.ensemble_plans <= cfg.horizon, "controller.ensemble_plans", f"between 1 and the horizon ({cfg.horizon})",
             c.ensemble_plans)
    else:
        if c.actions_per_segment is not None:
            need(1 <= c.actions_per_segment <= cfg.horizon, "controller.actions_per_segment", f"between 1 and the horizon ({cfg.horizon})", c.actions_per_segment)
        if c.path_keeping is not None:
            c.path_keeping.check(need, "controller.path_keeping")


# ------------------------------------------------------------------------------ disturbances


def validate_disturbances(scenario: Scenario, need) -> None:
    """The `disturbances` entries: values, at most one entry per kind, and what the robot/controller allow."""
    seen = {}
    for i, d in enumerate(scenario.disturbances):
        key = f"disturbances[{i}]"
        check_disturbance(d, key, need)
        if isinstance(d, Push):
            need(d.start_time < scenario.duration, f"{key}.start_time",
                 f"a time before the scenario's end (duration {scenario.duration:g} s): a later push is never applied",
                 d.start_time)
        elif isinstance(d, RandomPush):
            need(d.start_time[1] <= scenario.duration, f"{key}.start_time",
                 f"a range within the scenario (duration {scenario.duration:g} s): a later push is never applied",
                 d.start_time)
        kind = DISTURBANCE_KINDS.get(type(d))
        if kind is None:
            continue
        need(kind not in seen, key, f"at most one {kind} entry (another is {seen.get(kind)})", f"!{type(d).__name__}")
        seen[kind] = key
        if kind in PLANT_KINDS:
            need(isinstance(scenario.robot, MujocoGo1), key, "a !MujocoGo1 robot (it changes the MuJoCo model)",
                 f"!{type(d).__name__} with !{type(scenario.robot).__name__}")
        observes = kind in PLANNER_INPUT_KINDS or (kind == "latency" and max(_as_list(d.observation_ticks)) > 0)
        if observes:
            need(isinstance(scenario.controller, DynaFlow), key, "a !DynaFlow controller (it acts on the planner's input)",
                 f"!{type(d).__name__} with !{type(scenario.controller).__name__}")


def _as_list(v) -> list:
    return list(v) if isinstance(v, list) else [v]


def check_disturbance(d, key: str, need) -> None:
    """Value checks of one disturbance entry (its fields' rules, then ranges and sizes); `need(cond, key, expected,
    got)` raises."""
    bad = violation(d, key)
    if bad:
        need(False, *bad)

    def rng(name: str, integer: bool = False) -> None:
        r = getattr(d, name)
        ok = len(r) == 2 and r[0] <= r[1] and (not integer or all(float(x).is_integer() for x in r))
        need(ok, f"{key}.{name}", "a range [min, max] with min <= max" + (" (integers)" if integer else ""), r)

    def per(name: str, n: int, may_be_empty: bool = True) -> None:
        v = getattr(d, name)
        need(len(v) in ((0, 1, n) if may_be_empty else (1, n)), f"{key}.{name}", f"1 or {n} values", v)

    if isinstance(d, RandomPush):
        for name in ("magnitude", "direction_deg", "start_time", "duration"):
            rng(name)
        need(d.duration[0] > 0, f"{key}.duration", "a range with min > 0", d.duration)
    elif isinstance(d, SensorNoise):
        for ch, n in _NOISE_CHANNELS.items():
            per(f"{ch}_bias", n)
    elif isinstance(d, RandomSensorNoise):
        for ch in _NOISE_CHANNELS:
            rng(f"{ch}_std")
    elif isinstance(d, Latency):
        need(d.drop_probability + d.late_probability <= 1, key, "drop_probability + late_probability <= 1",
             d.drop_probability + d.late_probability)
    elif isinstance(d, RandomLatency):
        for name in ("observation_ticks", "actuation_ticks", "late_ticks"):
            rng(name, integer=True)
        rng("drop_probability")
        rng("late_probability")
        need(d.drop_probability[1] + d.late_probability[1] <= 1, key, "max drop_probability + max late_probability <= 1",
             d.drop_probability[1] + d.late_probability[1])
    elif isinstance(d, MotorStrength):
        per("strength", 12, may_be_empty=False)
        per("torque_limit", 12, may_be_empty=False)
    elif isinstance(d, RandomMotorStrength):
        rng("strength")
        rng("torque_limit")
    elif isinstance(d, Payload):
        need(len(d.com_offset) == 3, f"{key}.com_offset", "3 values (m)", d.com_offset)
    elif isinstance(d, RandomPayload):
        rng("mass")
        need(len(d.com_offset) == 3 and all(x >= 0 for x in d.com_offset), f"{key}.com_offset", "3 maxima >= 0 (m)",
             d.com_offset)
    elif isinstance(d, RandomGround):
        if d.friction:
            rng("friction")
        rng("slope_deg")
        rng("slope_direction_deg")


_NOISE_CHANNELS = {"joint_position": 12, "joint_velocity": 12, "gyro": 3, "orientation": 3, "base_velocity": 3}


def parse_disturbance(raw, source: str, key: str):
    """One disturbance entry from raw YAML data (pydrake's yaml_load_data: a tag as `_tag`), schema- and
    value-checked like a scenario's entry; errors name `source` and `key`."""
    check(raw, Disturbance, key, source, scalars=DRAKE)
    entry = yaml_load_typed(schema=_DisturbanceEntry, data=_dump_entry(raw)).entry
    check_disturbance(entry, key, _needs(source))
    return entry


@dc.dataclass
class _DisturbanceEntry:
    entry: Disturbance = dc.field(default_factory=Push)


def _dump_entry(raw) -> str:
    return yaml_dump({"entry": raw})


def with_value(entry, field: str, value: float):
    """A copy of a disturbance entry with one numeric field set to `value`: a number field to it, a range of a
    Random* entry to [value, value], a per-component list to [value]."""
    t = strip_optional(hints(type(entry))[field])
    if typing.get_origin(t) in (list, typing.List):
        v = int(value) if typing.get_args(t)[0] is int else float(value)
        new = [v, v] if type(entry).__name__.startswith("Random") else [v]
    else:
        new = int(value) if t is int else float(value)
    return dc.replace(entry, **{field: new})
