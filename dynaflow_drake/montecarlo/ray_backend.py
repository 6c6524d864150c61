"""The Ray backend: the fixed chunks of runner.chunks as Ray tasks, each run by the Drake or the batched engine.

Without an address it starts a local Ray instance with `workers` CPUs (stopped at the end); with one (`auto`,
`HOST:PORT`) it joins that cluster. Each task gets the realized scenario's YAML text, the spec and one chunk.
Checkpoints travel through Ray's object store: a node without the driver's checkpoint folder (same path, same
content hash) unpacks it into its cache. Only the driver writes: as each chunk ends, its records missing from
results.jsonl are appended and fsync'ed. The chunks depend only on the spec, the trial count and --chunk, so the
records are the same whatever the number of workers or machines, and a killed run resumes without repeats.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

from tqdm import tqdm

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import write_bytes_atomic
from dynaflow_drake.montecarlo.runner import (RESULTS, append_results, check_meta, chunks, drake_trial, folder_digest, key_of,
                                              read_results, trial_key, worker_env)

ENGINES = ("drake", "batched")
CACHE = Path(os.environ.get("DYNAFLOW_CHECKPOINT_CACHE", Path.home() / ".cache" / "dynaflow_drake" / "checkpoints"))
_WORKER: dict = {"scenarios": {}, "planners": {}, "checkpoints": {}}  # per Ray worker process


def import_ray():
    """The ray module, or a one-line UserInputError saying how to install it."""
    try:
        import ray  # ray: optional, the `ray` extra
    except ImportError:
        raise UserInputError("--backend ray: the `ray` package is not installed (pip install 'dynaflow_drake[ray]')") from None
    return ray


def run_ray(spec, configs, points, scenario_text: str, out: Path, trials: int, engine: str, chunk: int | None,
            workers: int | None, address: str | None, progress: bool = True) -> list[dict]:
    """Run every (config, point, trial < trials) not yet in out/results.jsonl as Ray tasks; return all records."""
    ray = import_ray()
    out.mkdir(parents=True, exist_ok=True)
    check_meta(out, spec, scenario_text)
    path = out / RESULTS
    records = {trial_key(r): r for r in read_results(path)}
    todo = chunks(configs, points, trials, set(records), chunk)
    if todo:
        if address is None:
            ray.init(num_cpus=workers or 1, include_dashboard=False, logging_level=logging.WARNING, log_to_driver=False)
        else:
            ray.init(address=address, logging_level=logging.WARNING, log_to_driver=False)
        try:
            cap = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
            options = {"num_cpus": 1} | ({"runtime_env": {"env_vars": worker_env()}} if engine == "drake" else {})
            task = ray.remote(_chunk_task).options(**options)
            shipped = {c.checkpoint: _ship(ray, c.checkpoint) for c in configs if c.checkpoint is not None}
            missing = sum(key_of(c, p, i) not in records for c, items in todo for p, i in items)
            pending, queue = [], list(todo)
            with open(path, "a") as f, tqdm(total=missing, desc="trials", unit="trial", disable=not progress) as bar:
                while queue or pending:
                    while queue and len(pending) < cap:
                        config, items = queue.pop(0)
                        pending.append(task.remote(scenario_text, spec, config, items, engine, shipped.get(config.checkpoint)))
                    (ref,), pending = ray.wait(pending, num_returns=1)
                    new = [r for r in _get(ray, ref) if trial_key(r) not in records]
                    append_results(f, new)
                    records.update((trial_key(r), r) for r in new)
                    bar.update(len(new))
        finally:
            ray.shutdown()
    return [records[key_of(c, p, i)] for c in configs for p in points for i in range(trials)]


def _get(ray, ref) -> list[dict]:
    """ray.get, with a worker's UserInputError raised as itself (one line)."""
    try:
        return ray.get(ref)
    except ray.exceptions.RayTaskError as e:
        if isinstance(e.cause, UserInputError):
            raise UserInputError(str(e.cause)) from None
        raise


def _ship(ray, checkpoint: str) -> tuple[str, list]:
    """(content hash, [object ref of the folder's files]); the ref is nested so a task fetches it only if needed."""
    files = {p.name: p.read_bytes() for p in sorted(Path(checkpoint).iterdir()) if p.is_file()}
    return folder_digest(Path(checkpoint)), [ray.put(files)]


def _local_checkpoint(ray, checkpoint: str, digest: str, ref: list) -> str:
    """A folder on this node with the driver's checkpoint: its own path if it holds the same files, else the cache."""
    known = _WORKER["checkpoints"]
    if checkpoint not in known:
        own = Path(checkpoint)
        if own.is_dir() and folder_digest(own) == digest:
            known[checkpoint] = checkpoint
        else:
            folder = CACHE / digest
            if not (folder / ".complete").exists():
                for name, data in ray.get(ref[0]).items():
                    write_bytes_atomic(folder / name, data)
                write_bytes_atomic(folder / ".complete", b"")
            known[checkpoint] = str(folder)
    return known[checkpoint]


def _chunk_task(scenario_text: str, spec, config, items, engine: str, shipped) -> list[dict]:
    """A Ray task: one chunk's records (all its items; the driver keeps the missing ones)."""
    import ray  # ray: optional, the `ray` extra

    scenarios = _WORKER["scenarios"]
    if scenario_text not in scenarios:
        scenarios.clear()
        scenarios[scenario_text] = sc.load_scenario(scenario_text=scenario_text)
    scenario = scenarios[scenario_text]
    checkpoint = None if shipped is None else _local_checkpoint(ray, config.checkpoint, *shipped)
    if engine == "drake":
        return [drake_trial(scenario, spec, config, p, i, _WORKER["planners"], checkpoint) for p, i in items]
    from dynaflow_drake.montecarlo.batched import run_chunk  # JAX/MJX: only for the batched engine

    return run_chunk(scenario, spec, config, items, checkpoint=checkpoint)
