"""The conditioning vector c of DESIGN.md, computed the same way for training windows and the planner.

c = [projected gravity (3), base linear velocity in the body frame (3), base angular velocity in
the body frame (3), joint positions (12), joint velocities (12), gait one-hot (len(GAITS)),
command (v_x, v_y, omega_z) (3)]  ->  COND_DIM = 39.
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S

GAITS = ("trot", "bound", "gallop")
COND_DIM = 3 + 3 + 3 + 12 + 12 + len(GAITS) + 3
COND_SLICES = {
    "gravity": slice(0, 3), "linvel": slice(3, 6), "angvel": slice(6, 9), "joint_pos": slice(9, 21),
    "joint_vel": slice(21, 33), "gait": slice(33, 33 + len(GAITS)), "command": slice(COND_DIM - 3, COND_DIM),
}


def gait_id(name: str) -> int:
    """Index of a gait name in GAITS, with a clear error."""
    if name not in GAITS:
        raise UserInputError(f"gait: expected one of {list(GAITS)}, got {name!r}")
    return GAITS.index(name)


# What the network sees of c (FlowModel.network_input): everything, or a proprioceptive observation without the
# body linear velocity, which a real Go1 estimates poorly (base height is never in c).
CONDITIONING_MODES = ("full", "proprioceptive")
STATE_PART = slice(0, COND_SLICES["joint_vel"].stop)  # the columns of c computed from the state; then gait, command


def network_columns(mode: str) -> np.ndarray:
    """Indices of the columns of c (COND_DIM) that a network conditioned in `mode` reads."""
    if mode not in CONDITIONING_MODES:
        raise UserInputError(f"conditioning: expected one of {list(CONDITIONING_MODES)}, got {mode!r}")
    dropped = set(range(COND_DIM)[COND_SLICES["linvel"]]) if mode == "proprioceptive" else set()
    return np.array([i for i in range(COND_DIM) if i not in dropped])


def with_state(cond, x, xp=np):
    """c with its state part recomputed from states x (the gait and command columns kept)."""
    state_part = conditioning(x, xp.zeros(x.shape[:-1], xp.int32), xp.zeros(x.shape[:-1] + (3,), x.dtype), xp)[..., STATE_PART]
    return xp.concatenate([state_part, cond[..., STATE_PART.stop:]], axis=-1)


def conditioning(x, gait, command, xp=np):
    """c (..., 39) from states x (..., 37), integer gait ids (...) and commands (..., 3)."""
    one_hot = (xp.asarray(gait)[..., None] == xp.arange(len(GAITS))).astype(x.dtype)
    return xp.concatenate([
        S.projected_gravity(x, xp),
        S.body_linear_velocity(x, xp),
        x[..., S.BASE_ANGVEL],
        x[..., S.JOINT_POS],
        x[..., S.JOINT_VEL],
        one_hot,
        xp.asarray(command, dtype=x.dtype),
    ], axis=-1)
