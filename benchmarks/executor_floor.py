"""Where the batched executor's time goes, on the Monte Carlo paper cell (scenarios/push_recovery.yaml, the shipped
DynaFlow, 5 actions per plan, 1 flow step, pushes drawn by the cell's spec).

Times, each after one untimed run that compiles it, every trial run to the full 4 s (no stop on failure):
  whole    the batched executor (composition.batched.rollout_trials), as the Monte Carlo runs it;
  plant    the same trials under !HoldPose: the executor without a planner (MJX control steps, observation, link, judge);
  planner  the planner alone: as many plan calls of the same batch as the run makes, in one jitted scan.
If whole ≈ plant + planner, the loop around the two costs nothing and the run is as fast as its physics allow on
this machine: the plant's MJX steps and the planner's Φ rollouts (16 MJX steps per plan).

    python benchmarks/executor_floor.py [--trials 1000] [--repeats 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.composition.batched import rollout_trials
from dynaflow_drake.data.conditioning import conditioning
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.io import resolve_checkpoint
from dynaflow_drake.jax_setup import enable_compilation_cache
from dynaflow_drake.montecarlo.runner import trial_scenario
from dynaflow_drake.montecarlo.spec import default_spec_path, load_spec
from dynaflow_drake.physics.model import keyframe_state

SCENARIO = Path("scenarios/push_recovery.yaml")


def cell_trials(n: int, checkpoint: str, apc: int = 5, flow_steps: int = 1) -> list[sc.Scenario]:
    """The paper cell's first n trials (push i, seed i), run to the end."""
    scenario = sc.load_scenario(SCENARIO)
    scenario.visualization.replay_html = False
    scenario.stop_on_failure = False
    spec = load_spec(default_spec_path(SCENARIO))
    config = next(c for c in spec.configs(False) if c.method == "dynaflow")
    config = dataclasses.replace(config, checkpoint=checkpoint, actions_per_plan=apc, flow_steps=flow_steps)
    return [trial_scenario(scenario, config, spec.draw_push(i), spec.trial_seed(i)) for i in range(n)]


def timed(fn, repeats: int) -> float:
    """Best wall seconds of `repeats` calls after one untimed (compiling) call."""
    fn()
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def planner_only(checkpoint: str, n: int, plans: int, cfg):
    """A function running `plans` plan calls for a batch of n standing trials, in one jitted scan."""
    planner = load_planner(checkpoint, flow_steps=1, warm_up=False)
    x0 = np.tile(keyframe_state(cfg), (n, 1)).astype(np.float32)
    x0[:, :2] = 0.0
    command = np.tile([1.0, 0.0, 0.0], (n, 1))
    c = conditioning(x0.astype(np.float64), np.zeros(n, np.int32), command).astype(np.float32)
    keys = np.arange(plans * n, dtype=np.uint32).reshape(plans, n)

    @jax.jit
    def run(params, x0, c, keys):
        def one(total, key_row):
            actions, finite = planner.sample_actions(params, x0, c, key_row)
            return total + actions.sum() + finite.sum(), None
        return jax.lax.scan(one, jnp.float32(0.0), keys)[0]

    return lambda: run(planner.params, jnp.asarray(x0), jnp.asarray(c), jnp.asarray(keys)).block_until_ready()


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=2)
    args = p.parse_args()
    enable_compilation_cache()
    checkpoint = str(resolve_checkpoint("models/checkpoints/dynaflow_go1", "checkpoint"))
    trials = cell_trials(args.trials, checkpoint)
    cfg = sc.robot_config(trials[0])
    ticks = math.ceil(trials[0].duration / cfg.control_dt - 1e-9)
    plans = -(-ticks // trials[0].controller.actions_per_plan)
    hold = [dataclasses.replace(t, controller=sc.HoldPose()) for t in trials]
    whole = timed(lambda: rollout_trials(trials), args.repeats)
    plant = timed(lambda: rollout_trials(hold), args.repeats)
    planner = timed(planner_only(checkpoint, args.trials, plans, cfg), args.repeats)
    print(f"paper cell, {args.trials} trials x {ticks} ticks, {plans} plans per trial; load {os.getloadavg()[0]:.2f}")
    print(f"  whole executor   {whole:7.2f} s")
    print(f"  plant alone      {plant:7.2f} s   ({args.trials * ticks / plant:,.0f} control steps/s)")
    print(f"  planner alone    {planner:7.2f} s   ({args.trials * plans / planner:,.0f} plans/s)")
    print(f"  plant + planner  {plant + planner:7.2f} s   -> the loop around them: {whole - plant - planner:+.2f} s")


if __name__ == "__main__":
    main()
