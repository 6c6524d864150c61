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
from typing import Annotated

import yaml
from pydrake.common.yaml import yaml_dump, yaml_dump_typed, yaml_load_data, yaml_load_typed

from dynaflow_drake import yaml_input
from dynaflow_drake.config_schema import (DRAKE, NON_NEGATIVE, POSITIVE, SEED, Components, Range, check, describe, fail,
                                          hints, quote, strip_optional, union_options, violation)
from dynaflow_drake.control import command_feedback as cf
from dynaflow_drake.data.conditioning import GAITS, gait_id
from dynaflow_drake.flow.oscillation import MAX_GAIN, gain_table
from dynaflow_drake.disturbances import registry
from dynaflow_drake.disturbances.base import ANGLE, PUSH_N, SECONDS, TICKS, Uniform, bounds  # noqa: F401 (sc.PUSH_N, ...)
from dynaflow_drake.disturbances.push import Push
from dynaflow_drake.disturbances.registry import Disturbance
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import resolve_path
from dynaflow_drake.hardware.config import Go1Hardware  # the `!Go1Hardware` robot is the hardware station's config
from dynaflow_drake.robot import friction_compensation as fc
from dynaflow_drake.robot.friction_compensation import FrictionCompensation
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import COMMAND_ENVELOPE, GO1, Go1Config

FAILURE_CRITERIA = ("tracking", "push")  # -> Go1Config.fail_height_tracking / fail_height_push

# Value rules of the fields below (config_schema): finite always, and within what a Go1 can mean; the disturbance
# kinds' rules (SECONDS, TICKS, ANGLE, FACTOR, PUSH_N, NOISE, BIAS) are in disturbances.base.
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
    """The simulated Go1 (MuJoCo C plant). It starts at `keyframe`, or at `initial_state` if given. With
    `friction_compensation` its motors add a feed-forward torque against joint friction (the model's and a
    !JointFriction's; none by default). Relative paths: current directory first, then the repo root."""

    model: str = "models/go1/scene.xml"
    keyframe: str = "home"
    initial_state: typing.Optional[InitialState] = None
    observation: Observation = dc.field(default_factory=Observation)
    action_scale: str = "default"  # a name of robot.config.ACTION_SCALES; must be the planner checkpoint's
    friction_compensation: typing.Optional[FrictionCompensation] = None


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
class LegGains:
    """One gait's oscillation gains (flow.oscillation): front legs (FR, FL) and rear legs (RR, RL); 1: unchanged."""

    front: Annotated[float, Range(0.0, MAX_GAIN, open="lo")] = 1.0
    rear: Annotated[float, Range(0.0, MAX_GAIN, open="lo")] = 1.0


@dc.dataclass
class PlannerConfig:
    """Where the trained DynaFlow planner comes from (see flow.planner.load_planner)."""

    checkpoint: str = "models/checkpoints/dynaflow_go1"
    flow_steps: Annotated[int, Range(1, 64)] = 1
    fixed_noise_seed: typing.Optional[Annotated[int, SEED]] = None
    # {gait: {front: g, rear: g}}: each plan's actions scaled about their mean (flow.oscillation); {}: as sampled
    oscillation_gain: typing.Dict[str, LegGains] = dc.field(default_factory=dict)

    def gains(self) -> dict:
        """oscillation_gain as flow.oscillation takes it: {gait: {"front": g, "rear": g}}."""
        return {gait: dc.asdict(legs) for gait, legs in self.oscillation_gain.items()}

    def gain_key(self) -> tuple:
        """oscillation_gain, hashable: ((gait, (front, rear)), ...) sorted by gait."""
        return tuple(sorted((gait, (legs.front, legs.rear)) for gait, legs in self.oscillation_gain.items()))

    def key(self) -> tuple:
        """What a loaded planner depends on, hashable (a cache key)."""
        return self.checkpoint, self.flow_steps, self.fixed_noise_seed, self.gain_key()


@dc.dataclass
class CommandFeedback:
    """An integral outer loop on the planner's command (control.command_feedback), per axis [v_x, v_y, omega_z]:
    `gain` (1/s), the error `band` within which it integrates (m/s, rad/s) and the correction's `limit`; it acts
    while the commanded gait is one of `gaits`."""

    gain: Annotated[typing.List[float], Components(tuple((n, Range(0.0, 20.0, "1/s")) for n in ("v_x", "v_y", "omega_z")))] = \
        dc.field(default_factory=lambda: [1.0, 1.0, 1.0])
    band: Annotated[typing.List[float], Components(tuple((n, Range(0.0, 5.0)) for n in ("v_x", "v_y", "omega_z")))] = \
        dc.field(default_factory=lambda: [0.3, 0.3, 0.3])
    limit: Annotated[typing.List[float], Components(tuple((n, Range(0.0, 2.0)) for n in ("v_x", "v_y", "omega_z")))] = \
        dc.field(default_factory=lambda: [0.3, 0.3, 0.3])
    gaits: typing.List[str] = dc.field(default_factory=lambda: ["trot"])

    def gains(self) -> cf.Gains:
        """These numbers as the control core takes them (gait names as ids)."""
        return cf.Gains(tuple(self.gain), tuple(self.band), tuple(self.limit), tuple(map(gait_id, self.gaits)))


@dc.dataclass
class DynaFlow:
    """Receding-horizon control: every `actions_per_plan` control ticks (= `replan_period` s, which may be
    omitted) a plan is computed from the tick's `state_estimated`; it takes effect `latency_ticks` ticks
    later and executes its actions [latency_ticks, latency_ticks + actions_per_plan). A plan with a
    NaN/inf, or whose wall-clock planning time exceeds `max_latency_ms` (if set), is discarded.
    `ensemble_plans` > 1: each tick's action is the mean of the last that many plans' actions for that tick
    (temporal ensembling; 1: the newest plan alone). `command_feedback`: plans are conditioned on the command plus an
    integral of its tracking error (CommandFeedback; None: the command as scheduled)."""

    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    actions_per_plan: Annotated[int, Range(1)] = 5
    replan_period: typing.Optional[Annotated[float, Range(0.0, 60.0, "s", open="lo")]] = None
    latency_ticks: Annotated[int, NON_NEGATIVE] = 0
    max_latency_ms: typing.Optional[Annotated[float, POSITIVE]] = None
    ensemble_plans: Annotated[int, Range(1)] = 1
    command_feedback: typing.Optional[CommandFeedback] = None

    def feedback_gains(self) -> typing.Optional[cf.Gains]:
        """The command feedback as the control core takes it (None: no feedback)."""
        return None if self.command_feedback is None else self.command_feedback.gains()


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

    start_time: Annotated[float, SECONDS] = 0.0
    gait: str = "trot"
    velocity: Annotated[typing.List[float], VELOCITY_COMMAND] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    ramp_time: Annotated[float, SECONDS] = 0.0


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


def friction_compensation(robot) -> fc.Compensation | None:
    """The motors' friction compensation of a scenario's robot (None: none, or a robot without it)."""
    comp = getattr(robot, "friction_compensation", None)
    return None if comp is None else comp.compensation()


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
    if getattr(scenario.robot, "friction_compensation", None) is not None:
        scenario.robot.friction_compensation.check(f"{source}: robot.friction_compensation")
    if isinstance(scenario.robot, (MujocoGo1, DrakeGo1)):
        init = scenario.robot.initial_state
        if init is not None:
            need(bool(init.dataset), "robot.initial_state.dataset", "a dataset file (.npz or chunk folder)", init.dataset)
        for group in scenario.robot.observation.noise_std:
            need(group in S.GROUPS, f"robot.observation.noise_std.{quote(group)}", f"a state group in {sorted(S.GROUPS)}", group)
    else:
        need(not scenario.disturbances, "disturbances", "an empty list with a hardware robot (pushes need !MujocoGo1)",
             f"{len(scenario.disturbances)} entries")
    _validate_controller(scenario.controller, need, cfg, source)
    need(len(scenario.commands) > 0, "commands", "at least one segment", [])

    last = -math.inf
    for i, seg in enumerate(scenario.commands):
        key = f"commands[{i}]"
        need(seg.gait in GAITS, f"{key}.gait", f"one of {list(GAITS)}", seg.gait)
        need(seg.start_time > last, f"{key}.start_time", "strictly increasing start times", seg.start_time)
        last = seg.start_time
    need(scenario.commands[0].start_time <= 0, "commands[0].start_time", "0 (the first segment starts the run)", scenario.commands[0].start_time)
    validate_disturbances(scenario, need)


def _validate_controller(c, need, cfg: Go1Config, source: str) -> None:
    if isinstance(c, HoldPose):
        return
    if isinstance(c, Expert):
        need(bool(c.policy), "controller.policy", "an expert policy file or folder", c.policy)
        return
    gain_table(c.planner.gains(), f"{source}: controller.planner.oscillation_gain")
    if isinstance(c, DynaFlow):
        if c.replan_period is not None:
            need(math.isclose(c.replan_period / cfg.control_dt, c.actions_per_plan), "controller.replan_period",
                 f"actions_per_plan * control_dt = {c.actions_per_plan * cfg.control_dt:g} s (or omit it)", c.replan_period)
        need(c.latency_ticks <= c.actions_per_plan, "controller.latency_ticks", "between 0 and actions_per_plan", c.latency_ticks)
        need(c.latency_ticks + c.actions_per_plan <= cfg.horizon, "controller.actions_per_plan",
             f"latency_ticks + actions_per_plan <= horizon ({cfg.horizon})", c.actions_per_plan)
        need(1 <= c.ensemble_plans <= cfg.horizon, "controller.ensemble_plans", f"between 1 and the horizon ({cfg.horizon})",
             c.ensemble_plans)
        if c.command_feedback is not None:
            gaits = c.command_feedback.gaits
            need(len(gaits) > 0 and set(gaits) <= set(GAITS), "controller.command_feedback.gaits",
                 f"a non-empty list of {list(GAITS)}", gaits)
    else:
        if c.actions_per_segment is not None:
            need(1 <= c.actions_per_segment <= cfg.horizon, "controller.actions_per_segment", f"between 1 and the horizon ({cfg.horizon})", c.actions_per_segment)
        if c.path_keeping is not None:
            c.path_keeping.check(need, "controller.path_keeping")


# ------------------------------------------------------------------------------ disturbances


def validate_disturbances(scenario: Scenario, need) -> None:
    """The `disturbances` entries: each kind's value checks, at most one entry per kind (pushes excepted), and what
    the robot and controller must be for the attach points an entry uses."""
    seen = {}
    for i, d in enumerate(scenario.disturbances):
        key, kind = f"disturbances[{i}]", registry.kind_of(d)
        check_disturbance(d, key, need)
        if kind.NAME == "push":
            lo, hi = bounds(d.start_time)
            if isinstance(d.start_time, Uniform):
                need(hi <= scenario.duration, f"{key}.start_time",
                     f"a range within the scenario (duration {scenario.duration:g} s): a later push is never applied",
                     f"!Uniform {{min: {lo}, max: {hi}}}")
            else:
                need(lo < scenario.duration, f"{key}.start_time",
                     f"a time before the scenario's end (duration {scenario.duration:g} s): a later push is never applied",
                     d.start_time)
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
    """Value checks of one disturbance entry (its fields' rules: finite numbers, seeds; then the kind's ranges and
    sizes); `need(cond, key, expected, got)` raises."""
    bad = violation(d, key)
    if bad:
        need(False, *bad)
    registry.kind_of(d).check(d, key, need)


def parse_disturbance(raw, source: str, key: str):
    """One disturbance entry from raw YAML data (pydrake's yaml_load_data: a tag as `_tag`), schema- and
    value-checked like a scenario's entry; errors name `source` and `key`."""
    check(raw, Disturbance, key, source, scalars=DRAKE)
    entry = yaml_load_typed(schema=_DisturbanceEntry, data=_dump_entry(raw)).entry
    check_disturbance(entry, key, _needs(source))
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
