"""Typed scenario schema (dataclasses) loaded with pydrake's yaml_load_typed, with overrides.

A scenario file is one YAML mapping of `Scenario` fields. Variant fields are chosen by YAML tag:
`robot: !MujocoGo1 {...}` (later `!Go1Hardware {...}`), `controller: !DynaFlow {...}` /
`!OpenLoopChain {...}` / `!HoldPose {}`, `disturbances: [!Push {...}, !RandomPush {...}]`.
Before Drake builds the objects, the raw YAML is checked against the schema here so that every
mistake (unknown key, wrong type, unknown tag) is one line naming the file and the key path.
YAML is parsed with Drake's SafeLoader-based loader: no tag ever constructs a Python object.
"""

import dataclasses as dc
import math
import typing
from pathlib import Path

import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_data, yaml_load_typed

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import GO1, REPO_ROOT, Go1Config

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


try:  # Integration point for the hardware station: its config dataclass is the `!Go1Hardware` robot.
    from dynaflow_drake.hardware.config import Go1Hardware
    HARDWARE_AVAILABLE = True
except ImportError:
    HARDWARE_AVAILABLE = False

    @dc.dataclass
    class Go1Hardware:
        """Placeholder while dynaflow_drake.hardware is not installed: selecting it is an error."""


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
    NaN/inf, or whose wall-clock planning time exceeds `max_latency_ms` (if set), is discarded."""

    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    actions_per_plan: int = 5
    replan_period: typing.Optional[float] = None
    latency_ticks: int = 0
    max_latency_ms: typing.Optional[float] = None


@dc.dataclass
class OpenLoopChain:
    """Open loop: `num_actions` actions built before the run by chaining plans (each segment starts at the
    previous segment's last planned state; `actions_per_segment` defaults to the planner horizon), then
    played with no replanning."""

    planner: PlannerConfig = dc.field(default_factory=PlannerConfig)
    num_actions: int = 450
    actions_per_segment: typing.Optional[int] = None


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
class Push:
    """A horizontal force of `magnitude` N on the trunk CoM, direction in the world xy plane (0 deg = +x,
    90 deg = +y), applied on the control ticks in [start_time, start_time + duration)."""

    start_time: float = 1.0
    duration: float = 0.1
    magnitude: float = 50.0
    direction_deg: float = 90.0


@dc.dataclass
class RandomPush:
    """A Push whose values are drawn uniformly from [min, max] ranges. `seed` None: derived from the
    scenario's random_seed and the entry's index, so a trial is reproducible from random_seed alone."""

    magnitude: typing.List[float] = dc.field(default_factory=lambda: [0.0, 50.0])
    direction_deg: typing.List[float] = dc.field(default_factory=lambda: [0.0, 360.0])
    start_time: typing.List[float] = dc.field(default_factory=lambda: [1.0, 2.0])
    duration: typing.List[float] = dc.field(default_factory=lambda: [0.1, 0.1])
    seed: typing.Optional[int] = None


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
    robot: typing.Union[MujocoGo1, Go1Hardware] = dc.field(default_factory=MujocoGo1)
    controller: typing.Union[DynaFlow, OpenLoopChain, HoldPose] = dc.field(default_factory=DynaFlow)
    commands: typing.List[CommandSegment] = dc.field(default_factory=lambda: [CommandSegment()])
    disturbances: typing.List[typing.Union[Push, RandomPush]] = dc.field(default_factory=list)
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
        try:
            text = path.read_text()
        except OSError as e:
            raise UserInputError(f"{path}: cannot read the scenario file ({e.strerror})") from None
        scenario = _load_layer(text, str(path), scenario, require_content=True)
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
        ftype = _hints(schema)[name]
        obj = getattr(obj, name)
        last = depth == len(parts) - 1
        tag = f" !{type(obj).__name__}" if _union_options(ftype) and not last else ""
        lines.append("  " * depth + f"{name}:{tag}" + (f" {value}" if last else ""))
        schema = type(obj) if _union_options(ftype) else _strip_optional(ftype)
        if obj is None and dc.is_dataclass(schema):  # an unset optional section, e.g. corridor
            obj = schema()
        if not last and not dc.is_dataclass(schema):
            raise UserInputError(f"--set {item}: {'.'.join(parts[:depth + 1])} is not a mapping of fields")
    return "\n".join(lines) + "\n"


def _load_layer(text: str, source: str, defaults: Scenario, require_content: bool) -> Scenario:
    try:
        raw = yaml_load_data(text)
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        if isinstance(e, yaml.constructor.ConstructorError):  # Drake's loader reads every tag as a variant
            problem = f"a tag (!Name) must mark a mapping of fields, as in !Push {{...}}; {problem}"
        raise UserInputError(f"{source}: invalid YAML{where}: {problem}") from None
    if raw is None:
        if require_content:
            raise UserInputError(f"{source}: expected a mapping of scenario fields, got an empty document")
        return defaults
    if not isinstance(raw, dict) or "_tag" in raw:
        raise UserInputError(f"{source}: expected a mapping of scenario fields at the top level, got {_describe(raw)}")
    _check(raw, Scenario, "", source)
    try:
        return yaml_load_typed(schema=Scenario, data=text, defaults=defaults)
    except (RuntimeError, ValueError, TypeError) as e:  # a case the schema check above did not foresee
        raise UserInputError(f"{source}: {str(e).splitlines()[0]}") from None


# ------------------------------------------------------------------------------ schema checking


def _hints(cls) -> dict:
    return typing.get_type_hints(cls)


def _union_options(t) -> tuple:
    """The alternatives of a tagged variant type (a Union of dataclasses), else ()."""
    if typing.get_origin(t) is typing.Union:
        args = tuple(a for a in typing.get_args(t) if a is not type(None))
        if len(args) > 1 or type(None) not in typing.get_args(t):
            return args
    return ()


def _strip_optional(t):
    if typing.get_origin(t) is typing.Union and type(None) in typing.get_args(t):
        args = tuple(a for a in typing.get_args(t) if a is not type(None))
        return args[0] if len(args) == 1 else typing.Union[args]
    return t


def _describe(v) -> str:
    if isinstance(v, dict):
        return f"a tagged mapping !{v['_tag'].lstrip('!')}" if "_tag" in v else "a mapping"
    if isinstance(v, list):
        return "a list"
    return f"{v!r}"


def _fail(source: str, path: str, msg: str):
    raise UserInputError(f"{source}: {path or 'scenario'}: {msg}")


def _check(v, t, path: str, source: str) -> None:
    """Raise UserInputError naming `path` unless the raw YAML value v fits the schema type t."""
    if typing.get_origin(t) is typing.Union and type(None) in typing.get_args(t):
        if v is None:
            return
        t = _strip_optional(t)
    options = _union_options(t)
    if options:
        tag = v.get("_tag") if isinstance(v, dict) else None
        names = [o.__name__ for o in options]
        if tag is None:
            if not isinstance(v, dict):
                _fail(source, path, f"expected one of !{', !'.join(names)} {{...}}, got {_describe(v)}")
            chosen = options[0]
        else:
            matches = [o for o in options if o.__name__ == tag.lstrip("!")]
            if not matches:
                _fail(source, path, f"unknown tag {tag} (expected one of !{', !'.join(names)})")
            chosen = matches[0]
        _check({k: x for k, x in v.items() if k != "_tag"}, chosen, path, source)
        return
    if dc.is_dataclass(t):
        if not isinstance(v, dict):
            _fail(source, path, f"expected a mapping of {t.__name__} fields, got {_describe(v)}")
        if "_tag" in v:
            _fail(source, path, f"unexpected tag {v['_tag']} (this field is a plain {t.__name__} mapping)")
        hints = _hints(t)
        for key, x in v.items():
            sub = f"{path}.{key}" if path else str(key)
            if path == "" and str(key).startswith("_"):
                continue  # root-level private keys hold YAML anchors (Drake's convention)
            if key not in hints:
                known = ", ".join(sorted(hints)) or "none"
                _fail(source, sub, f"unknown key (expected one of: {known})")
            _check(x, hints[key], sub, source)
        return
    origin = typing.get_origin(t)
    if origin in (list, typing.List):
        if not isinstance(v, list):
            _fail(source, path, f"expected a list, got {_describe(v)}")
        (item_type,) = typing.get_args(t)
        for i, x in enumerate(v):
            _check(x, item_type, f"{path}[{i}]", source)
        return
    if origin in (dict, typing.Dict, typing.Mapping):
        if not isinstance(v, dict) or "_tag" in v:
            _fail(source, path, f"expected a mapping, got {_describe(v)}")
        _, value_type = typing.get_args(t)
        for key, x in v.items():
            _check(x, value_type, f"{path}.{key}", source)
        return
    _check_scalar(v, t, path, source)


def _check_scalar(v, t, path: str, source: str) -> None:
    ok = False
    if t is bool:
        ok = isinstance(v, bool) or v in ("true", "false")
    elif t is int:
        ok = (isinstance(v, int) and not isinstance(v, bool)) or (isinstance(v, float) and v.is_integer())
        if isinstance(v, str):
            ok = _parses(int, v)
    elif t is float:
        ok = (isinstance(v, (int, float)) and not isinstance(v, bool)) or (isinstance(v, str) and _parses(float, v))
    elif t is str:
        ok = isinstance(v, str)
    if not ok:
        _fail(source, path, f"expected {t.__name__}, got {_describe(v)}")


def _parses(kind, text: str) -> bool:
    try:
        kind(text)
    except ValueError:
        return False
    return True


# --------------------------------------------------------------------------- semantic checks


def resolve_path(value: str, key: str, what: str) -> Path:
    """An existing file or folder: absolute, or relative to the current directory, then the repo root."""
    p = Path(value).expanduser()
    candidates = [p] if p.is_absolute() else [Path.cwd() / p, REPO_ROOT / p]
    for c in candidates:
        if c.exists():
            return c.resolve()
    tried = " or ".join(str(c) for c in candidates)
    raise UserInputError(f"{key}: {what} not found: {value} (looked for {tried})")


def robot_config(scenario: Scenario) -> Go1Config:
    """The Go1Config of the scenario's robot (model file and keyframe from the scenario)."""
    robot = scenario.robot
    if isinstance(robot, MujocoGo1):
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
    if isinstance(scenario.robot, Go1Hardware) and not HARDWARE_AVAILABLE:
        raise UserInputError(f"{source}: robot: !Go1Hardware needs the hardware station (dynaflow_drake.hardware), which is not installed")
    if isinstance(scenario.robot, MujocoGo1):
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
    from dynaflow_drake.data.conditioning import GAITS

    last = -math.inf
    for i, seg in enumerate(scenario.commands):
        key = f"commands[{i}]"
        need(seg.gait in GAITS, f"{key}.gait", f"one of {list(GAITS)}", seg.gait)
        need(len(seg.velocity) == 3, f"{key}.velocity", "3 values [v_x, v_y, omega_z]", seg.velocity)
        need(seg.ramp_time >= 0, f"{key}.ramp_time", ">= 0", seg.ramp_time)
        need(seg.start_time > last, f"{key}.start_time", "strictly increasing start times", seg.start_time)
        last = seg.start_time
    need(scenario.commands[0].start_time <= 0, "commands[0].start_time", "0 (the first segment starts the run)", scenario.commands[0].start_time)
    for i, d in enumerate(scenario.disturbances):
        key = f"disturbances[{i}]"
        if isinstance(d, Push):
            need(d.duration > 0 and d.magnitude >= 0, key, "duration > 0 and magnitude >= 0", f"duration={d.duration}, magnitude={d.magnitude}")
        else:
            for name in ("magnitude", "direction_deg", "start_time", "duration"):
                r = getattr(d, name)
                need(len(r) == 2 and r[0] <= r[1], f"{key}.{name}", "a range [min, max] with min <= max", r)
            need(d.duration[0] > 0 and d.magnitude[0] >= 0, key, "duration > 0 and magnitude >= 0", f"duration={d.duration}, magnitude={d.magnitude}")
    if scenario.corridor is not None:
        need(scenario.corridor.length > 0 and scenario.corridor.width > 0, "corridor", "positive length and width",
             f"length={scenario.corridor.length}, width={scenario.corridor.width}")
    vis = scenario.visualization
    if vis.publish_period is not None:
        need(vis.publish_period > 0, "visualization.publish_period", "> 0 seconds", vis.publish_period)


def _validate_controller(c, need, cfg: Go1Config) -> None:
    if isinstance(c, HoldPose):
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
        if c.max_latency_ms is not None:
            need(c.max_latency_ms > 0, "controller.max_latency_ms", "> 0 (or null for no deadline)", c.max_latency_ms)
    else:
        need(c.num_actions >= 1, "controller.num_actions", ">= 1", c.num_actions)
        if c.actions_per_segment is not None:
            need(1 <= c.actions_per_segment <= cfg.horizon, "controller.actions_per_segment", f"between 1 and the horizon ({cfg.horizon})", c.actions_per_segment)
