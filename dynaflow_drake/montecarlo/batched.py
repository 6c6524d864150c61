"""The batched Monte Carlo engine: a chunk's (sweep point, trial) items as one batch of the batched executor
(composition.batched), one results.jsonl record per trial."""

from __future__ import annotations

import dataclasses
import time

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.composition.batched import Rollout, rollout_trials
from dynaflow_drake.disturbances.push import Push
from dynaflow_drake.montecarlo.runner import make_record, trial_extra, trial_scenario
from dynaflow_drake.montecarlo.spec import Config, Point, Spec

BACKEND = "batched"


def rollout_cell(scenario: sc.Scenario, config: Config, pushes: list[Push], seeds: list[int],
                 progress: bool = False) -> Rollout:
    """Simulate one cell's trials (push i and planner seed i per trial) together and judge them."""
    trials = [trial_scenario(scenario, config, p, s) for p, s in zip(pushes, seeds)]
    return rollout_trials(trials, f"{config.method} {config.cell}", progress)


def run_chunk(scenario: sc.Scenario, spec: Spec, config: Config, items: list[tuple[Point, int]], progress: bool = False,
              checkpoint: str | None = None) -> list[dict]:
    """results.jsonl records of one chunk's (point, trial) items of a config, simulated as one batch (wall_s: the
    chunk's wall time per trial). `checkpoint`: where this process finds config.checkpoint (the records keep config's)."""
    t0 = time.perf_counter()
    local = config if checkpoint is None else dataclasses.replace(config, checkpoint=checkpoint)
    trials = [trial_scenario(scenario, local, spec.draw_push(i), spec.trial_seed(i), trial_extra(spec, p)) for p, i in items]
    r = rollout_trials(trials, f"{config.method} {config.cell}", progress)
    wall = (time.perf_counter() - t0) / len(items)
    return [make_record(config, p, i, spec.draw_push(i), spec.trial_seed(i), r.survived[b], r.fall_time[b],
                        r.base_height_min[b], r.distance[b], wall, BACKEND, r.failure[b]) for b, (p, i) in enumerate(items)]
