"""Run every checkpoint over every cell of a grid and write results.json, table.md and speed.png.

Backend `batched` (default): a receding-horizon cell's seeds step as one JAX/MJX batch (composition.batched);
`drake`: each trial is a Drake diagram (composition.station.build_diagram, composition.runner). The corridor cell is open
loop (a chain of plans built before the run, no receding horizon), so both backends run it as a diagram.
"""

from __future__ import annotations

import dataclasses
import datetime
import hashlib
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.benchmark import grid as G
from dynaflow_drake.benchmark import report
from dynaflow_drake.benchmark.metrics import pool, trial_metrics
from dynaflow_drake.composition.batched import rollout_trials
from dynaflow_drake.composition.runner import simulate, summarize
from dynaflow_drake.composition.station import build_diagram, command_segments, load_scenario_planner
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.checkpoint import MANIFEST, read_manifest
from dynaflow_drake.expert.policy import POLICY_FILE
from dynaflow_drake.flow.methods import ACTION_METHODS
from dynaflow_drake.io import resolve_checkpoint, resolve_path, write_bytes_atomic, write_json_atomic
from dynaflow_drake.machine import machine_info
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.systems.command_source import command_at

BACKENDS = ("batched", "drake")


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """A named checkpoint folder and what identifies it (step, sha256 of its checkpoint.json)."""

    name: str
    path: str
    method: str
    step: int
    sha256: str
    param_count: int | None


def load_checkpoints(named: dict[str, Path]) -> list[Checkpoint]:
    """Checkpoint facts; refuse a missing folder or one whose method plans no actions (vanilla)."""
    out = []
    for name, path in named.items():
        path = resolve_checkpoint(path, f"--checkpoint {name}")
        meta = read_manifest(path)
        method = meta["train_config"].get("method")
        if method not in ACTION_METHODS:
            raise UserInputError(f"--checkpoint {name}: {path} is a {method!r} model, which plans states but no actions; "
                                 f"closed-loop control needs one of {list(ACTION_METHODS)} (no tracking controller exists yet)")
        sha = hashlib.sha256((path / MANIFEST).read_bytes()).hexdigest()
        out.append(Checkpoint(name, str(path), method, int(meta["step"]), sha, meta.get("param_count")))
    return out


def load_experts(named: dict[str, Path]) -> list[Checkpoint]:
    """Expert policies run as !Expert controllers (method "expert"; the corridor cells, open loop, have none)."""
    out = []
    for name, path in named.items():
        path = resolve_path(str(path), f"--expert {name}", "expert policy")
        policy = path / POLICY_FILE if path.is_dir() else path
        out.append(Checkpoint(name, str(path), "expert", 0, hashlib.sha256(policy.read_bytes()).hexdigest(), None))
    return out


def run_benchmark(checkpoints: list[Checkpoint], grid: G.Grid, backend: str, out: Path, progress: bool = True,
                  control: dict = G.CONTROLLER, disturbances: tuple = (), compensation: list | None = None) -> dict:
    """Run the grid for every checkpoint under `control` (grid.controller()), each trial with `disturbances` (scenario
    entries) added and the motors' friction `compensation` (N·m per joint type, None: none); write out/results.json,
    table.md, speed.png; return results.json's dict."""
    if backend not in BACKENDS:
        raise UserInputError(f"--backend: expected one of {list(BACKENDS)}, got {backend!r}")
    t0 = time.perf_counter()
    cfg = sc.robot_config(sc.Scenario())  # every cell runs the default !MujocoGo1 robot
    cells, records, planners = G.cells(grid), [], {}
    bar = tqdm(total=len(checkpoints) * len(cells), desc="cells", unit="cell", disable=not progress)
    for ck in checkpoints:
        for cell in cells:
            bar.set_postfix_str(f"{ck.name}: {cell.name}")
            trials = G.trial_scenarios(cell, grid, ck.path, ck.method, control, disturbances, compensation)
            batched = backend == "batched" and cell.kind != "corridor"
            outcomes = _run_batched(trials, progress) if batched else [_run_drake(t, planners) for t in trials]
            for trial, (X, extra) in zip(trials, outcomes):
                records.append({"checkpoint": ck.name, "cell": cell.name, "seed": trial.random_seed, **extra,
                                **trial_metrics(X, tick_commands(trial, len(X), cfg.control_dt), cfg, trial.failure,
                                                grid.settle_s)})
            bar.update(1)
    bar.close()
    rows = [{"checkpoint": ck.name, "cell": c.name, "kind": c.kind, "gait": c.gait, "command": list(c.velocity),
             **pool([r for r in records if r["checkpoint"] == ck.name and r["cell"] == c.name])}
            for c in cells for ck in checkpoints if any(r["checkpoint"] == ck.name and r["cell"] == c.name for r in records)]
    results = {
        "protocol": {
            "grid": grid.name, "grid_definition": dataclasses.asdict(grid), "cells": [dataclasses.asdict(c) for c in cells],
            "seeds": grid.seed_list(), "backend": backend, "controller": dict(control),
            "disturbances": [{"tag": type(d).__name__, **dataclasses.asdict(d)} for d in disturbances],
            "friction_compensation": None if compensation is None else list(compensation),
            "control_dt": cfg.control_dt, "ramp_s": G.RAMP_S,
            "settle_s": grid.settle_s, "start": "the robot model's keyframe (standing)", "robot_model_hash": model_hash(cfg),
            "checkpoints": [dataclasses.asdict(ck) for ck in checkpoints], "machine": machine_info(),
            "corridor_chain": G.corridor_chain() if grid.corridor_gaits else None,
            "created_at": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        },
        "wall_s": time.perf_counter() - t0,
        "cells": rows,
        "trials": records,
    }
    out = Path(out)
    write_bytes_atomic(out / "table.md", report.table_markdown(results).encode())
    write_bytes_atomic(out / "speed.png", report.speed_figure_png(results))
    write_json_atomic(out / "results.json", results)
    return results


def tick_commands(trial: sc.Scenario, n: int, dt: float) -> np.ndarray:
    """(n, 4) the command [gait, v_x, v_y, omega_z] at control ticks 0 .. n-1."""
    segments = command_segments(trial)
    return np.array([command_at(segments, k * dt) for k in range(n)])


def _run_batched(trials: list[sc.Scenario], progress: bool) -> list[tuple[np.ndarray, dict]]:
    r = rollout_trials(trials, trials[0].description, progress)
    return [(r.states[b], {"survived": bool(r.survived[b]), "fall_time": r.fall_time[b]}) for b in range(len(trials))]


def _run_drake(trial: sc.Scenario, planners: dict) -> tuple[np.ndarray, dict]:
    """One trial as a Drake diagram; `planners` keeps each checkpoint's planner once loaded."""
    config = trial.controller.planner
    key = config.key()
    if key not in planners:
        planners[key] = load_scenario_planner(config)[0]
    built = build_diagram(trial, planner=planners[key], progress=False)
    result = simulate(built, progress=False)
    s = summarize(built, result)
    extra = {"survived": s["survived"], "fall_time": s["fall_time"]}
    if "corridor" in s:
        extra.update(corridor_passed=s["corridor"]["passed"], corridor_max_lateral=s["corridor"]["max_lateral"],
                     corridor_reached=s["corridor"]["reached_end"], corridor_inside=s["corridor"]["stayed_inside"])
    if "corridor_planned" in s:  # the chain: its plan's own corridor check and how far the execution left the plan
        extra.update(planned_corridor_passed=s["corridor_planned"]["passed"],
                     divergence_max_xy=s["chain"]["max_xy_divergence"], divergence_final_xy=s["chain"]["final_xy_divergence"])
    return result.states()[1], extra
