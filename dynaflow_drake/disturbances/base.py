"""What every disturbance kind shares: `!Uniform {min, max}` values, their draw, and value checks.

A field that may vary from run to run holds a number or `!Uniform {min, max}` (pydrake.common.schema's name
for the same idea). A kind's draw() draws every such field in a fixed order, a number x as the range [x, x]
(exactly x), so an entry's draws do not depend on which of its fields are fixed.
"""

from __future__ import annotations

import dataclasses as dc
import math
import typing

import numpy as np

from dynaflow_drake.config_schema import SEED, Range

# Value rules of the kinds' fields (config_schema.Range): finite always, and within what a Go1 can mean.
SECONDS = Range(0.0, 3600.0, "s")  # times within a run (an hour at most)
TICKS = Range(0, 1000)  # control ticks of delay (20 s)
ANGLE = Range(-360.0, 360.0, "deg")
FACTOR = Range(0.0, 10.0)  # motor strength and torque-limit factors
PUSH_N = Range(0.0, 1000.0, "N")  # a 1000 N push for 0.1 s gives the 12 kg trunk 8 m/s
NOISE = {"joint_position": Range(0.0, math.pi, "rad"), "joint_velocity": Range(0.0, 50.0, "rad/s"),
         "gyro": Range(0.0, 50.0, "rad/s"), "orientation": Range(0.0, math.pi, "rad"),
         "base_velocity": Range(0.0, 10.0, "m/s")}  # per sensor noise channel: stds and |bias|
BIAS = {ch: Range(-r.hi, r.hi, r.unit) for ch, r in NOISE.items()}
Seed = typing.Optional[typing.Annotated[int, SEED]]  # an entry's own seed (None: from the scenario's random_seed)

NOISE_STREAM, LINK_STREAM, ENTRY_STREAM = 2, 3, 1  # per-tick draw streams; an entry's own draw uses ENTRY_STREAM


@dc.dataclass
class Uniform:
    """A value drawn uniformly from [min, max] once per run (integers: both ends included)."""

    min: float = 0.0
    max: float = 0.0


Number = typing.Union[float, Uniform]
Integer = typing.Union[int, Uniform]
PerJoint = typing.Union[typing.List[float], Uniform]  # 1 or 12 numbers, or one range drawn per joint


def bounds(v) -> tuple[float, float]:
    """(min, max) of a number or Uniform."""
    return (v.min, v.max) if isinstance(v, Uniform) else (v, v)


def draw_float(rng: np.random.Generator, v, size: int | None = None):
    """A number or Uniform drawn (a number x as the range [x, x]); `size`: that many draws."""
    lo, hi = bounds(v)
    return float(rng.uniform(lo, hi)) if size is None else [float(x) for x in rng.uniform(lo, hi, size)]


def draw_int(rng: np.random.Generator, v) -> int:
    """An integer or integer Uniform drawn, both ends included."""
    lo, hi = bounds(v)
    return int(rng.integers(int(lo), int(hi), endpoint=True))


def draw_per_joint(rng: np.random.Generator, v, n: int = 12) -> list[float]:
    """n values: a range drawn per component, fixed values broadcast (and drawn as [x, x])."""
    lo, hi = bounds(v) if isinstance(v, Uniform) else (np.broadcast_to(np.asarray(v, float), n),) * 2
    return [float(x) for x in rng.uniform(lo, hi, n)]


def check_number(d, name: str, key: str, need, lo: float = -math.inf, hi: float = math.inf, integer: bool = False,
                 positive: bool = False, rule: Range | None = None) -> None:
    """A field holding a number or Uniform within [lo, hi] (positive: > lo; `rule`: a Range giving them), finite,
    integer-valued if asked."""
    check_value(getattr(d, name), f"{key}.{name}", need, lo, hi, integer, positive, rule)


def check_value(v, key: str, need, lo: float = -math.inf, hi: float = math.inf, integer: bool = False,
                positive: bool = False, rule: Range | None = None) -> None:
    """A number or Uniform within [lo, hi] (positive: > lo; `rule`: a Range giving them), finite, integer-valued if
    asked; `key` names it."""
    if rule is not None:
        lo, hi, positive = rule.lo, rule.hi, rule.open in ("lo", "both")
    a, b = bounds(v)
    ok = all(math.isfinite(x) and lo <= x <= hi and (not positive or x > lo) for x in (a, b)) and a <= b
    if integer:
        ok = ok and all(float(x).is_integer() for x in (a, b))
    what = "an integer" if integer else "a number"
    rule = f"{'>' if positive else '>='} {lo:g}" + ("" if hi == math.inf else f" and <= {hi:g}")
    shown = f"!Uniform {{min: {a}, max: {b}}}" if isinstance(v, Uniform) else v
    need(ok, key, f"{what} or !Uniform {{min, max}} with min <= max, each {rule}", shown)


def check_per_joint(d, name: str, key: str, need, n: int, lo: float = -math.inf, may_be_empty: bool = False,
                    hi: float = math.inf) -> None:
    """A field holding 1 or n numbers (or none, if allowed), or one Uniform for every component, each in [lo, hi]."""
    v = getattr(d, name)
    if isinstance(v, Uniform):
        check_number(d, name, key, need, lo, hi)
        return
    sizes = (0, 1, n) if may_be_empty else (1, n)
    rule = str(Range(lo, hi)) if lo > -math.inf or hi < math.inf else ""
    need(len(v) in sizes and all(math.isfinite(x) and lo <= x <= hi for x in v), f"{key}.{name}",
         f"1 or {n} numbers" + (f" {rule}" if rule else "") + " or !Uniform {min, max}", v)


def numeric_fields(config) -> dict:
    """{field: type} of a config class's fields that a sweep may set to one number (not `seed`)."""
    out = {}
    for name, t in typing.get_type_hints(config).items():
        options = set(typing.get_args(t)) or {t}
        if name != "seed" and options & {int, float, typing.List[float]}:
            out[name] = t
    return out


def with_value(entry, field: str, value: float):
    """A copy of an entry with one numeric field fixed to `value` (a per-component list to [value])."""
    t = numeric_fields(type(entry))[field]
    options = set(typing.get_args(t)) or {t}
    new = [float(value)] if typing.List[float] in options else int(value) if int in options else float(value)
    return dc.replace(entry, **{field: new})
