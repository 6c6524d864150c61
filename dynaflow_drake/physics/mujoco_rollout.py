"""Φ in MuJoCo C: the same semantics as the MJX rollout, float64, for fast forward use on CPU."""

from __future__ import annotations

import mujoco
import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics import instability
from dynaflow_drake.physics.model import load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config


def check_actions(U, horizon_axis: int = -2, name: str = "U") -> None:
    """Raise ValueError unless U is (..., H, 12)."""
    shape = tuple(np.shape(U))
    if len(shape) < 2 or shape[-1] != S.ACTION_DIM:
        raise UserInputError(f"{name}: expected shape (H, 12) or (B, H, 12), got {shape}")


class MujocoRollout:
    """x_{i+1} = f(x_i, u_i) in MuJoCo C; one scratch MjData, so one instance per thread."""

    def __init__(self, cfg: Go1Config):
        self.cfg = cfg
        self.model = load_model(cfg)
        self.data = mujoco.MjData(self.model)

    def step(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """One control step (substeps physics steps) from state x (37,) with action u (12,); NaN (as MJX gives) from
        a non-finite x or a step on which MuJoCo warns (it would reset to qpos0: physics.instability)."""
        if not np.all(np.isfinite(x)):
            return np.full(S.STATE_DIM, np.nan)
        m, d = self.model, self.data
        d.qpos[:] = x[: S.NQ]
        d.qvel[:] = x[S.NQ :]
        d.ctrl[:] = self.cfg.action_to_target(np.asarray(u, dtype=np.float64))
        if instability.step(m, d, self.cfg.substeps):
            return np.full(S.STATE_DIM, np.nan)
        return np.concatenate([d.qpos, d.qvel])

    def rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """States after each action: x0 (37,) or (B, 37), U (H, 12) or (B, H, 12) -> (H, 37) or (B, H, 37)."""
        x0 = np.asarray(x0, dtype=np.float64)
        U = np.asarray(U, dtype=np.float64)
        S.check_state(x0)
        check_actions(U)
        if x0.ndim == 2:
            if U.ndim != 3 or U.shape[0] != x0.shape[0]:
                raise UserInputError(f"U: expected shape ({x0.shape[0]}, H, 12) for x0 of shape {x0.shape}, got {U.shape}")
            return np.stack([self.rollout(x, u) for x, u in zip(x0, U)])
        if U.ndim != 2:
            raise UserInputError(f"U: expected shape (H, 12) for x0 of shape (37,), got {U.shape}")
        out = np.empty((U.shape[0], S.STATE_DIM))
        self.data.time = 0.0
        x = x0
        for i, u in enumerate(U):
            x = out[i] = self.step(x, u)
        return out
