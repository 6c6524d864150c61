"""SAE-based diagnostics of a retargeted motion-capture trajectory (`dynaflow mocap info`): the geometric
series of dynaflow_drake.data.mocap_diagnostics plus the inverse-dynamics error under Φ per frame and group."""

from __future__ import annotations

import numpy as np

from dynaflow_drake.data.dataset import Dataset
from dynaflow_drake.data.mocap_diagnostics import series, summarize
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.eval.sae import solve_inverse_dynamics, solver_settings
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config


def mocap_diagnostics(ds: Dataset, cfg: Go1Config | None = None, trajectory: int = 0, with_sae: bool = True,
                      solver: dict | None = None, progress: bool = True) -> tuple[dict, dict]:
    """Diagnostics of one trajectory of ds: (summary dict, per-frame series incl. 'sae' and 'sae_groups' when computed).

    `solver` overrides dynaflow_drake.eval.sae's settings (iterations, tol, damping, restarts, seed, ...).
    """
    cfg = cfg or Go1Config.from_dict(ds.meta["conventions"])
    if not 0 <= trajectory < ds.n_trajectories:
        raise UserInputError(f"trajectory: expected an index in [0, {ds.n_trajectories}), got {trajectory}")
    states = ds.states[trajectory].astype(np.float64)
    ser = series(cfg, states)
    if not with_sae:
        return summarize(ser), ser
    settings = solver_settings(**(solver or {}))
    kwargs = {k: settings[k] for k in ("iterations", "tol", "damping", "precision", "restarts", "seed", "candidates")}
    u, ser["sae"] = solve_inverse_dynamics(cfg, states[:-1], states[1:], progress=progress, **kwargs)
    ser["sae_groups"] = sae_groups(cfg, states, u)
    return summarize(ser, ser["sae"], settings), ser


def sae_groups(cfg: Go1Config, states: np.ndarray, actions: np.ndarray) -> dict[str, np.ndarray]:
    """Per-transition residual norm of each state group (robot.state.GROUPS) after the actions, replayed in MuJoCo C."""
    sim = MujocoRollout(cfg)
    residual = np.stack([sim.step(x, u) for x, u in zip(states[:-1], actions)]) - states[1:]
    return {g: np.linalg.norm(residual[:, sl], axis=1) for g, sl in S.GROUPS.items()}
