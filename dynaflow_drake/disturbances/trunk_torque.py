"""A constant external torque on the trunk for a while (the sim station's `applied_wrench`): a cable or a hand
twisting the body."""

from __future__ import annotations

import dataclasses as dc
import typing

import numpy as np

from dynaflow_drake.disturbances.base import SECONDS, Number, Seed, check_number, check_value, draw_float

NAME = "trunk_torque"
REPEATABLE = False


@dc.dataclass
class TrunkTorque:
    """A world-frame torque [roll, pitch, yaw] (N·m) on the trunk from `start_time` for `duration` s (the control ticks
    in [start, start + duration), at least one). Each value a number or !Uniform {min, max}, drawn once per run as
    in !Push."""

    torque: typing.List[Number] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    start_time: Number = 0.0
    duration: Number = 1.0e9
    seed: Seed = None


CONFIG = TrunkTorque


def check(d: TrunkTorque, key: str, need) -> None:
    need(len(d.torque) == 3, f"{key}.torque", "3 values [roll, pitch, yaw] (N·m)", d.torque)
    for i, t in enumerate(d.torque):
        check_value(t, f"{key}.torque[{i}]", need)
    check_number(d, "start_time", key, need, rule=SECONDS)
    check_number(d, "duration", key, need, 0.0, positive=True)


def draw(d: TrunkTorque, rng: np.random.Generator) -> TrunkTorque:
    return TrunkTorque([draw_float(rng, t) for t in d.torque], draw_float(rng, d.start_time), draw_float(rng, d.duration))


def acts_on(d: TrunkTorque) -> set[str]:
    return {"wrench"}


def wrench(d: TrunkTorque, control_dt: float, ticks: int) -> np.ndarray:
    """(ticks, 6) world [torque; force] on the trunk: the torque on its ticks."""
    out = np.zeros((ticks, 6))
    first = round(d.start_time / control_dt)
    end = max(first + 1, round(min(d.start_time + d.duration, ticks * control_dt) / control_dt))
    out[max(first, 0):max(min(end, ticks), 0), :3] = d.torque
    return out
