"""Monte Carlo trials: the trial scenario, results.jsonl (appended, fsync'ed, resumable), fixed chunks, and the
Drake engine in spawned worker processes.

A trial is (config, sweep point, trial index i); its scenario is the realized scenario plus push i, the spec's
disturbances and the point's entry, with random_seed trial_seed(i). Each worker receives the realized
scenario's YAML text once (pydrake objects do not pickle), limits XLA to one thread, and keeps one compiled
planner per (checkpoint, flow_steps) for all its trials; per trial it builds the diagram with `planner=`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import multiprocessing
import os
import threading
from pathlib import Path
from typing import Sequence

from tqdm import tqdm

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.composition.runner import simulate, summarize
from dynaflow_drake.composition.station import build_diagram, load_scenario_planner
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import json_safe, write_json_atomic
from dynaflow_drake.montecarlo.spec import Config, Point, Spec
from dynaflow_drake.disturbances import push as push_kind
from dynaflow_drake.disturbances.push import Push

RESULTS = "results.jsonl"
META = "meta.json"
_WORKER: dict = {}  # per worker process: the scenario text and its compiled planners


def trial_key(record: dict) -> tuple:
    """(method, cell, point, trial) of a results.jsonl record."""
    return record["method"], record["cell"], record.get("point", "-"), record["trial"]


def key_of(config: Config, point: Point, i: int) -> tuple:
    return config.method, config.cell, point.label, i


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
    f.write("".join(json.dumps(json_safe(r), allow_nan=False) + "\n" for r in records))
    f.flush()
    os.fsync(f.fileno())


def folder_digest(folder: Path) -> str:
    """sha256 over the names and contents of the files in a folder (a checkpoint)."""
    h = hashlib.sha256()
    for p in sorted(Path(folder).iterdir()):
        if p.is_file():
            h.update(p.name.encode() + b"\0" + hashlib.sha256(p.read_bytes()).digest())
    return h.hexdigest()


def check_meta(out: Path, spec: Spec, scenario_text: str) -> None:
    """Refuse to mix results of another scenario, seed, disturbance distribution or checkpoint content into `out`;
    else record ours."""
    meta = {"scenario_sha256": hashlib.sha256(scenario_text.encode()).hexdigest(), **spec.fingerprint()}
    if spec.methods:  # a checkpoint retrained in place must not resume the old one's results
        meta["checkpoints_sha256"] = {m: folder_digest(Path(ck)) for m, ck in spec.methods.items()}
    path = out / META
    if path.exists():
        old = json.loads(path.read_text())
        if old != meta:
            diff = sorted(k for k in {*meta, *old} if old.get(k) != meta.get(k))
            raise UserInputError(f"{out}: holds results of a different run (differs in {diff}); use another --out")
    else:
        write_json_atomic(path, meta)


def trial_extra(spec: Spec, point: Point) -> tuple:
    """The disturbance entries a trial adds after its push: the spec's, then the sweep point's."""
    return tuple(spec.disturbances) + (() if point.entry is None else (point.entry,))


def trial_scenario(scenario, config: Config, push: Push | None, seed: int, extra: Sequence = ()):
    """The scenario of one trial, validated: random_seed `seed`; disturbances: the scenario's, the push (None:
    none), then `extra`; for a planner config its checkpoint, flow_steps, actions_per_plan and latency_ticks."""
    pushes = [*scenario.disturbances] + ([] if push is None else [push]) + list(extra)
    s = dataclasses.replace(scenario, random_seed=seed, disturbances=pushes)
    if config.checkpoint is not None:
        planner = dataclasses.replace(s.controller.planner, checkpoint=config.checkpoint, flow_steps=config.flow_steps)
        s.controller = dataclasses.replace(s.controller, planner=planner, replan_period=None,
                                           actions_per_plan=config.actions_per_plan)
        if config.latency_ticks is not None:
            s.controller = dataclasses.replace(s.controller, latency_ticks=config.latency_ticks)
    sc.validate(s, cfg=sc.robot_config(s))
    return s


def make_record(config: Config, point: Point, i: int, push: Push, seed: int, survived, fall_time, base_height_min,
                distance, wall_s: float, backend: str | None = None, failure: str | None = None) -> dict:
    """One results.jsonl record (`backend` only for the batched engine's; `failure`: why a trial failed, where known)."""
    r = {"method": config.method, "cell": config.cell, "point": point.label, "trial": i, "config": dataclasses.asdict(config),
         "seed": seed, "push": push_kind.record(push)}
    if point.sweep is not None:
        r.update(sweep=point.sweep, value=point.value)
    r.update(survived=bool(survived), fall_time=fall_time, base_height_min=float(base_height_min), distance=float(distance),
             wall_s=wall_s)
    if failure is not None:
        r["failure"] = failure
    if backend is not None:
        r["backend"] = backend
    return r


def chunks(configs: list[Config], points: list[Point], trials: int, done: set, size: int | None) -> list[tuple]:
    """(config, [(point, trial), ...]) for each fixed chunk holding a trial not in `done`: per config, its
    (point, trial) items in trial-major order cut every `size` items (None: the config's items in one chunk).
    The cut depends only on the spec, the trial count and `size`, never on what is done or on the workers."""
    out = []
    for c in configs:
        items = [(p, i) for i in range(trials) for p in points]
        n = size or len(items)
        for j in range(0, len(items), n):
            chunk = items[j:j + n]
            if any(key_of(c, p, i) not in done for p, i in chunk):
                out.append((c, chunk))
    return out


def worker_env() -> dict[str, str]:
    """Environment of a Drake-engine worker process: one XLA/BLAS thread (the workers are the parallelism)."""
    env = {"XLA_FLAGS": (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1").strip()}
    env.update({var: "1" for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")})
    return env


def drake_trial(scenario, spec: Spec, config: Config, point: Point, i: int, planners: dict,
                checkpoint: str | None = None) -> dict:
    """One trial as a Drake diagram: build with the trial's disturbances and seed, simulate, judge.
    `planners`: (checkpoint, flow_steps) -> loaded planner, kept across trials; `checkpoint`: where this
    process finds config.checkpoint (default: that path; the record keeps config's)."""
    push, seed = spec.draw_push(i), spec.trial_seed(i)
    local = config if checkpoint is None else dataclasses.replace(config, checkpoint=checkpoint)
    trial = trial_scenario(scenario, local, push, seed, trial_extra(spec, point))
    trial.visualization.replay_html = False
    planner = None
    if local.checkpoint is not None:
        key = (local.checkpoint, local.flow_steps)
        if key not in planners:
            planners[key] = load_scenario_planner(trial.controller.planner)[0]
        planner = planners[key]
    built = build_diagram(trial, planner=planner, progress=False)
    result = simulate(built, progress=False)
    s = summarize(built, result)
    return make_record(config, point, i, push, seed, s["survived"], s["fall_time"], s["base_height_min"], s["distance"],
                       result.wall_s, failure=s["failure"])


def run_trials(spec: Spec, configs: list[Config], points: list[Point], scenario_text: str, out: Path, trials: int,
               workers: int, progress: bool = True) -> list[dict]:
    """Run every (config, point, trial < trials) not yet in out/results.jsonl; return all records of this grid."""
    tqdm.set_lock(threading.RLock())  # only this process draws bars; tqdm's default semaphore leaks under spawn
    out.mkdir(parents=True, exist_ok=True)
    check_meta(out, spec, scenario_text)
    path = out / RESULTS
    records = {trial_key(r): r for r in read_results(path)}
    tasks = [(c, p, i) for c in configs for i in range(trials) for p in points if key_of(c, p, i) not in records]
    if tasks:
        ctx = multiprocessing.get_context("spawn")  # never fork a process that may hold JAX threads
        with ctx.Pool(min(workers, len(tasks)), initializer=_init_worker, initargs=(scenario_text, spec)) as pool, \
                open(path, "a") as f, tqdm(total=len(tasks), desc="trials", unit="trial", disable=not progress) as bar:
            for record in pool.imap_unordered(_run_trial, tasks):
                append_results(f, [record])
                records[trial_key(record)] = record
                bar.update(1)
            pool.close()
            pool.join()
    return [records[key_of(c, p, i)] for c in configs for p in points for i in range(trials)]


def _init_worker(scenario_text: str, spec: Spec) -> None:
    """Worker start-up: one XLA/BLAS thread (the pool is the parallelism), then remember the scenario."""
    os.environ.update(worker_env())

    _WORKER.update(scenario=sc.load_scenario(scenario_text=scenario_text), spec=spec, planners={})


def _run_trial(task) -> dict:
    config, point, i = task
    return drake_trial(_WORKER["scenario"], _WORKER["spec"], config, point, i, _WORKER["planners"])
