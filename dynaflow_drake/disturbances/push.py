"""Pushes: a horizontal force on the trunk's centre of mass for a while (the sim station's `applied_wrench`)."""

from __future__ import annotations

import dataclasses as dc
import math
import typing

import numpy as np

from dynaflow_drake.disturbances.base import ANGLE, PUSH_N, SECONDS, Number, Seed, check_number, draw_float

NAME = "push"
REPEATABLE = True  # a scenario may hold many pushes


@dc.dataclass
class Push:
    """A horizontal force of `magnitude` N on the trunk CoM, direction in the world xy plane (0 deg = +x, 90 deg = +y),
    applied on the control ticks in [start_time, start_time + duration). Each value a number or !Uniform {min, max},
    drawn once per run from `seed` (None: from the scenario's random_seed and the entry's index)."""

    start_time: Number = 1.0
    duration: Number = 0.1
    magnitude: Number = 50.0
    direction_deg: Number = 90.0
    seed: Seed = None


CONFIG = Push


def check(d: Push, key: str, need) -> None:
    check_number(d, "start_time", key, need, rule=SECONDS)
    check_number(d, "duration", key, need, 0.0, SECONDS.hi, positive=True)
    check_number(d, "magnitude", key, need, rule=PUSH_N)
    check_number(d, "direction_deg", key, need, rule=ANGLE)


def draw(d: Push, rng: np.random.Generator) -> Push:
    """The push with every value drawn (start time, duration, magnitude, direction: in that order)."""
    return Push(start_time=draw_float(rng, d.start_time), duration=draw_float(rng, d.duration),
                magnitude=draw_float(rng, d.magnitude), direction_deg=draw_float(rng, d.direction_deg))


def acts_on(d: Push) -> set[str]:
    return {"wrench"}


def record(p: Push) -> dict:
    """A drawn push as summaries and results.jsonl record it: start_time, duration, magnitude, direction_deg."""
    return {f.name: getattr(p, f.name) for f in dc.fields(p) if f.name != "seed"}


def force(p: Push) -> np.ndarray:
    """World-frame force (3,) of a drawn push."""
    a = math.radians(p.direction_deg)
    return p.magnitude * np.array([math.cos(a), math.sin(a), 0.0])


def wrench(p: Push, control_dt: float, ticks: int) -> np.ndarray:
    """(ticks, 6) world [torque; force] at the trunk CoM per control tick: the force on the ticks k with
    round(start / dt) <= k < round((start + duration) / dt), at least one."""
    out = np.zeros((ticks, 6))
    first = round(p.start_time / control_dt)
    end = max(first + 1, round((p.start_time + p.duration) / control_dt))
    out[max(first, 0):max(min(end, ticks), 0), 3:] = force(p)
    return out
