"""Dry-friction compensation in the motor command, for B states at once (numpy or jax.numpy, `xp`).

A real Go1's gearboxes have dry friction that the planner's model (models/go1/go1.xml) leaves out: it eats the small
corrections of a plan, so a trot that starts from standing can stay stuck in a crouch and a fast trot walks slow
(docs/scenarios.md). The motor command's feed-forward torque can cancel it, as robot controllers commonly do:

    tau_ff = torque * tanh((q* - q) / band)

per joint, towards the joint's position target q*, so it points where the PD pulls and fades inside `band` rad of
the target (no chattering at rest). `torque` is the friction the user believes the joints have (N·m, per joint type:
abduction, hip, knee). It is added to the PD torque before the motor's torque limit, in every plant that simulates
the motor (the MuJoCo C plant, the batched MJX plant) and by the hardware safety layer (the Go1's tau_ff); the
planner's Φ never has it. The Drake MultibodyPlant has no friction loss and takes none.
"""

from __future__ import annotations

import dataclasses as dc
import typing
from typing import Annotated, NamedTuple

import numpy as np

from dynaflow_drake.config_schema import Range, violation
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import per_joint_type


@dc.dataclass
class FrictionCompensation:
    """A robot's `friction_compensation:` entry: `torque` N·m, one value for every joint or three (abduction, hip,
    knee); `band` rad, within which of its target a joint's compensation fades."""

    torque: typing.List[Annotated[float, Range(0.0, 10.0, "N·m")]] = dc.field(default_factory=lambda: [0.3, 0.3, 1.0])
    band: Annotated[float, Range(0.0, 1.0, "rad", open="lo")] = 0.02

    def check(self, key: str) -> None:
        """The fields' ranges (as the scenario schema states them) and one or three torques (UserInputError naming
        `key`)."""
        bad = violation(self)
        if bad:
            raise UserInputError(f"{key}.{bad[0]}: expected {bad[1]}, got {bad[2]!r}")
        if len(self.torque) not in (1, 3):
            raise UserInputError(f"{key}.torque: expected one value or three (abduction, hip, knee), got {self.torque!r}")

    def compensation(self) -> "Compensation | None":
        """These numbers per joint (None if every torque is 0)."""
        return make(self.torque, self.band)


class Compensation(NamedTuple):
    """The compensation's numbers, hashable (part of a compiled plant step's key): `torque` (12,) N·m per joint in
    the robot's joint order, `band` rad."""

    torque: tuple
    band: float


def make(torque_per_type, band: float) -> Compensation | None:
    """A Compensation from one torque for every joint or three (abduction, hip, knee); None if every torque is 0."""
    per_joint = per_joint_type(torque_per_type)
    if not np.any(per_joint > 0):
        return None
    return Compensation(tuple(float(t) for t in per_joint), float(band))


def torque(comp: Compensation, q_target, q, xp=np):
    """(..., 12) the feed-forward torque towards targets q_target from joint positions q (..., 12)."""
    return xp.asarray(comp.torque, q.dtype) * xp.tanh((q_target - q) / comp.band)
