"""The Monte Carlo spec: trials, seed, push distribution, disturbances, sweeps, grid and methods, from its own YAML file.

The spec lives beside the scenario, by default `<scenario dir>/montecarlo/<scenario stem>.yaml`; its
`disturbances` and `sweeps` hold scenario disturbance entries (YAML tags, as in a scenario's `disturbances:`).
Trial i's push and random_seed depend only on (seed, i), so every method, grid cell and sweep point sees the
same pushes and the same per-trial draws of the random entries.
"""

from __future__ import annotations

import dataclasses
import itertools
import typing
from pathlib import Path
from typing import Annotated, Any, Dict, List, Optional

import numpy as np
import yaml
from pydrake.common.yaml import yaml_load_data

from dynaflow_drake import yaml_input
from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.config_schema import PLAIN, SEED, AtLeast, Range, check, describe, quote
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import GO1
from dynaflow_drake.disturbances import push as push_kind
from dynaflow_drake.disturbances.base import Uniform, numeric_fields, with_value

METHODS = ("dynaflow", "sa")  # "sa": SA-Rollout (the planner's action channels executed by the plant)
HOLD_POSE = "hold_pose"  # the single "method" of a !HoldPose scenario (no planner, no grid)


# ------------------------------------------------------------------------- the file's schema


@dataclasses.dataclass
class PushRanges:
    """`push:`: each value of trial i's push drawn uniformly from its [min, max] range."""

    magnitude: List[Annotated[float, sc.PUSH_N]] = dataclasses.field(default_factory=lambda: [0.0, 50.0])
    direction_deg: List[Annotated[float, sc.ANGLE]] = dataclasses.field(default_factory=lambda: [0.0, 360.0])
    start_time: List[Annotated[float, sc.SECONDS]] = dataclasses.field(default_factory=lambda: [1.0, 2.0])
    duration: List[Annotated[float, sc.SECONDS]] = dataclasses.field(default_factory=lambda: [0.1, 0.1])


@dataclasses.dataclass
class Grid:
    """`grid:`: every combination is one cell (latency_ticks None: the scenario's)."""

    actions_per_plan: Annotated[List[int], AtLeast(1)] = dataclasses.field(default_factory=lambda: [5])
    flow_steps: Annotated[List[Annotated[int, Range(1, 64)]], AtLeast(1)] = dataclasses.field(default_factory=lambda: [1])
    latency_ticks: Optional[Annotated[List[int], AtLeast(1)]] = None


@dataclasses.dataclass
class SpecFile:
    """A spec file's keys. `disturbances` and each sweep's `disturbance` are scenario entries (their own schema,
    read like a scenario's); a sweep is {disturbance: !Entry {...}, <field>: [values]}."""

    trials: Annotated[int, AtLeast(1)] = 1000
    seed: Annotated[int, SEED] = 0
    push: Optional[PushRanges] = None
    disturbances: Optional[List[Any]] = None
    sweeps: Optional[Dict[str, Dict[str, Any]]] = None
    grid: Optional[Grid] = None
    methods: Optional[Dict[str, str]] = None


_SECTIONS = ("push", "disturbances", "sweeps", "grid", "methods")  # an empty one (~, [], {}) means the default


@dataclasses.dataclass(frozen=True)
class Config:
    """One (method, cell): the checkpoint (None for hold_pose) and the receding-horizon settings
    (latency_ticks None: the scenario's)."""

    method: str
    checkpoint: str | None
    actions_per_plan: int | None
    flow_steps: int | None
    latency_ticks: int | None = None

    @property
    def cell(self) -> str:
        """The grid cell's label, e.g. 'apc=5,fs=1' or 'apc=5,fs=1,lat=1' ('-' without a grid)."""
        if self.actions_per_plan is None:
            return "-"
        return f"apc={self.actions_per_plan},fs={self.flow_steps}" + ("" if self.latency_ticks is None else f",lat={self.latency_ticks}")


@dataclasses.dataclass(frozen=True)
class Sweep:
    """One survival curve: `entry` (a scenario disturbance) with `field` set to each of `values` in turn."""

    name: str
    entry: object
    field: str
    values: tuple


@dataclasses.dataclass(frozen=True)
class Point:
    """A point of a sweep: its disturbance entry (None: the spec has no sweeps)."""

    sweep: str | None = None
    value: float | None = None
    entry: object = None

    @property
    def label(self) -> str:
        return "-" if self.sweep is None else f"{self.sweep}={self.value:g}"


@dataclasses.dataclass(frozen=True)
class Spec:
    """A validated Monte Carlo spec."""

    trials: int
    seed: int
    push: dict
    actions_per_plan: tuple
    flow_steps: tuple
    methods: dict
    latency_ticks: tuple | None = None
    disturbances: tuple = ()
    sweeps: tuple = ()

    def draw_push(self, i: int) -> push_kind.Push:
        """Push of trial i (drawn as !Push draws its !Uniform values): a function of (seed, i) only."""
        ranges = push_kind.Push(**{k: Uniform(*r) for k, r in self.push.items()})
        return push_kind.draw(ranges, np.random.default_rng([self.seed, i]))

    def trial_seed(self, i: int) -> int:
        """The scenario random_seed of trial i (planner noise keys, random entries): a function of (seed, i) only."""
        return int(np.random.SeedSequence([self.seed, i]).generate_state(1)[0] & 0x7FFFFFFF)

    def configs(self, hold_pose: bool) -> list[Config]:
        """Methods x grid cells (one hold_pose config for a !HoldPose scenario)."""
        if hold_pose:
            return [Config(HOLD_POSE, None, None, None)]
        lat = self.latency_ticks or (None,)
        return [Config(m, ck, a, f, t) for m, ck in self.methods.items()
                for a, f, t in itertools.product(self.actions_per_plan, self.flow_steps, lat)]

    def points(self) -> list[Point]:
        """Every sweep's points in order ([Point()] without sweeps)."""
        if not self.sweeps:
            return [Point()]
        return [Point(s.name, v, with_value(s.entry, s.field, v)) for s in self.sweeps for v in s.values]

    def fingerprint(self) -> dict:
        """What results.jsonl depends on (not trials: a rerun may add trials)."""
        out = {"seed": self.seed, "push": self.push}
        if self.disturbances:
            out["disturbances"] = [_entry_json(d) for d in self.disturbances]
        if self.sweeps:
            out["sweeps"] = [{"name": s.name, "entry": _entry_json(s.entry), "field": s.field, "values": list(s.values)}
                             for s in self.sweeps]
        return out


def _entry_json(d) -> dict:
    return {"tag": type(d).__name__, **dataclasses.asdict(d)}


def default_spec_path(scenario_path: Path) -> Path:
    """Where the spec of a scenario lives unless --spec is given."""
    return scenario_path.parent / "montecarlo" / scenario_path.name


def load_spec(path: Path, horizon: int = GO1.horizon, need_methods: bool = True, latency_ticks: int = 0) -> Spec:
    """Read and validate a spec file (YAML tags only on disturbance entries); every problem is one
    UserInputError line naming the file and key. latency_ticks: the scenario's (bounds actions_per_plan)."""
    path = Path(path)
    text = yaml_input.read_text(path, "Monte Carlo spec")
    yaml_input.check_text(text, str(path))
    try:
        raw = yaml_load_data(text, private=True)
    except yaml.YAMLError as e:
        raise yaml_input.yaml_error(str(path), e, "a tag (!Name) may only mark a disturbance entry's mapping; ") from None
    return parse_spec(raw if raw is not None else {}, str(path), horizon, need_methods, latency_ticks)


def parse_spec(raw, source: str, horizon: int = GO1.horizon, need_methods: bool = True, latency_ticks: int = 0) -> Spec:
    """Validate a spec mapping (see load_spec): its types against SpecFile, then the values."""
    def fail(key: str, msg: str):
        raise UserInputError(f"{source}: {key}: {msg}")

    if isinstance(raw, dict):
        raw = {k: None if k in _SECTIONS and not v else v for k, v in raw.items()}
    check(raw, SpecFile, "", source, scalars=PLAIN)
    f = SpecFile(**{k: v for k, v in raw.items() if not str(k).startswith("_")})  # root `_` keys hold YAML anchors
    push = {k: [float(x) for x in r] for k, r in dataclasses.asdict(PushRanges(**(f.push or {}))).items()}
    for key, r in push.items():
        if len(r) != 2 or r[0] > r[1]:
            fail(f"push.{key}", f"expected [min, max] with min <= max, got {describe(r)}")
    grid = Grid(**(f.grid or {}))
    lat = None if grid.latency_ticks is None else _int_list(grid.latency_ticks, "grid.latency_ticks", fail, 0, None)
    apc = _int_list(grid.actions_per_plan, "grid.actions_per_plan", fail, 1, horizon - max(lat or (latency_ticks,)))
    fs = _int_list(grid.flow_steps, "grid.flow_steps", fail, 1, None)
    if lat is not None and max(lat) > min(apc):
        fail("grid.latency_ticks", f"expected values <= every actions_per_plan ({min(apc)}), got {list(lat)}")
    methods = f.methods or {}
    for name, ck in methods.items():
        if name not in METHODS:
            fail(f"methods.{quote(name)}", f"unknown method (expected one of {list(METHODS)})")
        if not ck:
            fail(f"methods.{quote(name)}", f"expected a checkpoint path, got {describe(ck)}")
    if need_methods and not methods:
        fail("methods", f"expected at least one of {list(METHODS)} with a checkpoint path")
    disturbances = tuple(sc.parse_disturbance(d, source, f"disturbances[{i}]") for i, d in enumerate(f.disturbances or ()))
    sweeps = _sweeps(f.sweeps or {}, source, fail)
    return Spec(f.trials, f.seed, push, apc, fs, dict(methods), lat, disturbances, sweeps)


def _sweeps(v: dict, source: str, fail) -> tuple:
    """sweeps: {name: {disturbance: !Entry {...}, <field>: [values]}}: one numeric field swept per curve."""
    out = []
    for name, s in v.items():
        key = f"sweeps.{quote(name)}"
        if "disturbance" not in s or len(s) != 2:
            fail(key, "expected a mapping {disturbance: !Entry {...}, <field>: [values]} (one swept field)")
        if "=" in str(name) or not str(name):
            fail(key, "expected a name without '='")
        entry = sc.parse_disturbance(s["disturbance"], source, f"{key}.disturbance")
        (field, values), = ((k, x) for k, x in s.items() if k != "disturbance")
        hints = numeric_fields(type(entry))
        if field not in hints:
            fail(f"{key}.{field}", f"not a numeric field of !{type(entry).__name__} (expected one of {sorted(hints)})")
        check(values, Annotated[List[float], AtLeast(1)], f"{key}.{field}", source, scalars=PLAIN)
        if len(set(values)) != len(values):
            fail(f"{key}.{field}", f"expected distinct numbers, got {describe(values)}")
        t = hints[field]
        if int in (t, *typing.get_args(t)) and not all(float(x).is_integer() for x in values):
            fail(f"{key}.{field}", f"expected integers (ticks), got {describe(values)}")
        for x in values:
            def need(cond, k, expected, got, _x=x, _field=field):
                if not cond:
                    fail(k, f"expected {expected}, got {describe(got)} (with {_field} = {_x:g})")

            sc.check_disturbance(with_value(entry, field, x), f"{key}.disturbance", need)
        out.append(Sweep(str(name), entry, str(field), tuple(float(x) for x in values)))
    return tuple(out)


def _int_list(v: list, key: str, fail, lo: int, hi: int | None) -> tuple:
    """The values of a (type-checked, non-empty) list of integers, each in [lo, hi] and distinct."""
    for x in v:
        if x < lo or (hi is not None and x > hi):
            fail(key, f"expected integers >= {lo}" + (f" and <= the horizon {hi}" if hi is not None else "") + f", got {describe(x)}")
    if len(set(v)) != len(v):
        fail(key, f"expected distinct values, got {describe(v)}")
    return tuple(v)
