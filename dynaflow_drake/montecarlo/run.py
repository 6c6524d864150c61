"""The whole Monte Carlo run: load scenario and spec, run the missing trials, write summary.json and the figures."""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

from tqdm import tqdm

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.composition.station import initial_state
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import check_output_folder, resolve_checkpoint, write_bytes_atomic, write_json_atomic
from dynaflow_drake.montecarlo import report
from dynaflow_drake.montecarlo.ray_backend import ENGINES, import_ray, run_ray
from dynaflow_drake.montecarlo.runner import (RESULTS, append_results, check_meta, chunks, key_of, read_results, run_trials,
                                              trial_extra, trial_key, trial_scenario)
from dynaflow_drake.montecarlo.spec import METHODS, default_spec_path, load_spec
from dynaflow_drake.physics.model import load_model

# drake: a Drake diagram per trial, in spawned workers; batched: one MJX batch per chunk; ray: chunks as Ray tasks
BACKENDS = ("drake", "batched", "ray")


def run_montecarlo(scenario_path: Path, out: Path, spec_path: Path | None = None, trials: int | None = None,
                   workers: int | None = None, overrides=(), methods: dict | None = None, progress: bool = True,
                   backend: str = "drake", engine: str = "drake", chunk: int | None = None, address: str | None = None) -> tuple[dict, str]:
    """Run (or resume) the Monte Carlo of a scenario into `out`; returns (summary, printed table and timing).

    methods: {method: checkpoint} replacing the spec's `methods` (None or empty: the spec's).
    engine: what runs a Ray task's chunk (drake or batched); chunk: (point, trial) items per batch or Ray task
    (batched default: all of a config's; Ray + drake default: 4); address: a Ray cluster (None: a local one)."""
    scenario_path, out = Path(scenario_path), Path(out)
    check_output_folder(out)
    scenario = sc.load_scenario(scenario_path, overrides=overrides)
    hold = isinstance(scenario.controller, sc.HoldPose)
    if not hold and not isinstance(scenario.controller, sc.DynaFlow):
        raise UserInputError(f"{scenario_path}: controller: expected !DynaFlow or !HoldPose for a Monte Carlo, "
                             f"got !{type(scenario.controller).__name__}")
    if not isinstance(scenario.robot, sc.MujocoGo1):
        raise UserInputError(f"{scenario_path}: robot: expected !MujocoGo1 (simulation) for a Monte Carlo")
    if backend not in BACKENDS:
        raise UserInputError(f"--backend: expected one of {list(BACKENDS)}, got {backend!r}")
    if backend == "ray":
        if engine not in ENGINES:
            raise UserInputError(f"--engine: expected one of {list(ENGINES)}, got {engine!r}")
        import_ray()
    batched = backend == "batched" or (backend == "ray" and engine == "batched")
    if batched:
        from dynaflow_drake.composition.batched import check_scenario  # JAX/MJX: only for the batched engine

        check_scenario(scenario)
    spec_path = Path(spec_path) if spec_path is not None else default_spec_path(scenario_path)
    cfg = _robot(scenario, scenario_path)
    if hold and methods:
        raise UserInputError("--method: a !HoldPose scenario has no planner; leave --method out")
    spec = load_spec(spec_path, horizon=cfg.horizon, need_methods=not hold and not methods,
                     latency_ticks=0 if hold else scenario.controller.latency_ticks)
    for m in methods or {}:
        if m not in METHODS:
            raise UserInputError(f"--method {m}=...: unknown method {m!r} (expected one of {list(METHODS)})")
    if methods:
        spec = dataclasses.replace(spec, methods={m: str(ck) for m, ck in methods.items()})
    if spec.push["magnitude"][1] > 0 and spec.push["start_time"][1] > scenario.duration:
        raise UserInputError(f"{spec_path}: push.start_time: expected a range within the scenario (duration "
                             f"{scenario.duration:g} s): a later push is never applied, got {spec.push['start_time']}")
    if hold and spec.methods:
        raise UserInputError(f"{spec_path}: methods: a !HoldPose scenario has no planner; leave methods out")
    if hold and spec.latency_ticks is not None:
        raise UserInputError(f"{spec_path}: grid.latency_ticks: a !HoldPose scenario has no planner; leave it out")
    resolved = {}
    for m, ck in spec.methods.items():
        key = f"--method {m}" if methods else f"{spec_path}: methods.{m}"
        resolved[m] = str(resolve_checkpoint(ck, key))
        _check_trained_method(Path(resolved[m]), key, m)
    spec = dataclasses.replace(spec, methods=resolved)
    trials = trials if trials is not None else spec.trials
    configs, points = spec.configs(hold), spec.points()
    scenario.visualization.replay_html = False
    _check_points(scenario, spec, configs, points, spec_path)
    records = _own_results(out, "batched" if batched else "drake")
    done = {trial_key(r) for r in records}
    todo = sum(key_of(c, p, i) not in done for c in configs for p in points for i in range(trials))
    t0 = time.perf_counter()
    if backend == "drake":
        records = run_trials(spec, configs, points, sc.dump_scenario(scenario), out, trials, workers or 1, progress)
    elif backend == "batched":
        records = _run_cells(spec, configs, points, scenario, out, trials, chunk, progress)
    else:
        size = chunk if chunk is not None else (None if batched else 4)
        records = run_ray(spec, configs, points, sc.dump_scenario(scenario), out, trials, engine, size, workers, address,
                          progress)
    wall = time.perf_counter() - t0
    summary = report.summarize(records, configs, points, trials, spec.sweeps)
    summary.update(scenario=str(scenario_path), spec=str(spec_path), seed=spec.seed, push=spec.push)
    write_json_atomic(out / "summary.json", summary)
    write_bytes_atomic(out / "survival.png", report.figure_png(summary))
    if spec.sweeps:
        write_bytes_atomic(out / "curves.png", report.curves_png(summary))
    name = backend + (f" ({engine} engine)" if backend == "ray" else "")
    timing = (f"{name} backend: {todo} trials in {wall:.1f} s ({60 * todo / wall:.1f} trials/min)" if todo
              else f"{name} backend: nothing to run (all {len(records)} trials in {out / RESULTS})")
    return summary, report.table(summary) + "\n" + timing


def _robot(scenario, scenario_path: Path):
    """The robot's config, with its model loaded and its initial state read once here (not first in a worker)."""
    try:
        cfg = sc.robot_config(scenario)
        load_model(cfg)
        initial_state(scenario.robot, cfg)
    except UserInputError as e:
        raise UserInputError(f"{scenario_path}: {e}") from None
    return cfg


def _check_points(scenario, spec, configs, points, spec_path: Path) -> None:
    """Every (config, point) trial scenario must validate; a failure names the spec (e.g. two entries of a kind)."""
    for c in configs:
        for p in points:
            try:
                trial_scenario(scenario, c, spec.draw_push(0), spec.trial_seed(0), trial_extra(spec, p))
            except UserInputError as e:
                where = "disturbances" if p.sweep is None else f"sweeps.{p.sweep}"
                raise UserInputError(f"{spec_path}: {where}: with the scenario's entries, {e}") from None


def _own_results(out: Path, backend: str) -> list[dict]:
    """results.jsonl records so far; refuse a folder holding another engine's (records without one are Drake's)."""
    records = read_results(out / RESULTS)
    other = {r.get("backend", "drake") for r in records} - {backend}
    if other:
        raise UserInputError(f"{out}: holds results of the {sorted(other)[0]} backend; use another --out")
    return records


def _run_cells(spec, configs, points, scenario, out: Path, trials: int, chunk: int | None, progress: bool) -> list[dict]:
    """The batched backend: each chunk with a missing trial as one batch; its missing records appended when it ends."""
    from dynaflow_drake.montecarlo.batched import run_chunk  # JAX/MJX: only for the batched engine

    out.mkdir(parents=True, exist_ok=True)
    check_meta(out, spec, sc.dump_scenario(scenario))
    path = out / RESULTS
    records = {trial_key(r): r for r in read_results(path)}
    for config, items in tqdm(chunks(configs, points, trials, set(records), chunk), desc="chunks", unit="chunk",
                              disable=not progress):
        new = [r for r in run_chunk(scenario, spec, config, items, progress) if trial_key(r) not in records]
        with open(path, "a") as f:
            append_results(f, new)
        records.update((trial_key(r), r) for r in new)
    return [records[key_of(c, p, i)] for c in configs for p in points for i in range(trials)]


def _check_trained_method(path: Path, key: str, method: str) -> None:
    """A method's checkpoint, checked whole before any trial (flow.planner.check_planner_checkpoint: kind, weights
    against their hashes, shapes), must have been trained as that method."""
    from dynaflow_drake.flow.planner import check_planner_checkpoint  # JAX/flax: only when a spec names checkpoints

    try:
        check_planner_checkpoint(path, methods=(method,))
    except UserInputError as e:
        raise UserInputError(f"{key}: {e}") from None
