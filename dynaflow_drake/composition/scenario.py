"""Typed scenario schema (dataclasses) loaded with pydrake's yaml_load_typed, with overrides.

A scenario file is one YAML mapping of `Scenario` fields. Variant fields are chosen by YAML tag:
`robot: !MujocoGo1 {...}` (later `!Go1Hardware {...}`), `controller: !DynaFlow {...}` /
`!OpenLoopChain {...}` / `!HoldPose {}`, `disturbances: [!Push {...}, !Latency {...}]` (the kinds of
disturbances.registry; a value that varies per run is `!Uniform {min, max}`).
Before Drake builds the objects, the raw YAML is checked against the schema (config_schema, the checker
of every config file) so that every mistake (unknown key, wrong type, unknown tag) is one line naming
the file and the key path.
YAML is parsed with Drake's SafeLoader-based loader: no tag ever constructs a Python object.
"""

import dataclasses as dc
import math
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load_data, yaml_load_typed

from dynaflow_drake import yaml_input
from dynaflow_drake.config_schema import DRAKE, check, describe, fail, hints, strip_optional, union_options
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.disturbances import registry
from dynaflow_drake.disturbances.push import Push
from dynaflow_drake.disturbances.registry import Disturbance
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import resolve_path
from dynaflow_drake.hardware.config import Go1Hardware  # the `!Go1Hardware` robot is the hardware station's config
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import GO1, Go1Config

FAILURE_CRITERIA = ("tracking", "push")  # -> Go1Config.fail_height_tracking / fail_height_push


@dc.dataclass
class Observation:
    """What `state_estimated` is in simulation: the true state `latency_ticks` control ticks ago, plus
    zero-mean Gaussian noise with a standard deviation per state group (keys of robot.state.GROUPS)."""

    latency_ticks: int = 0
    noise_std: typing.Dict[str, float] = dc.field(default_factory=dict)


@dc.dataclass
class InitialState:
    """The initial state `states[trajectory, step]` of a dataset file, with the base lifted so that no foot is
    below the floor (data.start_state)."""

    dataset: str = ""
    trajectory: int = 0
    step: int = 0


@dc.dataclass
class MujocoGo1:
    """The simulated Go1 (MuJoCo C plant). It starts at `keyframe`, or at `initial_state` if given.
    Relative paths: current directory first, then the repo root."""

    model: str = "models/go1/scene.xml"
    keyframe: str = "home"
    initial_state: typing.Optional[InitialState] = None
    observation: Observation = dc.field(default_factory=Observation)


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
    flow_steps: int = 1
    fixed_noise_seed: typing.Optional[int] = None


@dc.dataclass
class DynaFlow:
    """Receding-horizon control: every `actions_per_plan` control ticks (= `replan_period` s, which may be
    omitted) a plan is computed from the tick's `state_estimated`; it takes effect `latency_ticks` ticks
    later and executes its actions [latency_ticks, latency_ticks + actions_per_plan). A plan with a
    NaN/inf, or whose wall-clock planning time exceeds `max_latency_ms` (if set), is discarded.
    `ensemble_plans` > 1: each tick's action is the mean of the last that many plans' actions for that tick
    (temporal ensembling; 1: the newest plan alone)."""

    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    actions_per_plan: int = 5
    replan_period: typing.Optional[float] = None
    latency_ticks: int = 0
    max_latency_ms: typing.Optional[float] = None
    ensemble_plans: int = 1


@dc.dataclass
class OpenLoopChain:
    """Open loop: `num_actions` actions built before the run by chaining plans (each segment starts at the
    previous segment's last planned state; `actions_per_segment` defaults to the planner horizon), then
    played with no replanning."""

    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    num_actions: int = 450
    actions_per_segment: typing.Optional[int] = None


@dc.dataclass
class Expert:
    """A trained expert policy (expert.policy: `policy` is its expert_policy.npz or the folder holding it) acting on
    `state_estimated` at every control tick, e.g. the PPO expert behind the data (the same timing as !DynaFlow)."""

    policy: str = "models/expert"


@dc.dataclass
class HoldPose:
    """No planner: the action is zero (the nominal pose) at every tick."""


@dc.dataclass
class CommandSegment:
    """From `start_time` on: gait name and velocity command (v_x, v_y, omega_z) in the base frame; the
    velocity ramps linearly from the previous segment's (zero before the first) over `ramp_time` s."""

    start_time: float = 0.0
    gait: str = "trot"
    velocity: typing.List[float] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    ramp_time: float = 0.0


@dc.dataclass
class Corridor:
    """A straight corridor from the start pose along the initial heading, checked in summary.json."""

    length: float = 4.0
    width: float = 1.0


@dc.dataclass
class Visualization:
    """Meshcat: the replay HTML is recorded at 1/publish_period frames per second (None: control_dt).
    The live server (`dynaflow run --meshcat`) binds `host` (localhost unless you ask otherwise)."""

    replay_html: bool = True
    publish_period: typing.Optional[float] = None
    host: str = "localhost"
    port: typing.Optional[int] = None


@dc.dataclass
class Scenario:
    """One run: the robot, the controller and what it is commanded, disturbances, and outputs."""

    description: str = ""
    random_seed: int = 0
    duration: float = 5.0
    target_realtime_rate: float = 0.0
    failure: str = "tracking"
    stop_on_failure: bool = True
    robot: typing.Union[MujocoGo1, Go1Hardware, DrakeGo1] = dc.field(default_factory=MujocoGo1)
    controller: typing.Union[DynaFlow, OpenLoopChain, Expert, HoldPose] = dc.field(default_factory=DynaFlow)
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
        scenario = _load_layer(override_yaml(item, scenario), f"--set {item}", scenario, require_content=False)
    validate(scenario, str(path) if path is not None else "scenario")
    return scenario


def dump_scenario(scenario: Scenario) -> str:
    """The realized scenario as YAML (loadable with load_scenario)."""
    return yaml_dump_typed(scenario)


def override_yaml(item: str, scenario: Scenario) -> str:
    """YAML text for one `key.path=value` override; variant fields on the path keep their current tag."""
    key, sep, value = item.partition("=")
    if not sep or not key.strip():
        raise UserInputError(f"--set {item}: expected key.path=value")
    parts = key.strip().split(".")
    lines, obj, schema = [], scenario, Scenario
    for depth, name in enumerate(parts):
        fields = {f.name: f for f in dc.fields(schema)} if dc.is_dataclass(schema) else {}
        if name not in fields:
            prefix = ".".join(parts[:depth]) or "scenario"
            raise UserInputError(f"--set {item}: {prefix} has no field {name!r} (expected one of {sorted(fields)})")
        ftype = hints(schema)[name]
        obj = getattr(obj, name)
        last = depth == len(parts) - 1
        tag = f" !{type(obj).__name__}" if union_options(ftype) and not last else ""
        lines.append("  " * depth + f"{name}:{tag}" + (f" {value}" if last else ""))
        schema = type(obj) if union_options(ftype) else strip_optional(ftype)
        if obj is None and dc.is_dataclass(schema):  # an unset optional section, e.g. corridor
            obj = schema()
        if not last and not dc.is_dataclass(schema):
            raise UserInputError(f"--set {item}: {'.'.join(parts[:depth + 1])} is not a mapping of fields")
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


def robot_config(scenario: Scenario) -> Go1Config:
    """The Go1Config of the scenario's robot (model file and keyframe from the scenario)."""
    robot = scenario.robot
    if isinstance(robot, (MujocoGo1, DrakeGo1)):
        model = resolve_path(robot.model, "robot.model", "MJCF model file")
        return dc.replace(GO1, model_path=str(model), keyframe=robot.keyframe)
    return GO1


def validate(scenario: Scenario, source: str = "scenario", cfg: Go1Config = GO1) -> None:
    """Check values and cross-field rules; raise UserInputError with the offending key."""
    def need(cond: bool, key: str, expected: str, got) -> None:
        if not cond:
            raise UserInputError(f"{source}: {key}: expected {expected}, got {got!r}")

    need(math.isfinite(scenario.duration) and scenario.duration > 0, "duration", "a positive number of seconds", scenario.duration)
    need(scenario.random_seed >= 0, "random_seed", "an integer >= 0", scenario.random_seed)
    need(scenario.target_realtime_rate >= 0, "target_realtime_rate", ">= 0 (0: as fast as possible)", scenario.target_realtime_rate)
    need(scenario.failure in FAILURE_CRITERIA, "failure", f"one of {list(FAILURE_CRITERIA)}", scenario.failure)
    if isinstance(scenario.robot, (MujocoGo1, DrakeGo1)):
        init = scenario.robot.initial_state
        if init is not None:
            need(bool(init.dataset), "robot.initial_state.dataset", "a dataset file (.npz or chunk folder)", init.dataset)
        obs = scenario.robot.observation
        need(obs.latency_ticks >= 0, "robot.observation.latency_ticks", ">= 0", obs.latency_ticks)
        for group, std in obs.noise_std.items():
            need(group in S.GROUPS, f"robot.observation.noise_std.{group}", f"a state group in {sorted(S.GROUPS)}", group)
            need(std >= 0, f"robot.observation.noise_std.{group}", ">= 0", std)
    else:
        need(not scenario.disturbances, "disturbances", "an empty list with a hardware robot (pushes need !MujocoGo1)",
             f"{len(scenario.disturbances)} entries")
    _validate_controller(scenario.controller, need, cfg)
    need(len(scenario.commands) > 0, "commands", "at least one segment", [])

    last = -math.inf
    for i, seg in enumerate(scenario.commands):
        key = f"commands[{i}]"
        need(seg.gait in GAITS, f"{key}.gait", f"one of {list(GAITS)}", seg.gait)
        need(len(seg.velocity) == 3, f"{key}.velocity", "3 values [v_x, v_y, omega_z]", seg.velocity)
        need(seg.ramp_time >= 0, f"{key}.ramp_time", ">= 0", seg.ramp_time)
        need(seg.start_time > last, f"{key}.start_time", "strictly increasing start times", seg.start_time)
        last = seg.start_time
    need(scenario.commands[0].start_time <= 0, "commands[0].start_time", "0 (the first segment starts the run)", scenario.commands[0].start_time)
    validate_disturbances(scenario, need)
    if scenario.corridor is not None:
        need(scenario.corridor.length > 0 and scenario.corridor.width > 0, "corridor", "positive length and width",
             f"length={scenario.corridor.length}, width={scenario.corridor.width}")
    vis = scenario.visualization
    if vis.publish_period is not None:
        need(vis.publish_period > 0, "visualization.publish_period", "> 0 seconds", vis.publish_period)


def _validate_controller(c, need, cfg: Go1Config) -> None:
    if isinstance(c, HoldPose):
        return
    if isinstance(c, Expert):
        need(bool(c.policy), "controller.policy", "an expert policy file or folder", c.policy)
        return
    need(c.planner.flow_steps >= 1, "controller.planner.flow_steps", ">= 1", c.planner.flow_steps)
    if isinstance(c, DynaFlow):
        need(c.actions_per_plan >= 1, "controller.actions_per_plan", ">= 1", c.actions_per_plan)
        if c.replan_period is not None:
            need(math.isclose(c.replan_period / cfg.control_dt, c.actions_per_plan), "controller.replan_period",
                 f"actions_per_plan * control_dt = {c.actions_per_plan * cfg.control_dt:g} s (or omit it)", c.replan_period)
        need(0 <= c.latency_ticks <= c.actions_per_plan, "controller.latency_ticks", "between 0 and actions_per_plan", c.latency_ticks)
        need(c.latency_ticks + c.actions_per_plan <= cfg.horizon, "controller.actions_per_plan",
             f"latency_ticks + actions_per_plan <= horizon ({cfg.horizon})", c.actions_per_plan)
        need(1 <= c.ensemble_plans <= cfg.horizon, "controller.ensemble_plans", f"between 1 and the horizon ({cfg.horizon})",
             c.ensemble_plans)
        if c.max_latency_ms is not None:
            need(c.max_latency_ms > 0, "controller.max_latency_ms", "> 0 (or null for no deadline)", c.max_latency_ms)
    else:
        need(c.num_actions >= 1, "controller.num_actions", ">= 1", c.num_actions)
        if c.actions_per_segment is not None:
            need(1 <= c.actions_per_segment <= cfg.horizon, "controller.actions_per_segment", f"between 1 and the horizon ({cfg.horizon})", c.actions_per_segment)


# ------------------------------------------------------------------------------ disturbances


def validate_disturbances(scenario: Scenario, need) -> None:
    """The `disturbances` entries: each kind's value checks, at most one entry per kind (pushes excepted), and what
    the robot and controller must be for the attach points an entry uses."""
    seen = {}
    for i, d in enumerate(scenario.disturbances):
        key, kind = f"disturbances[{i}]", registry.kind_of(d)
        kind.check(d, key, need)
        if not kind.REPEATABLE:
            need(kind.NAME not in seen, key, f"at most one {kind.NAME} entry (another is {seen.get(kind.NAME)})",
                 f"!{type(d).__name__}")
            seen[kind.NAME] = key
        acts = kind.acts_on(d)
        if "model" in acts:
            need(isinstance(scenario.robot, MujocoGo1), key, "a !MujocoGo1 robot (it changes the MuJoCo model)",
                 f"!{type(d).__name__} with !{type(scenario.robot).__name__}")
        if "observation" in acts:
            need(isinstance(scenario.controller, (DynaFlow, Expert)), key,
                 "a !DynaFlow or !Expert controller (it acts on the controller's input)",
                 f"!{type(d).__name__} with !{type(scenario.controller).__name__}")


def check_disturbance(d, key: str, need) -> None:
    """Value checks of one disturbance entry; `need(cond, key, expected, got)` raises."""
    registry.kind_of(d).check(d, key, need)


def parse_disturbance(raw, source: str, key: str):
    """One disturbance entry from raw YAML data (pydrake's yaml_load_data: a tag as `_tag`), schema- and
    value-checked like a scenario's entry; errors name `source` and `key`."""
    check(raw, Disturbance, key, source, scalars=DRAKE)
    entry = yaml_load_typed(schema=_DisturbanceEntry, data=_dump_entry(raw)).entry

    def need(cond: bool, k: str, expected: str, got) -> None:
        if not cond:
            raise UserInputError(f"{source}: {k}: expected {expected}, got {got!r}")

    check_disturbance(entry, key, need)
    return entry


def parse_entry_text(text: str, source: str):
    """One disturbance entry from its YAML text (e.g. a command-line option), checked as parse_disturbance checks it."""
    yaml_input.check_text(text, source)
    try:
        raw = yaml_load_data(text, private=True)
    except yaml.YAMLError as e:
        raise yaml_input.yaml_error(source, e, "expected one tagged entry, e.g. !Push {magnitude: 40}; ") from None
    return parse_disturbance(raw, source, "entry")


@dc.dataclass
class _DisturbanceEntry:
    entry: Disturbance = dc.field(default_factory=Push)


_resolve_field_types(_DisturbanceEntry, set())


def _dump_entry(raw) -> str:
    return yaml_dump({"entry": raw})
