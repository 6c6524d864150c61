"""The failure judge of a closed-loop run, shared by both executors (the Drake runner and the batched executor).

A run is checked for a failed state (robot.state.failed under the scenario's criterion) at the ends of
PROGRESS_STEPS equal chunks of its duration and stops at the first check that finds one. Its outcome: survived
(no failed state up to the stop), the time of the first failed state, the lowest base height, and the distance
walked along the start heading.
"""

from __future__ import annotations

import math

import numpy as np

from dynaflow_drake.robot import state as S

PROGRESS_STEPS = 100  # simulated time advances in this many chunks (progress bar, failure check)


def check_times(duration: float) -> np.ndarray:
    """The times (PROGRESS_STEPS,) at which a run is checked for a failure: the chunk ends."""
    return np.linspace(0.0, duration, PROGRESS_STEPS + 1)[1:]


def check_ticks(duration: float, control_dt: float) -> dict[int, float]:
    """Control tick -> time of each check (the state after that many ticks is the one the check sees)."""
    out = {}
    for t in check_times(duration):
        out.setdefault(math.ceil(t / control_dt - 1e-9), float(t))
    return out


def start_frame(X: np.ndarray) -> np.ndarray:
    """(T, 2) base [forward, lateral] displacement from X[0] in the start heading's (yaw-only) frame."""
    yaw0 = float(S.yaw(X[0]))
    rot = np.array([[np.cos(yaw0), np.sin(yaw0)], [-np.sin(yaw0), np.cos(yaw0)]])
    return (X[:, :2] - X[0, :2]) @ rot.T


def outcome(times: np.ndarray, X: np.ndarray, min_height: float, min_up_z: float) -> dict:
    """survived, fall_time (None if survived), base_height_min and distance of one run's states X (T, 37) at `times`
    (T,), up to its stop."""
    failed = S.failed(X, min_height, min_up_z)
    return {"survived": bool(not failed.any()), "fall_time": float(times[np.argmax(failed)]) if failed.any() else None,
            "base_height_min": float(X[:, 2].min()), "distance": float(start_frame(X)[-1, 0])}
