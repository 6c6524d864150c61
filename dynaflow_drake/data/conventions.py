"""Checks that a user's states follow this project's conventions, from the data themselves (dynaflow_drake.robot.state):

- base quaternion: unit norm (small errors are normalized, with a warning) and w first, judged by which order's
  finite differences match the stored body angular velocity;
- base linear velocity in the world frame, judged by whether the finite-differenced base position matches it
  as stored or rotated from the body frame;
- the sampling interval control_dt, from the scale between finite-differenced positions and stored velocities;
- joint order and ranges against the model's limits (Go1Config.joint_lower / joint_upper).

A convention is called wrong (an error) only when the alternative clearly explains the data better; data whose
velocities match no interpretation get a warning. Steps with little motion carry no evidence and are skipped.
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

NORM_TOLERANCE = 1e-3  # |‖q‖ - 1| above this is normalized (with a warning)
NORM_REFUSED = 0.1  # ... and above this refused: not a unit quaternion
MIN_MOTION = 0.05  # m/s or rad/s: median finite-difference speed below which a check is skipped
FITS = 0.3  # relative residual of a matching interpretation
BETTER = 0.5  # an alternative explains the data if its residual is below BETTER x the convention's
RATE_TOLERANCE = 0.15  # |estimated / control_dt - 1| above this is refused
JOINT_MARGIN = 0.1  # rad beyond the model's limits
KIND_MAJOR = np.array([leg + 4 * kind for leg in range(4) for kind in range(3)])  # (hip x4, thigh x4, calf x4) -> ours


def check_states(states: np.ndarray, cfg: Go1Config, where: str) -> tuple[np.ndarray, list[str]]:
    """(states with unit quaternions, warnings) for (N, T, 37) float states; UserInputError naming `where`."""
    x = np.array(states, dtype=np.float64)
    warnings = []
    norm_warning = _check_quaternion_norm(x, where)
    if norm_warning:
        warnings.append(norm_warning)
        x[..., S.BASE_QUAT] /= np.linalg.norm(x[..., S.BASE_QUAT], axis=-1, keepdims=True)
    if x.shape[1] >= 3:
        dt = cfg.control_dt
        angular, angular_warnings = _check_quaternion_order(x, dt, where)
        linear, linear_warnings = _check_linear_velocity(x, dt, where)
        joints = _fit(np.diff(x[..., S.JOINT_POS], axis=1) / dt, _mid(x[..., S.JOINT_VEL]))
        _check_rate({"base orientation": angular, "base position": linear, "joint positions": joints}, dt, where)
        warnings += angular_warnings + linear_warnings
    _check_joints(x, cfg, where)
    return x.astype(np.asarray(states).dtype), warnings


def _check_quaternion_norm(x: np.ndarray, where: str) -> str | None:
    norm = np.linalg.norm(x[..., S.BASE_QUAT], axis=-1)
    worst = np.unravel_index(np.argmax(np.abs(norm - 1)), norm.shape)
    off = float(abs(norm[worst] - 1))
    if off > NORM_REFUSED:
        raise UserInputError(f"{where}[..., 3:7]: base quaternion norm {norm[worst]:.3g} at trajectory {worst[0]}, "
                             f"step {worst[1]}: expected a unit quaternion w, x, y, z (not Euler angles or a rotation "
                             "vector); convert the orientation to a quaternion first")
    if off > NORM_TOLERANCE:
        return f"{where}[..., 3:7]: base quaternion norms off 1 by up to {off:.2g}; normalized them"
    return None


def _check_quaternion_order(x: np.ndarray, dt: float, where: str):
    """(fit of the quaternion's finite differences to the angular velocity, warnings)."""
    omega = _mid(x[..., S.BASE_ANGVEL])
    wxyz = _fit(_body_rate(x[..., S.BASE_QUAT], dt), omega)
    xyzw = _fit(_body_rate(x[..., S.BASE_QUAT][..., [3, 0, 1, 2]], dt), omega)
    if wxyz is None or xyzw is None:
        return wxyz, []
    if xyzw[1] < FITS and xyzw[1] < BETTER * wxyz[1]:
        raise UserInputError(f"{where}[..., 3:7]: the base quaternion looks ordered x, y, z, w (its finite "
                             f"differences match the stored angular velocity with residual {xyzw[1]:.2f} that way, "
                             f"{wxyz[1]:.2f} as w, x, y, z); this project stores w first: reorder with q[..., [3, 0, 1, 2]] (or pass --quaternion-order xyzw)")
    if wxyz[1] > FITS:
        return wxyz, [f"{where}[..., 22:25]: the stored angular velocity does not match the quaternion's finite "
                      f"differences (residual {wxyz[1]:.2f}); expected the body-frame angular velocity (MuJoCo's free-joint qvel)"]
    return wxyz, []


def _check_linear_velocity(x: np.ndarray, dt: float, where: str):
    """(fit of the finite-differenced base position to the stored linear velocity, warnings)."""
    moved = np.diff(x[..., S.BASE_POS], axis=1) / dt
    v = x[..., S.BASE_LINVEL]
    world = _fit(moved, _mid(v))
    body = _fit(moved, _mid(rotate(x[..., S.BASE_QUAT], v)))
    if world is None or body is None:
        return world, []
    if body[1] < FITS and body[1] < BETTER * world[1]:
        raise UserInputError(f"{where}[..., 19:22]: the base linear velocity looks body-frame (the finite-"
                             f"differenced base position matches it rotated to the world frame with residual {body[1]:.2f}, "
                             f"as stored {world[1]:.2f}); this project stores it in the world frame: v_world = R(q) v_body "
                             "(or pass --linear-velocity-frame body)")
    if world[1] > FITS:
        return world, [f"{where}[..., 19:22]: the base linear velocity does not match the finite-differenced base "
                       f"position (residual {world[1]:.2f}); expected the world-frame velocity at {dt} s per step"]
    return world, []


def _check_rate(fits: dict, dt: float, where: str) -> None:
    """Refuse data whose best-fitting positions and velocities disagree on the step by more than RATE_TOLERANCE."""
    fitted = {k: f for k, f in fits.items() if f is not None and f[1] <= FITS}
    if not fitted:
        return
    signal = min(fitted, key=lambda k: fitted[k][1])
    scale = fitted[signal][0]
    if abs(scale - 1) <= RATE_TOLERANCE:
        return
    step = scale * dt
    k = round(dt / step)
    fix = f"keep one step in {k}, states[:, ::{k}]" if step < dt else f"interpolate to {1 / dt:.0f} Hz, or check the velocities' units"
    raise UserInputError(f"{where}: sampled every {step:.3g} s ({1 / step:.0f} Hz) judging by the {signal} against the "
                         f"stored velocities, not every {dt} s ({1 / dt:.0f} Hz): resample before converting ({fix})")


def _check_joints(x: np.ndarray, cfg: Go1Config, where: str) -> None:
    q = x[..., S.JOINT_POS].reshape(-1, S.NU)
    lower, upper = np.asarray(cfg.joint_lower) - JOINT_MARGIN, np.asarray(cfg.joint_upper) + JOINT_MARGIN
    outside = np.flatnonzero(((q < lower) | (q > upper)).any(axis=0))
    if outside.size == 0:
        return
    j = int(outside[0])
    reordered = q[:, KIND_MAJOR]
    hint = (" they fit if ordered hip x4, thigh x4, calf x4: reorder joint positions and velocities with "
            "dynaflow_drake.data.conventions.KIND_MAJOR" if ((reordered >= lower) & (reordered <= upper)).all() else "")
    raise UserInputError(f"{where}[..., 7:19]: {len(outside)} joint(s) outside the model's limits, e.g. "
                         f"{cfg.joint_names[j]} in [{q[:, j].min():.2f}, {q[:, j].max():.2f}] rad, limits "
                         f"[{cfg.joint_lower[j]:.2f}, {cfg.joint_upper[j]:.2f}]; expected joint order FR, FL, RR, RL x "
                         f"(hip, thigh, calf) in radians;{hint or ' check the joint order, signs and offsets'}")


def _fit(measured: np.ndarray, stored: np.ndarray):
    """(scale, relative residual) of measured ≈ scale · stored over steps that move, or None without motion."""
    a, b = measured.reshape(-1, measured.shape[-1]), stored.reshape(-1, stored.shape[-1])
    speed = np.linalg.norm(a, axis=1)
    if np.median(speed) < MIN_MOTION:
        return None
    keep = speed <= np.quantile(speed, 0.99)  # resets and impacts
    a, b = a[keep], b[keep]
    scale = float(np.sum(a * b) / max(np.sum(b * b), 1e-12))
    return scale, float(np.median(np.linalg.norm(a - scale * b, axis=1)) / np.median(np.linalg.norm(a, axis=1)))


def _mid(v: np.ndarray) -> np.ndarray:
    return 0.5 * (v[:, 1:] + v[:, :-1])


def _body_rate(q: np.ndarray, dt: float) -> np.ndarray:
    """Body angular velocity between consecutive quaternions (w first), (N, T-1, 3)."""
    q0, q1 = q[:, :-1], q[:, 1:]
    w0, v0, w1, v1 = q0[..., :1], -q0[..., 1:], q1[..., :1], q1[..., 1:]  # conj(q0) ⊗ q1
    w = w0 * w1 - np.sum(v0 * v1, axis=-1, keepdims=True)
    v = w0 * v1 + w1 * v0 + np.cross(v0, v1)
    return 2.0 * np.sign(w + 1e-12) * v / dt


def rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R(q) v for quaternions w first."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)
