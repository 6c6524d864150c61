"""A payload: a point mass fixed to the trunk, moving its centre of mass (an edit of the MuJoCo model)."""

from __future__ import annotations

import dataclasses as dc
import math
import typing

import mujoco
import numpy as np

from dynaflow_drake.disturbances.base import Number, Seed, Uniform, bounds, check_number, draw_float
from dynaflow_drake.physics.model import body_id

NAME = "payload"
REPEATABLE = False


@dc.dataclass
class Payload:
    """`mass` kg fixed to the trunk as a point mass placed so that the trunk's centre of mass moves by `com_offset`
    (m, trunk frame, 3 axes); the trunk's inertia gains the point mass's (parallel-axis rule). mass 0: the centre of
    mass moves and the inertia stays. Each value (each axis) a number or !Uniform {min, max}, drawn once per run as
    in !Push."""

    mass: Number = 0.0
    com_offset: typing.List[Number] = dc.field(default_factory=lambda: [0.0, 0.0, 0.0])
    seed: Seed = None


CONFIG = Payload
PROBE = Payload(1.0, [0.01, 0.01, 0.01])


def check(d: Payload, key: str, need) -> None:
    check_number(d, "mass", key, need, 0.0, 50.0)
    ok = len(d.com_offset) == 3 and all(math.isfinite(x) and -1.0 <= x <= 1.0 and lo <= hi
                                        for lo, hi in map(bounds, d.com_offset) for x in (lo, hi))
    need(ok, f"{key}.com_offset", "3 values (m) in [-1, 1], each a number or !Uniform {min, max}",
         [f"!Uniform {{min: {v.min}, max: {v.max}}}" if isinstance(v, Uniform) else v for v in d.com_offset])


def draw(d: Payload, rng: np.random.Generator) -> Payload:
    return Payload(draw_float(rng, d.mass), [draw_float(rng, c) for c in d.com_offset])


def acts_on(d: Payload) -> set[str]:
    return {"model"}


def edit_model(m: mujoco.MjModel, d: Payload) -> bool:
    if not (d.mass > 0 or np.any(d.com_offset)):
        return False
    _add_payload(m, body_id(m, "trunk"), float(d.mass), np.asarray(d.com_offset, float))
    return True


def _shift(d: np.ndarray) -> np.ndarray:
    """Parallel-axis term of a unit point mass at offset d."""
    return float(d @ d) * np.eye(3) - np.outer(d, d)


def _add_payload(m: mujoco.MjModel, body: int, mass: float, offset: np.ndarray) -> None:
    m0, c0 = float(m.body_mass[body]), m.body_ipos[body].copy()
    c = c0 + offset
    m.body_ipos[body] = c
    if mass <= 0:
        return
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, m.body_iquat[body])
    rot = rot.reshape(3, 3)
    inertia = rot @ np.diag(m.body_inertia[body]) @ rot.T  # about c0, body frame
    p = c0 + offset * (m0 + mass) / mass  # the point mass's position: the combined centre of mass is c
    inertia = inertia + m0 * _shift(c0 - c) + mass * _shift(p - c)
    values, vectors = np.linalg.eigh(inertia)
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] = -vectors[:, 0]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, vectors.flatten())
    m.body_mass[body] = m0 + mass
    m.body_inertia[body] = values
    m.body_iquat[body] = quat
