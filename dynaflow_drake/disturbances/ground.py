"""The ground: foot-floor sliding friction and a slope (an edit of the MuJoCo model)."""

from __future__ import annotations

import dataclasses as dc
import math
import typing

import mujoco
import numpy as np

from dynaflow_drake.disturbances.base import ANGLE, Number, Seed, check_number, draw_float
from dynaflow_drake.physics.model import FOOT_GEOMS

NAME = "ground"
REPEATABLE = False


@dc.dataclass
class Ground:
    """The sliding friction coefficient of the foot-floor contacts (None: the model's; MuJoCo takes the larger of a
    pair, so floor and feet are set), and a slope of `slope_deg` going down towards `slope_direction_deg` (world xy
    plane, 0 = +x), simulated as gravity tilted by that angle: the state stays relative to the ground plane. Each
    value a number or !Uniform {min, max}, drawn once per run as in !Push."""

    friction: typing.Optional[Number] = None
    slope_deg: Number = 0.0
    slope_direction_deg: Number = 0.0
    seed: Seed = None


CONFIG = Ground
PROBE = Ground(0.5, 5.0, 30.0)


def check(d: Ground, key: str, need) -> None:
    if d.friction is not None:
        check_number(d, "friction", key, need, 0.0, 10.0, positive=True)
    check_number(d, "slope_deg", key, need, 0.0, 45.0)
    check_number(d, "slope_direction_deg", key, need, rule=ANGLE)


def draw(d: Ground, rng: np.random.Generator) -> Ground:
    friction = None if d.friction is None else draw_float(rng, d.friction)
    return Ground(friction, draw_float(rng, d.slope_deg), draw_float(rng, d.slope_direction_deg))


def acts_on(d: Ground) -> set[str]:
    return {"model"}


def edit_model(m: mujoco.MjModel, d: Ground) -> bool:
    changed = False
    if d.friction is not None:
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("floor", *FOOT_GEOMS)]
        if min(ids) < 0:
            raise KeyError("model lacks the floor or foot geoms a ground friction change needs")
        changed |= bool(np.any(m.geom_friction[ids, 0] != d.friction))
        m.geom_friction[ids, 0] = d.friction
    if d.slope_deg:
        theta, phi = math.radians(d.slope_deg), math.radians(d.slope_direction_deg)
        g = float(np.linalg.norm(m.opt.gravity))
        m.opt.gravity[:] = g * np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), -math.cos(theta)])
        changed = True
    return changed
