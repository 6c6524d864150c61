"""Joint friction: passive damping, dry friction (friction loss) and rotor armature of the leg joints (an edit of the
MuJoCo model), per joint type: abduction (hip_joint), hip (thigh_joint), knee (calf_joint).

Published values: MuJoCo Playground's feet-only Go1 (made for MJX and sim-to-real) has armature 0.005 and friction
loss 0.3 (abduction, hip) / 1.0 (knee); its joint damping 0.5 is its PD's Kd, which our actuator carries as kd.
MuJoCo Menagerie's Go1: damping 1 (abduction) / 2, armature 0.01, friction loss 0.2. models/go1/go1.xml: armature
0.01, damping 0, friction loss 0. A friction loss above zero adds a constraint row per joint, so such a model has its
own MJX structure (`structure`): the batched executor steps each structure as its own batch.
"""

from __future__ import annotations

import dataclasses as dc
import typing

import mujoco
import numpy as np

from dynaflow_drake.disturbances.base import Number, Seed, check_value, draw_float
from dynaflow_drake.robot.config import JOINT_NAMES, per_joint_type

NAME = "joint_friction"
REPEATABLE = False
JOINT_TYPES = ("abduction", "hip", "knee")  # Go1Config.JOINT_KINDS hip, thigh, calf
PerType = typing.List[Number]  # one value for every joint, or abduction, hip, knee; none: the model's


@dc.dataclass
class JointFriction:
    """Each leg joint's passive damping (N·m·s/rad), friction loss (N·m, dry friction) and rotor armature (kg·m²),
    set to one value for every joint or one per joint type [abduction, hip, knee] (none, []: the model's); `scale`
    multiplies the damping and the friction loss (a sweep's knob). Each value a number or !Uniform {min, max}, drawn
    once per run as in !Push."""

    scale: float = 1.0
    damping: PerType = dc.field(default_factory=list)
    frictionloss: PerType = dc.field(default_factory=list)
    armature: PerType = dc.field(default_factory=list)
    seed: Seed = None


CONFIG = JointFriction
PROBE = JointFriction(damping=[0.3], armature=[0.02])  # the leaves that vary without changing the structure
FIELDS = {"damping": "dof_damping", "frictionloss": "dof_frictionloss", "armature": "dof_armature"}
STRUCTURE_FIELDS = ("dof_frictionloss",)


def check(d: JointFriction, key: str, need) -> None:
    check_value(d.scale, f"{key}.scale", need, 0.0)
    for name in FIELDS:
        values = getattr(d, name)
        need(len(values) in (0, 1, 3), f"{key}.{name}", "none, one value or three (abduction, hip, knee)", values)
        for i, v in enumerate(values):
            check_value(v, f"{key}.{name}[{i}]", need, 0.0)


def draw(d: JointFriction, rng: np.random.Generator) -> JointFriction:
    """damping, friction loss, armature (in that order), each value in turn."""
    return JointFriction(d.scale, **{n: [draw_float(rng, v) for v in getattr(d, n)] for n in FIELDS})


def acts_on(d: JointFriction) -> set[str]:
    return {"model"}


def _dofs(m: mujoco.MjModel) -> np.ndarray:
    return np.array([m.jnt_dofadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in JOINT_NAMES])


def edit_model(m: mujoco.MjModel, d: JointFriction) -> bool:
    changed, dofs = False, _dofs(m)
    for name, field in FIELDS.items():
        if not getattr(d, name):
            continue
        values, model = per_joint_type(getattr(d, name)) * (1.0 if name == "armature" else d.scale), getattr(m, field)
        changed |= bool(np.any(model[dofs] != values))
        model[dofs] = values
    return changed


def structure(d: JointFriction) -> tuple | None:
    """Which joint types of a drawn entry have a friction loss (the MJX model's constraint rows); None: none."""
    loss = np.broadcast_to(np.asarray(d.frictionloss or [0.0], float), 3) * d.scale
    if not np.any(loss > 0):
        return None
    return tuple(bool(x > 0) for x in loss)
