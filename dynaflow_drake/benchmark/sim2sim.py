"""`dynaflow bench drake-plant`: cost and fidelity of Drake plant settings in one scenario.

Per !DrakeGo1 setting: closed-loop runs of the scenario's DynaFlow controller, `repeats` times (the same
deterministic run: survival and distance; realtime factor of the whole loop and of the plant alone, i.e.
without the planner's wall time, best of the repeats, as other load on the machine only slows a run down;
the machine's 1-minute load average is recorded with each row),
and the one-step gap over the same expert transitions against (a) the same setting at the reference time
step (the discretization error) and (b) MuJoCo.
"""

from __future__ import annotations

import dataclasses
import os

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.sim2sim import gap as G
from dynaflow_drake.sim2sim.run import plant_scenarios, run_once

_STIFF, _SOFT = "static_penetration: 0.0001", "static_penetration: 0.001"  # MuJoCo's keyframe penetration; the default
DEFAULT_SETTINGS = tuple(f"{{{', '.join(fields)}}}" for fields in (
    ("discrete_contact_approximation: lagged", _STIFF, "time_step: 0.001"),
    ("discrete_contact_approximation: lagged", _STIFF, "time_step: 0.002"),
    ("discrete_contact_approximation: lagged", _STIFF, "time_step: 0.005"),
    ("discrete_contact_approximation: sap", _STIFF, "time_step: 0.001"),
    ("discrete_contact_approximation: sap", _STIFF, "time_step: 0.002"),
    ("discrete_contact_approximation: sap", _SOFT, "time_step: 0.0005"),
    ("discrete_contact_approximation: sap", _SOFT, "time_step: 0.001"),
    ("discrete_contact_approximation: sap", _SOFT, "time_step: 0.002"),
    ("discrete_contact_approximation: sap", _SOFT, "time_step: 0.005"),
    ("discrete_contact_approximation: sap", _SOFT, "time_step: 0.002", "motor_pd: explicit"),
    ("discrete_contact_approximation: sap", _SOFT, "time_step: 0.001", "contact_model: hydroelastic"),
    ("discrete_contact_approximation: sap", _SOFT, "time_step: 0.002", "contact_model: hydroelastic"),
))
GROUPS_SHOWN = ("base_velocity", "joint_velocity")


def drake_robot(scenario_path, text: str, overrides=()) -> sc.DrakeGo1:
    """A !DrakeGo1 entry from a YAML mapping of its fields, checked."""
    robot = sc.load_scenario(scenario_path, scenario_text="{robot: !DrakeGo1 " + text + "}", overrides=overrides).robot
    robot.validate(f"--settings {text}")
    return robot


def describe(robot: sc.DrakeGo1) -> str:
    """The plant settings of a !DrakeGo1 entry, in one line."""
    return (f"{robot.contact_model}, {robot.discrete_contact_approximation}, {robot.time_step * 1e3:g} ms, "
            f"δ {robot.static_penetration * 1e3:g} mm, {robot.motor_pd} PD")


def bench(scenario_path, settings: list[str], reference_dt: float, expert, planner, episodes: int, steps: int,
          overrides=(), repeats: int = 1, log=print) -> list[dict]:
    """One row per setting: the setting, closed-loop summary fields and the two one-step gaps (per group)."""
    base = sc.load_scenario(scenario_path, overrides=overrides)
    cfg = sc.robot_config(base)
    X, U = G.expert_transitions(expert, cfg, episodes, steps)
    next_mj = G.mujoco_next(X, U, cfg)
    references, rows = {}, []
    for text in settings:
        robot = drake_robot(scenario_path, text, overrides)
        scenario = plant_scenarios(base, robot)["drake"]
        runs = [run_once(scenario, "dynaflow", planner=planner)["summary"] for _ in range(repeats)]
        summary = {**runs[0], **{k: max(r[k] for r in runs) for k in ("realtime_factor", "plant_realtime_factor", "cpu_realtime_factor")}}
        next_drake, _ = G.drake_next(X, U, robot, cfg)
        ref_robot = dataclasses.replace(robot, time_step=reference_dt)
        key = repr(ref_robot)
        if key not in references:
            references[key] = G.drake_next(X, U, ref_robot, cfg)[0]
        row = {"setting": describe(robot), "transitions": len(X), "load_average_1min": os.getloadavg()[0],
               **{k: summary[k] for k in ("survived", "distance", "mean_forward_speed", "realtime_factor", "plant_realtime_factor",
                                          "cpu_realtime_factor")},
               "gap_to_reference": G.group_gap(X, references[key], next_drake), "gap_to_mujoco": G.group_gap(X, next_mj, next_drake)}
        rows.append(row)
        log(f"[bench drake-plant] {row['setting']}: realtime factor {row['cpu_realtime_factor']:.2f} (CPU), "
            f"{row['plant_realtime_factor']:.2f} (wall), distance {row['distance']:.2f} m")
    return rows


def table(rows: list[dict], reference_dt: float) -> str:
    """Markdown: cost, closed-loop outcome and the velocity gaps per setting."""
    head = "| setting | CPU RTF | plant RTF | loop RTF | survived | distance (m) | " + " | ".join(
        f"{g} gap to {reference_dt * 1e3:g} ms | {g} gap to MuJoCo" for g in GROUPS_SHOWN) + " |"
    lines = [head, "|---|" + "---:|" * (5 + 2 * len(GROUPS_SHOWN))]
    for r in rows:
        gaps = " | ".join(f"{r['gap_to_reference'][g]['rms_gap']:.3f} | {r['gap_to_mujoco'][g]['rms_gap']:.3f}" for g in GROUPS_SHOWN)
        costs = " | ".join(f"{r[k]:.2f}" for k in ("cpu_realtime_factor", "plant_realtime_factor", "realtime_factor"))
        lines.append(f"| {r['setting']} | {costs} | {r['survived']} | "
                     f"{r['distance']:.2f} | {gaps} |")
    return "\n".join(lines)
