"""Φ's one-step f over many (state, action) rows, numpy in and out: MuJoCo C or MJX (physics.backend.use_mujoco_c).

On a CPU the rows run through mujoco.rollout (C, float64; the same model and semantics as
physics.mujoco_rollout.MujocoRollout.step: qpos/qvel set, every action held for cfg.substeps
physics steps); on an accelerator through the shared jitted MJX step (float32).
"""

from __future__ import annotations

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from dynaflow_drake.physics.backend import use_mujoco_c
from dynaflow_drake.physics.model import load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS  # time, qpos, qvel (the Go1 has no actuator or plugin state)


class OneStep:
    """f(x (B, 37), u (B, 12)) -> (B, 37) float64."""

    def __init__(self, cfg: Go1Config, backend: str | None = None):
        self.cfg = cfg
        self.backend = backend or ("mujoco" if use_mujoco_c() else "mjx")
        if self.backend == "mujoco":
            self._model = load_model(cfg)
            self._data = mujoco.MjData(self._model)
            size = mujoco.mj_stateSize(self._model, _SPEC)
            if size != 1 + S.STATE_DIM:
                raise RuntimeError(f"MuJoCo full-physics state has {size} entries, expected 1 + 37 (time, qpos, qvel)")
        else:
            from dynaflow_drake.physics.mjx_rollout import jitted_step  # MJX: only for the accelerator backend

            self._mjx = jitted_step(cfg, "float32")

    def __call__(self, x, u) -> np.ndarray:
        x, u = np.asarray(x, np.float64), np.asarray(u, np.float64)
        if self.backend == "mjx":
            return np.asarray(self._mjx(x.astype(np.float32), u.astype(np.float32)), np.float64)
        initial = np.concatenate([np.zeros((x.shape[0], 1)), x], axis=1)
        targets = np.repeat(self.cfg.action_to_target(u)[:, None], self.cfg.substeps, axis=1)
        states, _ = mj_rollout.rollout(self._model, self._data, initial, targets)
        return states[:, -1, 1:]
