"""Weaker (or stronger) motors: each motor's PD torque and torque limit scaled (an edit of the MuJoCo model)."""

from __future__ import annotations

import dataclasses as dc
import typing

import mujoco
import numpy as np

from dynaflow_drake.disturbances.base import FACTOR, PerJoint, Seed, check_per_joint, draw_per_joint

NAME = "motor_strength"
REPEATABLE = False


@dc.dataclass
class MotorStrength:
    """Each motor's torque times `strength` and its torque limit times `torque_limit` (factors: one for all joints,
    12 in joint order FR, FL, RR, RL x hip, thigh, calf, or !Uniform {min, max} drawn per joint):
    tau = clip(strength (PD torque), +-torque_limit x the model's limit). Drawn once per run as in !Push."""

    strength: PerJoint = dc.field(default_factory=lambda: [1.0])
    torque_limit: PerJoint = dc.field(default_factory=lambda: [1.0])
    seed: Seed = None


CONFIG = MotorStrength
PROBE = MotorStrength([0.9] * 12, [0.9] * 12)  # changes every field the edit touches


def check(d: MotorStrength, key: str, need) -> None:
    check_per_joint(d, "strength", key, need, 12, FACTOR.lo, hi=FACTOR.hi)
    check_per_joint(d, "torque_limit", key, need, 12, FACTOR.lo, hi=FACTOR.hi)


def draw(d: MotorStrength, rng: np.random.Generator) -> MotorStrength:
    return MotorStrength(draw_per_joint(rng, d.strength), draw_per_joint(rng, d.torque_limit))


def acts_on(d: MotorStrength) -> set[str]:
    return {"model"}


def edit_model(m: mujoco.MjModel, d: MotorStrength) -> bool:
    """Scale the position actuators' gain and bias (the PD torque) and their force range; True if anything changed."""
    s, r = np.broadcast_to(np.asarray(d.strength, float), 12), np.broadcast_to(np.asarray(d.torque_limit, float), 12)
    if np.any(s != 1.0):
        m.actuator_gainprm[:, 0] *= s
        m.actuator_biasprm[:, 1:3] *= s[:, None]
    if np.any(r != 1.0):
        m.actuator_forcerange[:] *= r[:, None]
    return bool(np.any(s != 1.0) or np.any(r != 1.0))
