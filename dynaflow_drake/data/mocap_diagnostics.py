"""How infeasible a (retargeted) state trajectory is: SAE under Φ, foot penetration, pitch oscillation and the
foot-contact sequence; a plot of them over time and a meshcat replay of the kinematic motion.

Foot clearance = height of the lowest point of each foot sphere (centre z - radius, from MuJoCo
kinematics of the project's model) above the floor plane; penetration = max(0, -min over feet).
A foot is in contact when its clearance is below CONTACT_CLEARANCE. Pitch is robot.state.pitch
(positive nose-down); its oscillation is reported peak to peak.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np
from matplotlib.figure import Figure

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import png_bytes, write_bytes_atomic
from dynaflow_drake.physics.model import foot_geom_ids, load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import LEGS, Go1Config

CONTACT_CLEARANCE = 0.01  # m: a foot sphere this close to the floor (or below it) counts as touching
PLOT_DPI = 120


def floor_height(m: mujoco.MjModel) -> float:
    """z of the model's floor (its single plane geom)."""
    planes = np.nonzero(m.geom_type == mujoco.mjtGeom.mjGEOM_PLANE)[0]
    if len(planes) != 1:
        raise UserInputError(f"model: expected one floor plane geom, found {len(planes)}")
    return float(m.geom_pos[planes[0], 2])


def foot_clearance(cfg: Go1Config, states: np.ndarray) -> np.ndarray:
    """(T, 4) height of each foot sphere's lowest point above the floor (negative: penetration), legs in LEGS order."""
    m = load_model(cfg)
    d = mujoco.MjData(m)
    feet = foot_geom_ids(m)
    radius = m.geom_size[feet, 0]
    floor = floor_height(m)
    out = np.empty((len(states), len(feet)))
    for t, x in enumerate(np.asarray(states, dtype=np.float64)):
        d.qpos[:] = x[: S.NQ]
        mujoco.mj_kinematics(m, d)
        out[t] = d.geom_xpos[feet, 2] - radius - floor
    return out


def touchdowns(contacts: np.ndarray) -> list[tuple[int, str]]:
    """(frame, leg) of every touchdown (contact False -> True) in time order; ties in LEGS order."""
    start = contacts[1:] & ~contacts[:-1]
    return [(int(t) + 1, LEGS[leg]) for t, leg in zip(*np.nonzero(start))]


def series(cfg: Go1Config, states: np.ndarray) -> dict[str, np.ndarray]:
    """Per-frame time, foot clearance (T, 4), penetration (T,), pitch in degrees (T,) and contacts (T, 4)."""
    clearance = foot_clearance(cfg, states)
    return {"time": np.arange(len(states)) * cfg.control_dt, "clearance": clearance,
            "penetration": np.maximum(0.0, -clearance.min(axis=1)), "pitch_deg": np.degrees(S.pitch(np.asarray(states))),
            "contacts": clearance < CONTACT_CLEARANCE}


def summarize(ser: dict[str, np.ndarray], sae_values: np.ndarray | None = None, solver: dict | None = None) -> dict:
    """JSON-able figures from `series` (and per-transition SAE values, if computed)."""
    pen, pitch, contacts, clearance = ser["penetration"], ser["pitch_deg"], ser["contacts"], ser["clearance"]
    worst = int(np.argmax(pen))
    order = touchdowns(contacts)
    out = {
        "n_steps": int(len(pen)), "duration_s": float(ser["time"][-1]),
        "penetration": {"max_m": float(pen.max()), "frame": worst, "leg": LEGS[int(np.argmin(clearance[worst]))],
                        "mean_m": float(pen.mean()), "frames_penetrating_fraction": float((pen > 0).mean())},
        "pitch": {"min_deg": float(pitch.min()), "max_deg": float(pitch.max()), "mean_deg": float(pitch.mean()),
                  "peak_to_peak_deg": float(pitch.max() - pitch.min())},
        "contacts": {"clearance_threshold_m": CONTACT_CLEARANCE,
                     "duty_factor": {leg: float(contacts[:, i].mean()) for i, leg in enumerate(LEGS)},
                     "flight_fraction": float((~contacts.any(axis=1)).mean()),
                     "touchdown_sequence": " ".join(leg for _, leg in order), "touchdowns": order},
        "sae": None,
    }
    if sae_values is not None:
        out["sae"] = {"mean": float(np.mean(sae_values)), "median": float(np.median(sae_values)),
                      "max": float(np.max(sae_values)), "min": float(np.min(sae_values)), "n_transitions": int(len(sae_values)),
                      "solver": solver}
        if "sae_groups" in ser:
            out["sae"]["group_mean"] = {g: float(v.mean()) for g, v in ser["sae_groups"].items()}
    return out


def plot_diagnostics(ser: dict[str, np.ndarray], path, title: str = "") -> None:
    """PNG (atomic write): foot clearance and penetration, pitch, contacts and (if present) SAE over time."""
    has_sae = "sae" in ser
    fig = Figure(figsize=(9, 9 if has_sae else 7), constrained_layout=True)
    ax = fig.subplots(4 if has_sae else 3, 1, sharex=True)
    t = ser["time"]
    for i, leg in enumerate(LEGS):
        ax[0].plot(t, 100 * ser["clearance"][:, i], lw=0.8, label=leg)
    ax[0].fill_between(t, 0, -100 * ser["penetration"], color="tab:red", alpha=0.3, label="penetration")
    ax[0].axhline(0, color="black", lw=0.8)
    ax[0].set_ylabel("foot clearance (cm)")
    ax[0].legend(loc="upper right", ncol=5, fontsize="small")
    ax[1].plot(t, ser["pitch_deg"])
    ax[1].set_ylabel("pitch (deg, + nose down)")
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    for i in range(len(LEGS)):
        on = t[ser["contacts"][:, i]]
        ax[2].broken_barh([(s, dt) for s in on], (i - 0.4, 0.8), color="black")
    ax[2].set_yticks(range(len(LEGS)), LEGS)
    ax[2].invert_yaxis()
    ax[2].set_ylabel("contact")
    if has_sae:
        ax[3].plot(t[1:], ser["sae"], ".-")
        ax[3].set_ylabel("SAE (transition into t)")
    ax[-1].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    write_bytes_atomic(Path(path), png_bytes(fig, dpi=PLOT_DPI))


def replay_html(cfg: Go1Config, states: np.ndarray, dt: float | None = None, host: str = "localhost") -> str:
    """A self-contained meshcat HTML replay of the kinematic motion (the Drake Go1 model's geometry posed per frame)."""
    from pydrake.geometry import Meshcat, MeshcatParams, MeshcatVisualizer, MeshcatVisualizerParams, Role  # pydrake: only for the replay HTML
    from pydrake.systems.framework import DiagramBuilder  # pydrake: only for the replay HTML

    from dynaflow_drake.data.retarget import DrakeGo1, quiet_drake  # pydrake: only for the replay HTML

    dt = cfg.control_dt if dt is None else dt
    builder = DiagramBuilder()
    kin = DrakeGo1(cfg, builder)
    with quiet_drake():  # the floor is a half space, which meshcat does not draw (its grid marks z = 0)
        meshcat = Meshcat(MeshcatParams(host=host))
        vis = MeshcatVisualizer.AddToBuilder(builder, kin.scene_graph, meshcat, MeshcatVisualizerParams(role=Role.kIllustration))
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        plant_context = kin.plant.GetMyMutableContextFromRoot(context)
        vis_context = vis.GetMyContextFromRoot(context)
        vis.StartRecording(set_transforms_while_recording=False)
        for i, x in enumerate(np.asarray(states, dtype=np.float64)):
            context.SetTime(i * dt)
            kin.plant.SetPositions(plant_context, kin.to_drake_q(x[: S.NQ]))
            vis.ForcedPublish(vis_context)
        vis.StopRecording()
        vis.PublishRecording()
        return meshcat.StaticHtml()


def write_replay(cfg: Go1Config, states: np.ndarray, path, dt: float | None = None) -> None:
    """replay_html written atomically to path."""
    write_bytes_atomic(Path(path), replay_html(cfg, states, dt).encode())
