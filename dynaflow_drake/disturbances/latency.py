"""The link between controller and robot: a delayed observation, and delayed, dropped and late commands."""

from __future__ import annotations

import dataclasses as dc
import typing

import numpy as np

from dynaflow_drake.disturbances.base import (LINK_STREAM, TICKS, Integer, Number, Seed, bounds, check_number, draw_float,
                                             draw_int)

NAME = "latency"
REPEATABLE = False


@dc.dataclass
class Latency:
    """In control ticks: the controller sees the state estimate of `observation_ticks` ticks ago; the action sent at
    tick k reaches the plant at tick k + `actuation_ticks`, or never (probability `drop_probability`), or
    `late_ticks` later still (probability `late_probability`). On each tick the plant applies the newest action
    arriving on it; with none arriving it keeps the last one, and a late action overwrites newer ones (the last
    command received stays applied, as in the Go1 emulator, hardware/emulator.py); 0 before the first arrives.
    Each value a number or !Uniform {min, max} (ticks: integers, both ends included), drawn once per run as in !Push."""

    observation_ticks: Integer = 0
    actuation_ticks: Integer = 0
    drop_probability: Number = 0.0
    late_probability: Number = 0.0
    late_ticks: Integer = 1
    seed: Seed = None


CONFIG = Latency


def check(d: Latency, key: str, need) -> None:
    for name in ("observation_ticks", "actuation_ticks"):
        check_number(d, name, key, need, integer=True, rule=TICKS)
    check_number(d, "late_ticks", key, need, 1.0, TICKS.hi, integer=True)
    check_number(d, "drop_probability", key, need, 0.0, 1.0)
    check_number(d, "late_probability", key, need, 0.0, 1.0)
    worst = bounds(d.drop_probability)[1] + bounds(d.late_probability)[1]
    need(worst <= 1, key, "drop_probability + late_probability <= 1 (with their largest values)", worst)


def draw(d: Latency, rng: np.random.Generator) -> Latency:
    return Latency(draw_int(rng, d.observation_ticks), draw_int(rng, d.actuation_ticks), draw_float(rng, d.drop_probability),
                   draw_float(rng, d.late_probability), draw_int(rng, d.late_ticks))


def acts_on(d: Latency) -> set[str]:
    return {"command_link"} | ({"observation"} if bounds(d.observation_ticks)[1] > 0 else set())


def observation_delay(d: Latency) -> int:
    return d.observation_ticks


def command_arrivals(d: Latency, seed: int, index: int, ticks: int) -> np.ndarray:
    """(ticks,) the tick at which the command sent at tick k arrives (-1: never), decided by u_k, the uniform draw of
    [seed, LINK_STREAM, index, k]: dropped if u_k < drop_probability, late if u_k < drop + late probability."""
    k = np.arange(ticks)
    if d.drop_probability > 0 or d.late_probability > 0:
        u = np.array([np.random.default_rng([seed, LINK_STREAM, index, j]).random() for j in range(ticks)])
    else:
        u = np.ones(ticks)
    late = np.where(u < d.drop_probability + d.late_probability, d.late_ticks, 0)
    return np.where(u < d.drop_probability, -1, k + d.actuation_ticks + late)
