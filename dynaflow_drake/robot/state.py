"""Layout of the 37-d state x = qpos (19) || qvel (18) and small functions of it.

qpos: base xyz (world), base quaternion (w, x, y, z), 12 joint angles.
qvel: base linear velocity (world frame), base angular velocity (body frame), 12 joint velocities.
All functions work on (..., 37) arrays with numpy or jax.numpy (argument xp).
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.errors import UserInputError

NQ, NV, NU = 19, 18, 12
STATE_DIM = NQ + NV
ACTION_DIM = NU

BASE_POS = slice(0, 3)
BASE_QUAT = slice(3, 7)
JOINT_POS = slice(7, 19)
BASE_LINVEL = slice(19, 22)
BASE_ANGVEL = slice(22, 25)
JOINT_VEL = slice(25, 37)

GROUPS = {
    "base_position": BASE_POS,
    "orientation": BASE_QUAT,
    "joint_position": JOINT_POS,
    "base_velocity": slice(19, 25),
    "joint_velocity": JOINT_VEL,
}

# Finer groups a training config may weight on top of GROUPS (applied after them): the speed-carrying
# dimensions (base x/y and planar velocity) and the small-spread ones (height, roll/pitch, vertical velocity).
SUBGROUPS = {
    "base_xy": slice(0, 2),
    "base_height": slice(2, 3),
    "roll_pitch": slice(4, 6),  # quaternion x, y
    "base_linvel": slice(19, 22),
    "base_linvel_xy": slice(19, 21),
    "base_linvel_z": slice(21, 22),
    "base_angvel": slice(22, 25),
    "yaw_rate": slice(24, 25),
}


def check_state(x, name: str = "x0", batch: bool | None = None) -> None:
    """Raise ValueError naming the expected shape unless x is (37,) or (B, 37)."""
    shape = tuple(np.shape(x))
    ok = shape[-1:] == (STATE_DIM,) and (len(shape) == 1 if batch is False else len(shape) == 2 if batch else len(shape) in (1, 2))
    if not ok:
        want = {False: "(37,)", True: "(B, 37)", None: "(37,) or (B, 37)"}[batch]
        raise UserInputError(f"{name}: expected shape {want}, got {shape}")


def base_up_z(x, xp=np):
    """Vertical (world z) component of the base z-axis; 1 upright, < 0 upside down."""
    q = x[..., BASE_QUAT]
    qx, qy = q[..., 1], q[..., 2]
    norm2 = xp.sum(q * q, axis=-1)
    return 1.0 - 2.0 * (qx * qx + qy * qy) / norm2


def projected_gravity(x, xp=np):
    """Unit gravity direction expressed in the base frame, (..., 3); (0, 0, -1) when upright."""
    q = x[..., BASE_QUAT]
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    w, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # Third row of R(q) is R^T applied to world z; gravity = -that.
    gx = 2.0 * (qx * qz - w * qy)
    gy = 2.0 * (qy * qz + w * qx)
    gz = 1.0 - 2.0 * (qx * qx + qy * qy)
    return -xp.stack([gx, gy, gz], axis=-1)


def pitch(x, xp=np):
    """Base pitch angle (rad), positive nose-down, from the quaternion (ZYX Euler)."""
    q = x[..., BASE_QUAT]
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    w, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return xp.arcsin(xp.clip(2.0 * (w * qy - qz * qx), -1.0, 1.0))


def yaw(x, xp=np):
    """Base yaw angle (rad) from the quaternion (ZYX Euler)."""
    q = x[..., BASE_QUAT]
    w, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return xp.arctan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def body_linear_velocity(x, xp=np):
    """Base linear velocity expressed in the base frame (..., 3)."""
    q = x[..., BASE_QUAT]
    q = q / xp.linalg.norm(q, axis=-1, keepdims=True)
    w, v = q[..., :1], q[..., 1:]
    vel = x[..., BASE_LINVEL]
    # Rotate world vector by q^-1: v' = vel + 2 w (-v x vel) + 2 (-v) x ((-v) x vel)
    t = 2.0 * xp.cross(-v, vel)
    return vel + w * t + xp.cross(-v, t)


def failed(x, min_height: float, min_up_z: float, xp=np):
    """True where the base is below min_height or tilted past min_up_z."""
    return (x[..., 2] < min_height) | (base_up_z(x, xp) < min_up_z)
