"""The whole Monte Carlo run: load scenario and spec, run the missing trials, write summary.json and the figure."""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import write_bytes_atomic, write_json_atomic
from dynaflow_drake.montecarlo import report
from dynaflow_drake.montecarlo.runner import RESULTS, append_results, check_meta, read_results, run_trials, trial_key
from dynaflow_drake.montecarlo.spec import default_spec_path, load_spec

BACKENDS = ("drake", "batched")  # drake: a Drake diagram per trial, in workers; batched: one MJX batch per cell


def run_montecarlo(scenario_path: Path, out: Path, spec_path: Path | None = None, trials: int | None = None,
                   workers: int = 1, overrides=(), progress: bool = True, backend: str = "drake") -> tuple[dict, str]:
    """Run (or resume) the Monte Carlo of a scenario into `out`; returns (summary, printed table and timing)."""
    from dynaflow_drake import scenario as sc

    scenario_path, out = Path(scenario_path), Path(out)
    scenario = sc.load_scenario(scenario_path, overrides=overrides)
    hold = isinstance(scenario.controller, sc.HoldPose)
    if not hold and not isinstance(scenario.controller, sc.DynaFlow):
        raise UserInputError(f"{scenario_path}: controller: expected !DynaFlow or !HoldPose for a Monte Carlo, "
                             f"got !{type(scenario.controller).__name__}")
    if not isinstance(scenario.robot, sc.MujocoGo1):
        raise UserInputError(f"{scenario_path}: robot: expected !MujocoGo1 (simulation) for a Monte Carlo")
    if backend not in BACKENDS:
        raise UserInputError(f"--backend: expected one of {list(BACKENDS)}, got {backend!r}")
    if backend == "batched":
        from dynaflow_drake.montecarlo.batched import check_scenario

        check_scenario(scenario)
    spec_path = Path(spec_path) if spec_path is not None else default_spec_path(scenario_path)
    cfg = sc.robot_config(scenario)
    spec = load_spec(spec_path, horizon=cfg.horizon - (0 if hold else scenario.controller.latency_ticks),
                     need_methods=not hold)
    if hold and spec.methods:
        raise UserInputError(f"{spec_path}: methods: a !HoldPose scenario has no planner; leave methods out")
    methods = {}
    for m, ck in spec.methods.items():
        key = f"{spec_path}: methods.{m}"
        methods[m] = str(sc.resolve_path(ck, key, "checkpoint"))
        _check_trained_method(Path(methods[m]), key, m)
    spec = dataclasses.replace(spec, methods=methods)
    trials = trials if trials is not None else spec.trials
    configs = spec.configs(hold)
    scenario.visualization.replay_html = False
    done = {trial_key(r) for r in _own_results(out, backend)}
    todo = sum((c.method, c.cell, i) not in done for c in configs for i in range(trials))
    t0 = time.perf_counter()
    if backend == "drake":
        records = run_trials(spec, configs, sc.dump_scenario(scenario), out, trials, workers, progress)
    else:
        records = _run_cells(spec, configs, scenario, out, trials, progress)
    wall = time.perf_counter() - t0
    summary = report.summarize(records, configs, trials)
    summary.update(scenario=str(scenario_path), spec=str(spec_path), seed=spec.seed, push=spec.push)
    write_json_atomic(out / "summary.json", summary)
    write_bytes_atomic(out / "survival.png", report.figure_png(summary))
    timing = (f"{backend} backend: {todo} trials in {wall:.1f} s ({60 * todo / wall:.1f} trials/min)" if todo
              else f"{backend} backend: nothing to run (all {len(records)} trials in {out / RESULTS})")
    return summary, report.table(summary) + "\n" + timing


def _own_results(out: Path, backend: str) -> list[dict]:
    """results.jsonl records so far; refuse a folder holding another backend's (records without one are Drake's)."""
    records = read_results(out / RESULTS)
    other = {r.get("backend", "drake") for r in records} - {backend}
    if other:
        raise UserInputError(f"{out}: holds results of the {sorted(other)[0]} backend; use another --out")
    return records


def _run_cells(spec, configs, scenario, out: Path, trials: int, progress: bool) -> list[dict]:
    """The batched backend: each cell's missing trials as one batch, appended to results.jsonl when the cell ends."""
    from tqdm import tqdm

    from dynaflow_drake import scenario as sc
    from dynaflow_drake.montecarlo.batched import run_cell

    out.mkdir(parents=True, exist_ok=True)
    check_meta(out, spec, sc.dump_scenario(scenario))
    path = out / RESULTS
    records = {trial_key(r): r for r in read_results(path)}
    for c in tqdm(configs, desc="cells", unit="cell", disable=not progress):
        todo = [i for i in range(trials) if (c.method, c.cell, i) not in records]
        if todo:
            new = run_cell(scenario, c, spec, todo, progress)
            with open(path, "a") as f:
                append_results(f, new)
            records.update((trial_key(r), r) for r in new)
    return [records[(c.method, c.cell, i)] for c in configs for i in range(trials)]


def _check_trained_method(path: Path, key: str, method: str) -> None:
    """A method key must name the method its checkpoint was trained with (checkpoint.json train_config)."""
    try:
        trained = json.loads((path / "checkpoint.json").read_text())["train_config"]["method"]
    except (OSError, ValueError, KeyError, TypeError):
        raise UserInputError(f"{key}: {path} is not a checkpoint folder (no readable checkpoint.json)") from None
    if trained != method:
        raise UserInputError(f"{key}: {path} was trained as {trained!r}, expected {method!r}")
