"""Run Monte Carlo trials in spawned worker processes; results.jsonl is appended per trial and resumable.

Each worker receives the realized scenario's YAML text once (pydrake objects do not pickle), limits XLA to
one thread, and keeps one compiled planner per (checkpoint, flow_steps) for all its trials; per trial it
builds the diagram with `planner=` (cheap) and the trial's push and random_seed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
import threading
from pathlib import Path

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import write_json_atomic
from dynaflow_drake.montecarlo.spec import Config, Spec

RESULTS = "results.jsonl"
META = "meta.json"
_WORKER: dict = {}  # per worker process: the scenario text and its compiled planners


def trial_key(record: dict) -> tuple:
    """(method, cell, trial) of a results.jsonl record."""
    return record["method"], record["cell"], record["trial"]


def read_results(path: Path) -> list[dict]:
    """Records of results.jsonl; a truncated last line (a killed run) is cut off the file and ignored."""
    if not path.exists():
        return []
    data = path.read_bytes()
    records, offset = [], 0
    for n, line in enumerate(data.splitlines(keepends=True), 1):
        try:
            if not line.endswith(b"\n"):
                raise ValueError("no newline")
            records.append(json.loads(line))
        except ValueError:
            if offset + len(line) < len(data):
                raise UserInputError(f"{path}: line {n} is not a JSON record (only the last line may be truncated)") from None
            os.truncate(path, offset)
            break
        offset += len(line)
    return records


def append_results(f, records: list[dict]) -> None:
    """Append records to the open results.jsonl `f` and sync, so a killed run keeps every finished trial."""
    f.write("".join(json.dumps(r) + "\n" for r in records))
    f.flush()
    os.fsync(f.fileno())


def check_meta(out: Path, spec: Spec, scenario_text: str) -> None:
    """Refuse to mix results of another scenario/seed/push distribution into `out`; else record ours."""
    meta = {"scenario_sha256": hashlib.sha256(scenario_text.encode()).hexdigest(), **spec.fingerprint()}
    path = out / META
    if path.exists():
        old = json.loads(path.read_text())
        if old != meta:
            diff = sorted(k for k in meta if old.get(k) != meta[k])
            raise UserInputError(f"{out}: holds results of a different run (differs in {diff}); use another --out")
    else:
        write_json_atomic(path, meta)


def run_trials(spec: Spec, configs: list[Config], scenario_text: str, out: Path, trials: int,
               workers: int, progress: bool = True) -> list[dict]:
    """Run every (config, trial < trials) not yet in out/results.jsonl; return all records of this grid."""
    from tqdm import tqdm

    tqdm.set_lock(threading.RLock())  # only this process draws bars; tqdm's default semaphore leaks under spawn
    out.mkdir(parents=True, exist_ok=True)
    check_meta(out, spec, scenario_text)
    path = out / RESULTS
    records = {trial_key(r): r for r in read_results(path)}
    tasks = [(dataclasses.asdict(c), i, dataclasses.asdict(spec.draw_push(i)), spec.trial_seed(i))
             for c in configs for i in range(trials) if (c.method, c.cell, i) not in records]
    if tasks:
        ctx = multiprocessing.get_context("spawn")  # never fork a process that may hold JAX threads
        with ctx.Pool(min(workers, len(tasks)), initializer=_init_worker, initargs=(scenario_text,)) as pool, \
                open(path, "a") as f, tqdm(total=len(tasks), desc="trials", unit="trial", disable=not progress) as bar:
            for record in pool.imap_unordered(_run_trial, tasks):
                append_results(f, [record])
                records[trial_key(record)] = record
                bar.update(1)
            pool.close()
            pool.join()
    wanted = {(c.method, c.cell, i) for c in configs for i in range(trials)}
    return [records[k] for k in sorted(wanted)]


def _init_worker(scenario_text: str) -> None:
    """Worker start-up: one XLA/BLAS thread (the pool is the parallelism), then remember the scenario."""
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") +
                               " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1").strip()
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"
    _WORKER.update(text=scenario_text, planners={})


def _run_trial(task) -> dict:
    """One trial in a worker: build the config's diagram with the trial's push and seed, simulate, judge."""
    from dynaflow_drake import scenario as sc
    from dynaflow_drake.station import build_diagram, load_scenario_planner
    from dynaflow_drake.systems.runner import simulate, summarize

    config, i, push, seed = task
    scenario = sc.load_scenario(scenario_text=_WORKER["text"])
    planner = None
    if config["checkpoint"] is not None:
        pc = dataclasses.replace(scenario.controller.planner, checkpoint=config["checkpoint"], flow_steps=config["flow_steps"])
        key = (pc.checkpoint, pc.flow_steps)
        if key not in _WORKER["planners"]:
            _WORKER["planners"][key] = load_scenario_planner(pc)[0]
        planner = _WORKER["planners"][key]
        scenario.controller = dataclasses.replace(scenario.controller, planner=pc, replan_period=None,
                                                  actions_per_plan=config["actions_per_plan"])
    scenario.random_seed = seed
    scenario.disturbances = list(scenario.disturbances) + [sc.Push(**push)]
    scenario.visualization.replay_html = False
    built = build_diagram(scenario, planner=planner, progress=False)
    result = simulate(built, progress=False)
    s = summarize(built, result)
    cell = Config(**config).cell
    return {"method": config["method"], "cell": cell, "trial": i, "config": config, "seed": seed, "push": push,
            "survived": s["survived"], "fall_time": s["fall_time"], "base_height_min": s["base_height_min"],
            "distance": s["distance"],
            "wall_s": result.wall_s}
