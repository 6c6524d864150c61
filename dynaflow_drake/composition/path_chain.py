"""An open-loop chain's path keeping from its scenario section (controller.path_keeping), and the chain's
summary: planned against executed states, and the corridor check on the planned states."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.control.path_keeping import PathKeeper, SteeringGains, start_frame, to_start_frame
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.systems.command_source import Segment, command_at


def chain_steering(controller: sc.OpenLoopChain, x0: np.ndarray, segments: Sequence[Segment], cfg: Go1Config):
    """The chain's `steer` (systems.open_loop.chain_plans) of its path_keeping section; None: the schedule's commands."""
    keep = controller.path_keeping
    if keep is None:
        return None
    waypoints = [[1.0, 0.0]] if isinstance(keep.path, sc.StraightLine) else keep.path.points
    gains = SteeringGains(keep.heading_gain, keep.lookahead, keep.progress_gain, keep.max_yaw_rate, keep.max_speed_change)
    ticks = controller.num_actions + 1
    vx = np.array([command_at(segments, k * cfg.control_dt)[1] for k in range(ticks)])
    travelled = np.concatenate([[0.0], np.cumsum(vx) * cfg.control_dt])  # travelled[k]: the schedule's v_x to tick k
    return PathKeeper(x0, np.asarray(waypoints, dtype=float), gains,
                      lambda t: travelled[min(int(round(t / cfg.control_dt)), ticks)])


def start_frame_xy(x0: np.ndarray, X: np.ndarray) -> np.ndarray:
    """Base positions of the states X (N, 37) as [forward, left] in x0's start frame."""
    return to_start_frame(X[:, :2], *start_frame(x0))


def chain_summary(chain, X: np.ndarray) -> dict:
    """summary.json's `chain`: executed states X[k+1] (after action k) against the chained plan's states[k]
    (max state deviation, base position and xy divergence: max and at the last compared tick) and the commands."""
    n = min(len(chain.states), len(X) - 1)
    dev = np.abs(X[1 : n + 1] - chain.states[:n])
    pos = np.linalg.norm(X[1 : n + 1, :3] - chain.states[:n, :3], axis=1)
    xy = np.linalg.norm(X[1 : n + 1, :2] - chain.states[:n, :2], axis=1)
    out = {
        "num_actions": int(len(chain.actions)),
        "segments": len(chain.segment_starts),
        "compared_ticks": int(n),
        "max_state_deviation": float(dev.max()) if n else None,
        "max_base_position_deviation": float(pos.max()) if n else None,
        "final_base_position_deviation": float(pos[-1]) if n else None,
        "max_xy_divergence": float(xy.max()) if n else None,
        "final_xy_divergence": float(xy[-1]) if n else None,
    }
    c = chain.commands
    out["commanded"] = {"vx_min": float(c[:, 1].min()), "vx_max": float(c[:, 1].max()),
                        "wz_max_abs": float(np.abs(c[:, 3]).max())}
    return out
