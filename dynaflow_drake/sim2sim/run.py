"""Closed-loop sim2sim runs: the same controller, commands and seed on the MuJoCo and the Drake station.

Controllers: the DynaFlow receding-horizon planner and an Expert policy (the scenario's !Expert controller), both
in the diagram station.build_diagram makes. Metrics per run come from runner.summarize
plus the contact pattern (foot force > 0 in low_state) and base height / pitch statistics after a transient,
and two costs: `plant_realtime_factor` (simulated s per wall s, the controller's wall time taken out) and
`cpu_realtime_factor` (simulated s per CPU s of the simulating thread: the plant, the Python systems and the
controller's dispatch, but not XLA's worker threads; robust to other load on the machine).
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.expert.evaluate import GAIT_PAIRS, contact_pattern_score
from dynaflow_drake.robot import state as S
from dynaflow_drake.composition.station import build_diagram
from dynaflow_drake.composition import runner
from dynaflow_drake.robot.low_level import LOW_STATE

PLANTS = ("mujoco", "drake")
TRANSIENT_S = 1.0  # s: statistics of height, pitch and contacts skip this start (the command ramp)


def plant_scenarios(base: sc.Scenario, drake_robot: sc.DrakeGo1) -> dict[str, sc.Scenario]:
    """The base scenario on each plant: its !MujocoGo1 robot, and `drake_robot` with the same model, start and
    observation; no replay, no plots, no early stop (every run lasts the whole duration)."""
    if not isinstance(base.robot, sc.MujocoGo1):
        raise UserInputError(f"robot: expected !MujocoGo1 in the base scenario (the reference plant), got !{type(base.robot).__name__}")
    if base.robot.friction_compensation is not None:
        raise UserInputError("robot.friction_compensation: expected none in a sim-to-sim comparison (the Drake plant has "
                             "no joint friction to compensate)")
    drake_fields = {f.name for f in dataclasses.fields(sc.DrakeGo1)}
    common = {f.name: getattr(base.robot, f.name) for f in dataclasses.fields(sc.MujocoGo1) if f.name in drake_fields}
    quiet = dict(visualization=dataclasses.replace(base.visualization, replay_html=False), plots=False, stop_on_failure=False)
    return {"mujoco": dataclasses.replace(base, **quiet),
            "drake": dataclasses.replace(base, robot=dataclasses.replace(drake_robot, **common), **quiet)}


def run_once(scenario: sc.Scenario, controller: str, planner=None, expert=None) -> dict:
    """One closed-loop run of the scenario's diagram (station.build_diagram) with the DynaFlow `planner`, or, for
    controller "expert", with the scenario's controller replaced by an !Expert running `expert` (a loaded policy);
    the metrics dict (summary fields, contact and posture statistics) and its
    time series."""
    if controller == "expert":
        scenario = dataclasses.replace(scenario, controller=sc.Expert(policy=expert.source))
        built = build_diagram(scenario, progress=False, expert=expert)
        controller_ms = built.expert_system.latencies_ms
    else:
        built = build_diagram(scenario, planner=planner, progress=False)
        controller_ms = built.planner_system.latencies_ms
    cpu0 = time.thread_time()
    result = runner.simulate(built, progress=False)
    cpu_s = time.thread_time() - cpu0
    summary = runner.summarize(built, result)
    summary["controller"] = controller
    times, X = result.states()
    control_s = 1e-3 * float(np.sum(controller_ms))
    summary["plant_realtime_factor"] = result.sim_time / max(result.wall_s - control_s, 1e-9)
    summary["cpu_realtime_factor"] = result.sim_time / max(cpu_s, 1e-9)
    summary.update(_posture_contacts(built, result, times, X))
    return {"summary": summary, "time": times, "states": X}


def _posture_contacts(built, result, times: np.ndarray, X: np.ndarray) -> dict:
    """Height / pitch statistics and the contact pattern over the ticks after TRANSIENT_S (half the run if shorter)."""
    start = min(TRANSIENT_S, 0.5 * result.sim_time)
    late = times >= start
    pitch = np.degrees(S.pitch(X))
    tick_late = result.logs["time"] >= start
    contact = result.logs["low_state"][:, LOW_STATE["foot_force"]] > 0
    gait = GAITS[int(round(result.logs["command"][-1, 0]))]
    c = contact[tick_late]
    touchdowns = (c[1:] & ~c[:-1]).sum(axis=0)
    span = max(float(tick_late.sum()) * built.cfg.control_dt, 1e-9)
    return {
        "base_height_mean": float(X[late, 2].mean()), "base_height_std": float(X[late, 2].std()),
        "pitch_mean_deg": float(pitch[late].mean()), "pitch_std_deg": float(pitch[late].std()),
        "duty_factor": [float(v) for v in c.mean(axis=0)],
        "touchdowns_per_s": float(touchdowns.mean() / span),
        "feet_in_contact_mean": float(c.sum(axis=1).mean()),
        "contact_pattern_score": contact_pattern_score(c, gait) if gait in GAIT_PAIRS else None,
        "gait": gait,
    }
