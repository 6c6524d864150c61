"""Recovery data: the expert continues from states another controller visited (e.g. the planner in closed loop).

The PPO expert's carry is its gait-clock phase and last action. A foreign state has neither, so each start
state gets the last action the other controller applied and a phase recovered from the state: `phases`
candidate clock phases are each continued for `probe_steps` control steps, and the one whose continuation
stays up and tracks the command best (squared body-velocity error, v_x, v_y, ω_z) is kept. The chosen phase
is continued for the whole recording; continuations that fall are dropped (counted), the rest are ordinary
trajectories (states, commands, gait, actions) that mix into training (flow.config.TrainConfig.mix_fraction).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from dynaflow_drake.data.generate import rollout_function
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config

FALL_SCORE = 1e6


def phase_scores(X: np.ndarray, commands: np.ndarray, min_height: float, min_up_z: float) -> np.ndarray:
    """(B,) the squared body-velocity error against the command over the probe (FALL_SCORE if a state failed)."""
    v = S.body_linear_velocity(X)[..., :2]
    err = ((v - commands[..., :2]) ** 2).sum(-1) + (X[..., S.BASE_ANGVEL][..., 2] - commands[..., 2]) ** 2
    score = err.mean(axis=1)
    return np.where(S.failed(X, min_height, min_up_z).any(axis=1), FALL_SCORE, score)


def continue_with_expert(expert, cfg: Go1Config, x0: np.ndarray, last_action: np.ndarray, commands: np.ndarray,
                         gait: np.ndarray, phases: int = 12, probe_steps: int = 25, batch: int = 256) -> dict:
    """Expert continuations of N start states x0 (N, 37) with the commands (N, T, 3) and gait ids (N, T) of each
    step. Returns the arrays of the continuations that stayed up (states (M, T, 37), commands, gait, actions),
    `kept` (N,) bool and `phase` (N,) the recovered clock phase of each start."""
    n, steps = len(x0), commands.shape[1]
    if not 1 <= probe_steps <= steps:
        raise ValueError(f"continue_with_expert: expected 1 <= probe_steps <= {steps}, got {probe_steps}")
    height, up_z = cfg.fail_height_tracking, cfg.fail_min_up_z
    candidates = np.arange(phases) / phases
    rows = np.repeat(np.arange(n), phases)
    X, _ = _run(expert, cfg, x0[rows], last_action[rows], np.tile(candidates, n), commands[rows, :probe_steps],
                gait[rows, :probe_steps], batch)
    scores = phase_scores(X, commands[rows, :probe_steps], height, up_z).reshape(n, phases)
    phase = candidates[np.argmin(scores, axis=1)]
    X, U = _run(expert, cfg, x0, last_action, phase, commands, gait, batch)
    kept = ~S.failed(X, height, up_z).any(axis=1)
    return {"states": X[kept], "commands": commands[kept].astype(np.float32), "gait": gait[kept].astype(np.int32),
            "actions": U[kept], "kept": kept, "phase": phase}


def _run(expert, cfg, x0, last_action, phase, commands, gait, batch):
    """The expert from x0 with the given carry, in fixed-size padded batches (one compile per probe length)."""
    run = rollout_function(expert, cfg)
    out_x, out_u = [], []
    for start in range(0, len(x0), batch):
        idx = np.arange(start, min(start + batch, len(x0)))
        pad = np.concatenate([idx, np.repeat(idx[-1:], batch - len(idx))])
        carry = {"phase": jnp.asarray(phase[pad], jnp.float32), "last_action": jnp.asarray(last_action[pad], jnp.float32)}
        X, U = run(jnp.asarray(x0[pad], jnp.float32), jnp.asarray(commands[pad], jnp.float32),
                   jnp.asarray(gait[pad], jnp.int32), carry)
        out_x.append(np.asarray(X)[: len(idx)])
        out_u.append(np.asarray(U)[: len(idx)])
    return np.concatenate(out_x), np.concatenate(out_u)
