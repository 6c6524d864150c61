"""Command-informative windows: where the command tells the planner something the start state does not.

A window (trajectory i, start t, horizon H, t = 0 … T−H−1) is a training window (docs/data.md), conditioned
on c = conditioning(states[i, t], gait[i, t], commands[i, t]) (dynaflow_drake.data.conditioning).
Its command gap is max_j |command_j − v_j| over j = (v_x, v_y, ω_z), where v is the velocity that
the same c holds: the body-frame base linear velocity (x, y) and the body-frame angular velocity about
z of x0 = states[i, t]. A window is command-informative when its gap exceeds `threshold` (0.2 m/s or
rad/s): the robot is not yet moving as commanded, so x0 alone cannot tell where the window goes.
The velocity is x0's own, not an average, so a gait whose velocity swings within a stride by more than
the threshold (the scripted CPG's yaw rate) counts as informative too.

The opposite case: a window that crosses a command (or gait) change after its first tick asks the planner to
foresee a change its conditioning does not hold; `constant_command_windows` marks the windows that do not.
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.robot import state as S

THRESHOLD = 0.2


def body_velocity(states: np.ndarray) -> np.ndarray:
    """(v_x, v_y, ω_z) per step (..., 3), all in the base frame, as in the conditioning vector."""
    return np.concatenate([S.body_linear_velocity(states)[..., :2], states[..., S.BASE_ANGVEL][..., 2:]], axis=-1)


def command_gap(states: np.ndarray, commands: np.ndarray, horizon: int) -> np.ndarray:
    """(N, T − H) command gap of every window of states (N, T, 37) under commands (N, T, 3)."""
    n = max(0, states.shape[1] - horizon)
    x0 = np.asarray(states[:, :n], np.float64)
    return np.abs(np.asarray(commands[:, :n], np.float64) - body_velocity(x0)).max(axis=-1)


def informative_fraction(states: np.ndarray, commands: np.ndarray, horizon: int, threshold: float = THRESHOLD) -> float:
    """Fraction of the windows whose command gap exceeds threshold (NaN if there are none)."""
    gap = command_gap(states, commands, horizon)
    return float((gap > threshold).mean()) if gap.size else float("nan")


def windows_with_change(changed: np.ndarray, horizon: int, span: int) -> np.ndarray:
    """(N, T − H) bool: True where window t holds a True of `changed` (N, T) at one of its steps t+1 … t+span."""
    n = max(0, changed.shape[1] - horizon)
    count = np.cumsum(changed, axis=1)
    return (count[:, span:span + n] - count[:, :n]) > 0


def constant_command_windows(commands, gait, horizon: int) -> np.ndarray:
    """(N, T − H) bool: True where window t's command and gait at ticks t+1 … t+H−1 (the ticks of its later
    actions) equal those at t, the tick it is conditioned on."""
    commands, gait = np.asarray(commands), np.asarray(gait)
    changed = np.zeros(gait.shape, bool)
    changed[:, 1:] = np.any(commands[:, 1:] != commands[:, :-1], axis=-1) | (gait[:, 1:] != gait[:, :-1])
    return ~windows_with_change(changed, horizon, horizon - 1)
