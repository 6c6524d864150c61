"""Feasibility of a dataset under Φ: replay its actions and compare with its states.

One-step error e_t = ||f(x_t, u_t) - x_{t+1}||_2 over the raw 37-d state (f = Φ's step, MJX
float32), for every t < T-1: this is the dataset's SAE under Φ. Window error: Φ(x_t, U[t:t+H])
rolled out open loop from the recorded x_t, compared with states[t+1 : t+H+1] step by step, for
non-overlapping windows t = 0, H, 2H, ...

Φ in float32 is not bit-reproducible across compilations (batch size, fusion with other code): on
the same inputs two compilations differ by up to ~1e-3 in velocities after one step, as MJX float32
and MuJoCo C float64 do. Data generated with Φ's step therefore replay at that level, not at zero;
the report gives the MuJoCo C float64 one-step error on the same transitions as the reference.
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.batching import in_padded_batches
from dynaflow_drake.data.dataset import Dataset
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config


def _require_actions(ds: Dataset) -> np.ndarray:
    if ds.actions is None:
        raise UserInputError("dataset has no actions: the feasibility replay needs actions (state-only data cannot be replayed)")
    return ds.actions


def one_step_errors(ds: Dataset, traj_idx, cfg: Go1Config, batch: int = 1024, progress: bool = False) -> np.ndarray:
    """Per-dimension one-step residuals f(x_t, u_t) - x_{t+1}, shape (n, T-1, 37)."""
    actions = _require_actions(ds)
    idx = np.asarray(traj_idx)
    x, u, nxt = ds.states[idx, :-1], actions[idx, :-1], ds.states[idx, 1:]
    from dynaflow_drake.physics.mjx_rollout import jitted_step  # MJX: only for the float32 replay

    pred = in_padded_batches(jitted_step(cfg), (x.reshape(-1, S.STATE_DIM), u.reshape(-1, S.ACTION_DIM)), batch, progress, "replay 1-step")
    return pred.reshape(nxt.shape) - nxt


def one_step_errors_f64(ds: Dataset, traj_idx, cfg: Go1Config) -> np.ndarray:
    """Per-dimension one-step residuals under MuJoCo C in float64 (same semantics as Φ), shape (n, T-1, 37)."""
    actions = _require_actions(ds)
    sim = MujocoRollout(cfg)
    idx = np.asarray(traj_idx)
    x, u = ds.states[idx, :-1].astype(np.float64), actions[idx, :-1].astype(np.float64)
    pred = np.stack([[sim.step(xi, ui) for xi, ui in zip(xs, us)] for xs, us in zip(x, u)])
    return pred - ds.states[idx, 1:]


def window_errors(ds: Dataset, traj_idx, cfg: Go1Config, horizon: int, batch: int = 256, progress: bool = False) -> np.ndarray:
    """Per-dimension residuals of open-loop H-step replays, shape (windows, H, 37)."""
    from dynaflow_drake.physics.mjx_rollout import jitted_rollout  # MJX: only for the float32 replay

    actions = _require_actions(ds)
    t0 = np.arange(0, ds.n_steps - horizon, horizon)
    if t0.size == 0:
        raise UserInputError(f"horizon: expected < T = {ds.n_steps} steps per trajectory, got {horizon}")
    idx = np.asarray(traj_idx)
    steps = t0[:, None] + np.arange(horizon)
    x0 = ds.states[idx][:, t0].reshape(-1, S.STATE_DIM)
    U = actions[idx][:, steps].reshape(-1, horizon, S.ACTION_DIM)
    target = ds.states[idx][:, steps + 1].reshape(-1, horizon, S.STATE_DIM)
    pred = in_padded_batches(jitted_rollout(cfg, "float32"), (x0, U), batch, progress, f"replay H={horizon}")
    return pred - target


def replay_report(ds: Dataset, traj_idx, cfg: Go1Config, horizon: int, progress: bool = False) -> dict:
    """Summary of the one-step and H-step replay errors (L2 over the raw state, and max per state group)."""
    one = one_step_errors(ds, traj_idx, cfg, progress=progress)
    win = window_errors(ds, traj_idx, cfg, horizon, progress=progress)
    ew = np.linalg.norm(win, axis=-1)
    return {
        "trajectories": int(len(traj_idx)),
        "one_step": _summary(one),
        "one_step_mujoco_c_float64": _summary(one_step_errors_f64(ds, traj_idx, cfg)),
        "window": {"horizon": horizon, "windows": int(ew.shape[0]), "mean": float(ew.mean()), "max": float(ew.max()),
                   "mean_by_step": ew.mean(axis=0).tolist(), "max_by_step": ew.max(axis=0).tolist(),
                   "max_by_group": {k: float(np.abs(win[..., sl]).max()) for k, sl in S.GROUPS.items()}},
    }


def _summary(residual: np.ndarray) -> dict:
    e = np.linalg.norm(residual, axis=-1)
    return {"mean": float(e.mean()), "p99": float(np.quantile(e, 0.99)), "max": float(e.max()),
            "max_by_group": {k: float(np.abs(residual[..., sl]).max()) for k, sl in S.GROUPS.items()}}
