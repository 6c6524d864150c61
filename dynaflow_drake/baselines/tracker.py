"""The Tracker baseline's second stage: a plan executed step by step by the learned inverse-dynamics model.

From x0: u_i = ID(x_i, plan state i), x_{i+1} = f(x_i, u_i) with Φ's one-step f, chaining from the
simulated state (PhysDiff-style tracking). The rollout is the result: its states are feasible by
construction and its actions are the ID model's.
"""

from __future__ import annotations

import jax
import numpy as np

from dynaflow_drake.robot import state as S


def track_plan(step, inverse_dynamics, x0: np.ndarray, plan: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(states (B, H, 37), actions (B, H, 12)) of the plans (B, H, 37) from x0 (B, 37) tracked with the ID model in f."""
    predict = jax.jit(inverse_dynamics.__call__)
    B, H = np.shape(plan)[:2]
    states, actions = np.empty((B, H, S.STATE_DIM)), np.empty((B, H, S.ACTION_DIM))
    x = np.asarray(x0, np.float64)
    for i in range(H):
        actions[:, i] = np.asarray(predict(x, np.asarray(plan[:, i])), np.float64)
        x = states[:, i] = step(x, actions[:, i])
    return states, actions
