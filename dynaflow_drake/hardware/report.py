"""summary.json of a hardware run: each phase apart (failure judged in the walk only) and the link's timing."""

from __future__ import annotations

import numpy as np

from dynaflow_drake.robot import failure
from dynaflow_drake.robot import state as S

PHASES = ("stand_up", "hold", "walk", "sit_down")


def hardware_summary(built, result) -> dict:
    """Fields that replace or join the runner's summary: `survived`, `fall_time` and `failure` of the walk phase,
    `phases` (per phase: its span in context time and the estimated base height; the walk also its speed),
    and `link` (mode, scheduling, loop timing, counters, fault events). Call after the station is closed."""
    link = built.station.interface.link_report()
    starts = link.pop("phase_starts")
    link.pop("packet_gaps", None)  # every gap, in the link's clock: for `dynaflow bench hardware --load`
    times, X = result.states("state_estimated")
    failed = S.failed(X, *failure.failure_limits(built.cfg, built.scenario.failure))
    names = [n for n in PHASES if n in starts]
    phases = {}
    for name, end in zip(names, [starts[n] for n in names[1:]] + [np.inf]):
        if name == "sit_down":  # after the diagram stopped: what the link saw
            phases[name] = {"start_s": starts[name], "duration_s": built.scenario.robot.sit_down.duration,
                            "final_joint_error_rad": link.pop("sit_down_joint_error_rad", None)}
            continue
        rows = (times >= starts[name]) & (times < end)
        phases[name] = {"start_s": starts[name], "end_s": float(min(end, times[-1])), "samples": int(rows.sum())}
        if rows.any():
            z = X[rows, 2]
            phases[name] |= {"base_height_min": float(z.min()), "base_height_max": float(z.max()),
                             "failed": bool(failed[rows].any())}
    walk = phases.get("walk", {})
    if walk.get("samples"):
        walk |= _walk_figures(times, X, failed, result.logs["command"], starts["walk"])
    survived = (not walk["failed"]) if "failed" in walk else None
    fall = walk.get("fall_time")
    reason = None if survived else ("no walk phase" if survived is None else
                                    f"fell in the walk phase at t = {fall:.3f} s" if fall is not None else "fell in the walk phase")
    return {"survived": survived, "fall_time": fall, "failure": reason, "phases": phases, "link": link}


def _walk_figures(times, X, failed, command, start: float) -> dict:
    rows = times >= start
    t, x = times[rows], X[rows]
    yaw = float(S.yaw(x[0]))
    forward = (x[-1, :2] - x[0, :2]) @ np.array([np.cos(yaw), np.sin(yaw)])
    duration = float(t[-1] - t[0])
    fell = failed[rows]
    return {"fall_time": float(t[np.argmax(fell)]) if fell.any() else None, "distance": float(forward),
            "mean_forward_speed": float(forward / duration) if duration > 0 else 0.0,
            "commanded_forward_speed": float(command[rows[:-1], 1].mean()) if rows[:-1].any() else 0.0}
