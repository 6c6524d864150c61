"""Plan-level path keeping for open-loop chains (pure numpy): the command of a chain's next segment from the
previous segment's planned end state, so that the chained plan follows a path instead of a fixed command.

The path is a polyline in the start frame (origin at the chain's first base position, x along its start heading):
the origin, then the waypoints (a straight line: one point ahead); its first leg extends backwards and its last
leg forwards without end. From the planned state's base position p and yaw psi, against the nearest leg (tangent
heading psi_p, signed cross-track error e, + left; along-track position s measured along the legs):

    omega_z = omega_z(schedule) - heading_gain * wrap(psi - psi_p + atan2(e, lookahead))   (aim `lookahead` m ahead)
    v_x     = v_x(schedule)     + progress_gain * (s_ref(t) - s),   s_ref(t) = the schedule's v_x integrated to t

omega_z clipped to +-max_yaw_rate, the change of v_x to +-max_speed_change (v_x >= 0); v_y stays the schedule's. No measured state enters: the chain is still open loop.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from dynaflow_drake.robot import state as S


@dataclasses.dataclass(frozen=True)
class SteeringGains:
    """Gains (rad/s per rad, m, m/s per m) and command limits (rad/s, m/s) of the path-keeping law."""

    heading_gain: float
    lookahead: float
    progress_gain: float
    max_yaw_rate: float
    max_speed_change: float


def wrap(angle):
    """Angle(s) wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2 * np.pi) - np.pi


def start_frame(x0: np.ndarray) -> tuple[np.ndarray, float]:
    """(base xy, yaw) of a state: the origin and heading of the start frame."""
    return np.asarray(x0[:2], dtype=float), float(S.yaw(np.asarray(x0, dtype=float)))


def to_start_frame(xy: np.ndarray, origin: np.ndarray, yaw0: float) -> np.ndarray:
    """World xy (..., 2) in the start frame [forward, left]."""
    c, s = np.cos(yaw0), np.sin(yaw0)
    d = np.asarray(xy, dtype=float) - origin
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def path_errors(vertices: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    """(cross-track error e, + left; tangent heading psi_p; along-track position s) of the point p (2,) against the
    polyline `vertices` (P >= 2, 2), its first leg extended backwards and its last one forwards."""
    legs = np.diff(vertices, axis=0)
    lengths = np.linalg.norm(legs, axis=1)
    starts = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
    best = None
    for i, (a, leg, n) in enumerate(zip(vertices[:-1], legs, lengths)):
        lo, hi = (-np.inf if i == 0 else 0.0), (np.inf if i == len(legs) - 1 else 1.0)
        t = float(np.clip(np.dot(p - a, leg) / n**2, lo, hi))
        d = p - (a + t * leg)
        dist = float(np.hypot(*d))
        if best is None or dist < best[0]:
            cross = float((leg[0] * d[1] - leg[1] * d[0]) / n)
            best = (dist, cross, float(np.arctan2(leg[1], leg[0])), starts[i] + t * n)
    return best[1], best[2], best[3]


class PathKeeper:
    """steer(t, command, x) -> the command (4,) [gait, v_x, v_y, omega_z] for a segment that starts at time t from the
    planned state x, given the schedule's `command` there; `progress(t)`: the schedule's v_x integrated to t."""

    def __init__(self, x0: np.ndarray, waypoints: np.ndarray, gains: SteeringGains, progress):
        self.origin, self.yaw0 = start_frame(x0)
        self.vertices = np.vstack([np.zeros((1, 2)), np.asarray(waypoints, dtype=float).reshape(-1, 2)])
        self.gains, self.progress = gains, progress

    def __call__(self, t: float, command: np.ndarray, x: np.ndarray) -> np.ndarray:
        g = self.gains
        p = to_start_frame(x[:2], self.origin, self.yaw0)
        e, psi_path, s = path_errors(self.vertices, p)
        heading_error = wrap(float(S.yaw(np.asarray(x, dtype=float))) - self.yaw0 - psi_path + np.arctan2(e, g.lookahead))
        out = np.array(command, dtype=float)
        out[1] = max(out[1] + np.clip(g.progress_gain * (self.progress(t) - s), -g.max_speed_change, g.max_speed_change), 0.0)
        out[3] = np.clip(out[3] - g.heading_gain * heading_error, -g.max_yaw_rate, g.max_yaw_rate)
        return out
