"""The Monte Carlo spec: trials, seed, push distribution, disturbances, sweeps, grid and methods, from its own YAML file.

The spec lives beside the scenario, by default `<scenario dir>/montecarlo/<scenario stem>.yaml`; its
`disturbances` and `sweeps` hold scenario disturbance entries (YAML tags, as in a scenario's `disturbances:`).
Trial i's push and random_seed depend only on (seed, i), so every method, grid cell and sweep point sees the
same pushes and the same per-trial draws of the random entries.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import typing
from pathlib import Path

import numpy as np
import yaml

from dynaflow_drake import yaml_input
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.composition.scenario import check_disturbance, parse_disturbance, with_value
from dynaflow_drake.robot.config import GO1

METHODS = ("dynaflow", "sa")  # "sa": SA-Rollout (the planner's action channels executed by the plant)
HOLD_POSE = "hold_pose"  # the single "method" of a !HoldPose scenario (no planner, no grid)
_RANGES = {"magnitude": (0.0, 50.0), "direction_deg": (0.0, 360.0), "start_time": (1.0, 2.0), "duration": (0.1, 0.1)}
_KEYS = ("trials", "seed", "push", "disturbances", "sweeps", "grid", "methods")
_GRID = ("actions_per_plan", "flow_steps", "latency_ticks")


@dataclasses.dataclass(frozen=True)
class Push:
    """One drawn push (horizontal force on the trunk CoM)."""

    start_time: float
    duration: float
    magnitude: float
    direction_deg: float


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

    def draw_push(self, i: int) -> Push:
        """Push of trial i: a function of (seed, i) only."""
        rng = np.random.default_rng([self.seed, i])
        p = self.push
        return Push(start_time=float(rng.uniform(*p["start_time"])), duration=float(rng.uniform(*p["duration"])),
                    magnitude=float(rng.uniform(*p["magnitude"])), direction_deg=float(rng.uniform(*p["direction_deg"])))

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
    from pydrake.common.yaml import yaml_load_data

    path = Path(path)
    text = yaml_input.read_text(path, "Monte Carlo spec")
    yaml_input.check_text(text, str(path))
    try:
        raw = yaml_load_data(text, private=True)
    except yaml.YAMLError as e:
        raise yaml_input.yaml_error(str(path), e, "a tag (!Name) may only mark a disturbance entry's mapping; ") from None
    return parse_spec(raw if raw is not None else {}, str(path), horizon, need_methods, latency_ticks)


def parse_spec(raw, source: str, horizon: int = GO1.horizon, need_methods: bool = True, latency_ticks: int = 0) -> Spec:
    """Validate a spec mapping (see load_spec)."""
    def fail(key: str, msg: str):
        raise UserInputError(f"{source}: {key}: {msg}")

    if not isinstance(raw, dict) or "_tag" in raw:
        fail("spec", f"expected a mapping with keys {list(_KEYS)}")
    for key in raw:
        if key not in _KEYS and not str(key).startswith("_"):  # root `_` keys hold YAML anchors
            fail(str(key), f"unknown key (expected one of {list(_KEYS)})")
    trials = _integer(raw.get("trials", 1000), "trials", fail, 1)
    seed = _integer(raw.get("seed", 0), "seed", fail, 0)
    push = _push(raw.get("push") or {}, fail)
    grid = _mapping(raw.get("grid") or {}, "grid", fail, "{actions_per_plan: [...], flow_steps: [...], latency_ticks: [...]}")
    for key in grid:
        if key not in _GRID:
            fail(f"grid.{key}", f"unknown key (expected one of {list(_GRID)})")
    lat = None if "latency_ticks" not in grid else _int_list(grid["latency_ticks"], "grid.latency_ticks", fail, 0, None)
    apc = _int_list(grid.get("actions_per_plan", [5]), "grid.actions_per_plan", fail, 1, horizon - max(lat or (latency_ticks,)))
    fs = _int_list(grid.get("flow_steps", [1]), "grid.flow_steps", fail, 1, None)
    if lat is not None and max(lat) > min(apc):
        fail("grid.latency_ticks", f"expected values <= every actions_per_plan ({min(apc)}), got {list(lat)}")
    methods = _mapping(raw.get("methods") or {}, "methods", fail, "{method: checkpoint path}")
    for name, ck in methods.items():
        if name not in METHODS:
            fail(f"methods.{name}", f"unknown method (expected one of {list(METHODS)})")
        if not isinstance(ck, str) or not ck:
            fail(f"methods.{name}", f"expected a checkpoint path, got {ck!r}")
    if need_methods and not methods:
        fail("methods", f"expected at least one of {list(METHODS)} with a checkpoint path")
    disturbances = _entries(raw.get("disturbances") or [], source, fail)
    sweeps = _sweeps(raw.get("sweeps") or {}, source, fail)
    return Spec(trials, seed, push, apc, fs, dict(methods), lat, disturbances, sweeps)


def _mapping(v, key: str, fail, shape: str) -> dict:
    if not isinstance(v, dict) or "_tag" in v:
        fail(key, f"expected a mapping {shape}")
    return v


def _entries(v, source: str, fail) -> tuple:
    if not isinstance(v, list):
        fail("disturbances", "expected a list of disturbance entries (!SensorNoise {...}, ...)")
    return tuple(parse_disturbance(d, source, f"disturbances[{i}]") for i, d in enumerate(v))


def _sweeps(v, source: str, fail) -> tuple:
    """sweeps: {name: {disturbance: !Entry {...}, <field>: [values]}}: one numeric field swept per curve."""
    _mapping(v, "sweeps", fail, "{name: {disturbance: !Entry {...}, field: [values]}}")
    out = []
    for name, s in v.items():
        key = f"sweeps.{name}"
        if not isinstance(s, dict) or "_tag" in s or "disturbance" not in s or len(s) != 2:
            fail(key, "expected a mapping {disturbance: !Entry {...}, <field>: [values]} (one swept field)")
        if "=" in str(name) or not str(name):
            fail(key, "expected a name without '='")
        entry = parse_disturbance(s["disturbance"], source, f"{key}.disturbance")
        (field, values), = ((k, x) for k, x in s.items() if k != "disturbance")
        hints = typing.get_type_hints(type(entry))
        if field not in hints or field == "seed":
            fail(f"{key}.{field}", f"not a field of !{type(entry).__name__} (expected one of {sorted(set(hints) - {'seed'})})")
        if (not isinstance(values, list) or not values or len(set(values)) != len(values)
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in values)):
            fail(f"{key}.{field}", f"expected a non-empty list of distinct numbers, got {values!r}")
        t = hints[field]
        if int in (t, *typing.get_args(t)) and not all(float(x).is_integer() for x in values):
            fail(f"{key}.{field}", f"expected integers (ticks), got {values!r}")
        for x in values:
            def need(cond, k, expected, got, _x=x, _field=field):
                if not cond:
                    fail(k, f"expected {expected}, got {got!r} (with {_field} = {_x:g})")

            check_disturbance(with_value(entry, field, x), f"{key}.disturbance", need)
        out.append(Sweep(str(name), entry, str(field), tuple(float(x) for x in values)))
    return tuple(out)


def _integer(v, key: str, fail, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        fail(key, f"expected an integer >= {lo}, got {v!r}")
    return v


def _int_list(v, key: str, fail, lo: int, hi: int | None) -> tuple:
    if not isinstance(v, list) or not v:
        fail(key, f"expected a non-empty list of integers, got {v!r}")
    for x in v:
        if isinstance(x, bool) or not isinstance(x, int) or x < lo or (hi is not None and x > hi):
            fail(key, f"expected integers >= {lo}" + (f" and <= the horizon {hi}" if hi is not None else "") + f", got {x!r}")
    if len(set(v)) != len(v):
        fail(key, f"expected distinct values, got {v!r}")
    return tuple(v)


def _push(p, fail) -> dict:
    if not isinstance(p, dict) or "_tag" in p:
        fail("push", f"expected a mapping of [min, max] ranges for {list(_RANGES)}")
    out = {}
    for key in p:
        if key not in _RANGES:
            fail(f"push.{key}", f"unknown key (expected one of {list(_RANGES)})")
    for key, default in _RANGES.items():
        r = p.get(key, list(default))
        ok = (isinstance(r, list) and len(r) == 2 and all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                           and math.isfinite(x) for x in r) and r[0] <= r[1])
        if not ok or (key != "direction_deg" and r[0] < 0):
            fail(f"push.{key}", f"expected [min, max] with 0 <= min <= max, got {r!r}")
        out[key] = [float(r[0]), float(r[1])]
    return out
