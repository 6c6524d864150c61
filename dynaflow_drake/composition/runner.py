"""Run a built diagram (see station.build_diagram), summarize it, and write a run's outputs atomically.

Divergence is a failure: a non-finite state (the MuJoCo plant makes its state NaN on a step MuJoCo warns
about, physics.instability) stops the run at the next progress chunk, the logs end at the last finite tick,
and summary.json says `"survived": false, "failure": "physics diverged at t = ..."`; MuJoCo's messages go
to the run's folder (mujoco_log.txt), never to the current directory.
"""

from __future__ import annotations

import dataclasses
import io
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from tqdm import tqdm

from dynaflow_drake.composition.path_chain import chain_summary, start_frame_xy
from dynaflow_drake.control import judge
from dynaflow_drake.disturbances import push
from dynaflow_drake.hardware.report import hardware_summary
from dynaflow_drake.hardware.station import hardware_simulator_config
from dynaflow_drake.io import write_bytes_atomic, write_json_atomic
from dynaflow_drake.physics import instability
from dynaflow_drake.robot import failure
from dynaflow_drake.robot import state as S
from dynaflow_drake.systems import visualization as vis
from dynaflow_drake.systems.planner_system import STATUS


@dataclasses.dataclass
class RunResult:
    """Per-tick logs (row k: what the plant's step k used), the final values, and timing."""

    logs: dict[str, np.ndarray]
    final: dict[str, np.ndarray]
    sim_time: float
    wall_s: float
    stopped_early: bool
    planner_status: dict[str, int] | None
    html: str | None
    diverged_at: float | None = None  # the time of the step that gave a non-finite state (the run's last finite state)
    physics_messages: list[str] = dataclasses.field(default_factory=list)  # MuJoCo's warnings during the run

    def states(self, channel: str = "true_state") -> tuple[np.ndarray, np.ndarray]:
        """Times (N+1,) and states (N+1, 37) at every tick and at the end (channel falls back to state_estimated)."""
        if channel not in self.logs:
            channel = "state_estimated"
        return np.append(self.logs["time"], self.sim_time), np.vstack([self.logs[channel], self.final[channel]])


def simulate(built, duration: float | None = None, progress: bool = True, live: bool = False) -> RunResult:
    """Advance the diagram for `duration` (default: the scenario's), recording meshcat if the diagram has one.
    With stop_on_failure, the run stops at the first progress chunk that ends in a failed state. A hardware
    station runs with its own (real-time) simulator settings and is closed afterwards."""
    scenario = built.scenario
    duration = scenario.duration if duration is None else duration
    sim = Simulator(built.diagram)
    sim.set_target_realtime_rate(scenario.target_realtime_rate)
    if not built.is_sim:
        ApplySimulatorConfig(hardware_simulator_config(scenario.robot), sim)
    recording = built.meshcat is not None
    if recording:
        vis.start_recording(built.meshcat, scenario.visualization.publish_period or built.cfg.control_dt, live)
    context = sim.get_context()
    instability.take_messages()  # drop those of earlier work in this process
    t0 = time.perf_counter()
    try:
        stopped = _advance(sim, built, duration, progress)
    finally:
        if hasattr(built.station, "close"):  # the hardware link
            built.station.close()
    wall = time.perf_counter() - t0
    status = None
    if built.planner_system is not None:
        values = built.planner_system.GetOutputPort("status").Eval(built.planner_system.GetMyContextFromRoot(context))
        status = {name: int(v) for name, v in zip(STATUS, values)}
    logs, final = built.logger.logs(context), built.logger.current(context)
    logs, final, sim_time, diverged_at = _cut_at_divergence(logs, final, context.get_time(), _state_channel(logs))
    html = None
    if recording:
        channel = _state_channel(logs)
        vis.frame_camera(built.meshcat, np.vstack([logs[channel], final[channel][None]])[:, S.BASE_POS])
        html = vis.finish_recording(built.meshcat)
    return RunResult(logs, final, sim_time, wall, stopped or diverged_at is not None, status, html, diverged_at,
                     instability.take_messages())


def _state_channel(logs: dict) -> str:
    return "true_state" if "true_state" in logs else "state_estimated"


def _cut_at_divergence(logs: dict, final: dict, sim_time: float, channel: str):
    """(logs, final, sim_time, diverged_at): unchanged if every state is finite, else ending at the last finite
    state (its row becomes `final`), whose step diverged: diverged_at is its time."""
    states = np.vstack([logs[channel], final[channel][None]])
    bad = ~np.isfinite(states).all(axis=1)
    if not bad.any():
        return logs, final, sim_time, None
    c = int(np.argmax(bad))  # >= 1: the initial state is finite
    times = np.append(logs["time"], sim_time)
    rows = {k: np.vstack([v, final[k][None]]) for k, v in logs.items() if k != "time"}
    cut = {"time": times[: c - 1], **{k: v[: c - 1] for k, v in rows.items()}}
    return cut, {k: v[c - 1] for k, v in rows.items()}, float(times[c - 1]), float(times[c - 1])


def _advance(sim, built, duration: float, progress: bool) -> bool:
    """AdvanceTo each of the failure judge's check times with a progress bar; True if stopped early by a failure."""
    height, up_z = failure.failure_limits(built.cfg, built.scenario.failure)
    station_context = built.station.GetMyContextFromRoot(sim.get_context())
    state_port = built.station.GetOutputPort("true_state" if built.is_sim else "state_estimated")
    sim.Initialize()
    with tqdm(total=duration, desc="simulating", unit="sim s", disable=not progress,
              bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]") as bar:
        for target in judge.check_times(duration):  # the failure judge's checks (control.judge)
            sim.AdvanceTo(float(target))
            bar.update(float(target) - bar.n)
            x = np.asarray(state_port.Eval(station_context))
            if not np.isfinite(x).all():  # diverged: nothing after this is physics
                return True
            if built.scenario.stop_on_failure and S.failed(x, height, up_z):
                return True
    return False


def _percentile(values, q):
    return float(np.percentile(values, q)) if len(values) else None


def summarize(built, result: RunResult) -> dict:
    """summary.json: survival, distance and speed in the start frame, timing, planner and push facts."""
    scenario, cfg = built.scenario, built.cfg
    times, X = result.states()
    height, up_z = failure.failure_limits(built.cfg, built.scenario.failure)
    judged = judge.outcome(times, X, height, up_z, result.diverged_at)  # X: finite (the logs end before a divergence)
    rel = judge.start_frame(X)  # [forward, lateral] in the start frame
    duration = result.sim_time
    command = result.logs["command"]
    v_body = S.body_linear_velocity(X[:-1])[:, 0]
    latencies = built.planner_system.latencies_ms if built.planner_system is not None else (
        built.chain.latencies_ms if built.chain is not None else [])
    summary = {
        "scenario": scenario.description,
        "controller": type(scenario.controller).__name__,
        "survived": judged["survived"],
        "fall_time": judged["fall_time"],
        "failure": judged["failure"],
        "stopped_early": result.stopped_early,
        "duration": duration,
        "requested_duration": scenario.duration,
        "distance": judged["distance"],
        "lateral_deviation": float(np.abs(rel[:, 1]).max()),
        "mean_forward_speed": float(rel[-1, 0] / duration) if duration > 0 else 0.0,  # finite: the logs end before a divergence
        "commanded_forward_speed": float(command[:, 1].mean()) if len(command) else 0.0,
        "forward_speed_rmse": float(np.sqrt(np.mean((v_body - command[:, 1]) ** 2))) if len(command) else None,
        "base_height_min": judged["base_height_min"],
        "base_height_max": float(X[:, 2].max()),
        "max_abs_pitch_deg": float(np.degrees(np.abs(S.pitch(X)).max())),
        "realtime_factor": duration / result.wall_s if result.wall_s > 0 else None,
        "wall_time_s": result.wall_s,
        "build_time_s": built.build_s,
        "planner_calls": len(latencies),
        "planner_latency_ms_p50": _percentile(latencies, 50),
        "planner_latency_ms_p95": _percentile(latencies, 95),
        "planner_status": result.planner_status,
        "planner_warm_up_ms": getattr(built.planner_system, "warm_up_ms", None),
        "checkpoint": str(built.checkpoint) if built.checkpoint is not None else None,
        "pushes": [push.record(p) for p in built.pushes],
        "model": cfg.model_path,
    }
    if built.chain is not None:
        summary["chain"] = chain_summary(built.chain, X)
    if scenario.corridor is not None:
        summary["corridor"] = _corridor_summary(rel, scenario.corridor.length, scenario.corridor.width)
        if built.chain is not None:  # the same check on the chained plan's states, from the initial state
            planned = start_frame_xy(built.x0, np.vstack([built.x0, built.chain.states]))
            summary["corridor_planned"] = _corridor_summary(planned, scenario.corridor.length, scenario.corridor.width)
    if not built.is_sim:  # phases judged apart (survived: the walk) and the link's timing

        summary.update(hardware_summary(built, result))
    return summary


def _corridor_summary(rel: np.ndarray, length: float, width: float) -> dict:
    """Whether the base stayed within ±width/2 of the start line until it had gone `length` forward."""
    reached = rel[:, 0] >= length
    until = int(np.argmax(reached)) + 1 if reached.any() else len(rel)
    inside = bool((np.abs(rel[:until, 1]) <= width / 2).all())
    return {"length": length, "width": width, "reached_end": bool(reached.any()), "stayed_inside": inside,
            "passed": bool(reached.any() and inside), "max_lateral": float(np.abs(rel[:until, 1]).max())}


def write_outputs(out: Path, built, result: RunResult, summary: dict, scenario_yaml: str) -> dict[str, Path]:
    """Write scenario.yaml, summary.json, log.npz, replay.html, plots.png and MuJoCo's messages if there were any
    (mujoco_log.txt), each atomically; return the paths."""
    from dynaflow_drake.composition.plots import plot_run  # matplotlib: only when plots are written

    out = Path(out)
    files = {"scenario": out / "scenario.yaml", "summary": out / "summary.json", "log": out / "log.npz"}
    blobs = {"scenario": scenario_yaml.encode()}
    buf = io.BytesIO()
    np.savez_compressed(buf, **result.logs, **{f"final_{k}": v for k, v in result.final.items()})
    blobs["log"] = buf.getvalue()
    if result.html is not None:
        files["replay"], blobs["replay"] = out / "replay.html", result.html.encode()
    if built.scenario.plots:
        files["plots"], blobs["plots"] = out / "plots.png", plot_run(built, result)
    if result.physics_messages:
        files["mujoco_log"] = out / "mujoco_log.txt"
        blobs["mujoco_log"] = "".join(m + "\n" for m in result.physics_messages).encode()
    for key, data in blobs.items():
        write_bytes_atomic(files[key], data)
    write_json_atomic(files["summary"], summary)
    return files
