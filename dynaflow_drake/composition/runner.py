"""Run a built diagram (see station.build_diagram), summarize it, and write a run's outputs atomically."""

from __future__ import annotations

import dataclasses
import io
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from tqdm import tqdm

from dynaflow_drake.composition.path_chain import chain_summary, start_frame_xy
from dynaflow_drake.hardware.report import hardware_summary
from dynaflow_drake.hardware.station import hardware_simulator_config
from dynaflow_drake.io import write_bytes_atomic, write_json_atomic
from dynaflow_drake.robot import failure
from dynaflow_drake.robot import state as S
from dynaflow_drake.systems import visualization as vis
from dynaflow_drake.systems.planner_system import STATUS

PROGRESS_STEPS = 100  # simulated time advances in this many chunks (progress bar, failure check)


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

    def states(self, channel: str = "true_state") -> tuple[np.ndarray, np.ndarray]:
        """Times (N+1,) and states (N+1, 37) at every tick and at the end (channel falls back to state_estimated)."""
        if channel not in self.logs:
            channel = "state_estimated"
        return np.append(self.logs["time"], self.sim_time), np.vstack([self.logs[channel], self.final[channel]])


def failure_limits(built) -> tuple[float, float]:
    """(min base height, min up-z) of the built scenario's failure criterion (robot.failure)."""
    return failure.failure_limits(built.cfg, built.scenario.failure)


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
    html = None
    if recording:
        channel = "true_state" if "true_state" in logs else "state_estimated"
        vis.frame_camera(built.meshcat, np.vstack([logs[channel], final[channel][None]])[:, S.BASE_POS])
        html = vis.finish_recording(built.meshcat)
    return RunResult(logs, final, context.get_time(), wall, stopped, status, html)


def _advance(sim, built, duration: float, progress: bool) -> bool:
    """AdvanceTo in PROGRESS_STEPS chunks with a progress bar; True if stopped early by a failure."""
    height, up_z = failure_limits(built)
    station_context = built.station.GetMyContextFromRoot(sim.get_context())
    state_port = built.station.GetOutputPort("true_state" if built.is_sim else "state_estimated")
    sim.Initialize()
    with tqdm(total=duration, desc="simulating", unit="sim s", disable=not progress,
              bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]") as bar:
        for target in np.linspace(0.0, duration, PROGRESS_STEPS + 1)[1:]:
            sim.AdvanceTo(float(target))
            bar.update(float(target) - bar.n)
            if built.scenario.stop_on_failure and S.failed(np.asarray(state_port.Eval(station_context)), height, up_z):
                return True
    return False


def _percentile(values, q):
    return float(np.percentile(values, q)) if len(values) else None


def summarize(built, result: RunResult) -> dict:
    """summary.json: survival, distance and speed in the start frame, timing, planner and push facts."""
    scenario, cfg = built.scenario, built.cfg
    times, X = result.states()
    height, up_z = failure_limits(built)
    failed = S.failed(X, height, up_z)
    rel = start_frame_xy(X[0], X)  # [forward, lateral] in the start frame
    duration = result.sim_time
    command = result.logs["command"]
    v_body = S.body_linear_velocity(X[:-1])[:, 0]
    latencies = built.planner_system.latencies_ms if built.planner_system is not None else (
        built.chain.latencies_ms if built.chain is not None else [])
    summary = {
        "scenario": scenario.description,
        "controller": type(scenario.controller).__name__,
        "survived": bool(not failed.any()),
        "fall_time": float(times[np.argmax(failed)]) if failed.any() else None,
        "stopped_early": result.stopped_early,
        "duration": duration,
        "requested_duration": scenario.duration,
        "distance": float(rel[-1, 0]),
        "lateral_deviation": float(np.abs(rel[:, 1]).max()),
        "mean_forward_speed": float(rel[-1, 0] / duration) if duration > 0 else 0.0,
        "commanded_forward_speed": float(command[:, 1].mean()) if len(command) else 0.0,
        "forward_speed_rmse": float(np.sqrt(np.mean((v_body - command[:, 1]) ** 2))) if len(command) else None,
        "base_height_min": float(X[:, 2].min()),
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
        "pushes": [p._asdict() for p in built.pushes],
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
    """Write scenario.yaml, summary.json, log.npz, replay.html and plots.png (each atomically); return the paths."""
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
    for key, data in blobs.items():
        write_bytes_atomic(files[key], data)
    write_json_atomic(files["summary"], summary)
    return files
