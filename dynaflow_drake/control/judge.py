"""The failure judge of a closed-loop run, shared by both executors (the Drake runner and the batched executor).

A run is checked for a failed state (robot.state.failed under the scenario's criterion) at the ends of
PROGRESS_STEPS equal chunks of its duration and stops at the first check that finds one. A non-finite state (the
physics diverged: MuJoCo's and MJX's states turn NaN) is a failure too, and the figures come from the finite states
before it. Its outcome: survived (no failed state up to the stop), the time of the first failed state (of the last
finite state, for a divergence), why it failed, the lowest base height, and the distance walked along the start
heading.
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


def diverged_reason(t: float) -> str:
    return f"physics diverged at t = {t:.3f} s"


def outcome(times: np.ndarray, X: np.ndarray, min_height: float, min_up_z: float,
            diverged_at: float | None = None) -> dict:
    """survived, fall_time (None if survived), failure (why: None if survived), base_height_min and distance of one
    run's finite states X (T, 37) at `times` (T,), up to its stop; `diverged_at`: the time of the last finite state
    when the step after it diverged (the Drake runner's logs end there)."""
    failed = S.failed(X, min_height, min_up_z)
    if diverged_at is not None:
        fall_time, reason = float(diverged_at), diverged_reason(diverged_at)
    elif failed.any():
        k = int(np.argmax(failed))
        fall_time = float(times[k])
        reason = (f"base height {X[k, 2]:.3f} m < {min_height:g} m at t = {fall_time:.3f} s" if X[k, 2] < min_height else
                  f"base tilted (up-z {float(S.base_up_z(X[k])):.2f} < {min_up_z:g}) at t = {fall_time:.3f} s")
    else:
        fall_time = reason = None
    return {"survived": reason is None, "fall_time": fall_time, "failure": reason,
            "base_height_min": float(X[:, 2].min()), "distance": float(start_frame(X)[-1, 0])}


def trials(X: np.ndarray, stop: np.ndarray, t_end: np.ndarray, dt: float, min_height: float, min_up_z: float) -> tuple:
    """The batched executor's judge: each trial's (survived, fall_time, base_height_min, distance, failure) from its
    states X (B, K+1, 37) up to tick stop[b] (t_end[b]: when it stopped), as the Drake runner judges them; a
    non-finite state (MJX's physics diverged) is a failure, and the figures come from the finite states before it."""
    B = len(X)
    finite = np.isfinite(X).all(axis=-1)  # MJX's state turns NaN when its physics diverges, and stays so
    fell = S.failed(X, min_height, min_up_z)  # False for a NaN state
    failed = fell | ~finite
    survived = np.array([not failed[b, : stop[b] + 1].any() for b in range(B)])
    first_bad = np.where(finite.all(axis=1), X.shape[1], np.argmin(finite, axis=1))
    diverged = (first_bad <= stop) & (first_bad < np.where(fell.any(axis=1), np.argmax(fell, axis=1), X.shape[1]))
    fall = [None if survived[b] else float((first_bad[b] - 1) * dt) if diverged[b] else min(int(np.argmax(failed[b])) * dt, float(t_end[b]))
            for b in range(B)]  # a divergence: the time of the step that gave the first non-finite state, as on Drake
    failure = [None if survived[b] else diverged_reason(fall[b]) if diverged[b] else f"fell at t = {fall[b]:.3f} s"
               for b in range(B)]
    last = np.minimum(np.minimum(stop, X.shape[1] - 1), first_bad - 1)  # the last finite state judged
    hmin = np.array([X[b, : last[b] + 1, 2].min() for b in range(B)], dtype=float)
    distance = np.array([start_frame(X[b, : last[b] + 1])[-1, 0] for b in range(B)], dtype=float)
    return survived, fall, hmin, distance, failure
