"""Does a DynaFlow plan foresee the fall it leads to? Replays a fallen closed-loop run's planning ticks.

From each state the controller planned from (every --every ticks of the run's log), --candidates plans are drawn
with fresh noise; each plan comes with its Φ rollout, so "the plan falls" is the run's own failure criterion
(base height, up-vector z) on the plan's predicted states. Printed per tick: the executed pitch and height, the
share of candidates whose rollout falls and their median peak pitch, and the time left until the run fell.
docs/scenarios.md ("Why the fast bound falls") reports the shipped planner's bound at 1.5 m/s:

    .venv/bin/dynaflow run scenarios/bound_closed_loop.yaml --set random_seed=4 --out runs/bound_s4
    .venv/bin/python benchmarks/plan_foresight.py runs/bound_s4 [--candidates 32] [--from-time 1.0]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.data.conditioning import conditioning
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.jax_setup import enable_compilation_cache
from dynaflow_drake.machine import machine_info
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.failure import failure_limits


def foresight(run: Path, candidates: int, every: int, from_time: float) -> list[dict]:
    """One row per replayed planning tick of the fallen run in folder `run` (log.npz, summary.json, scenario.yaml)."""
    summary = json.loads((run / "summary.json").read_text())
    if summary.get("survived", True):
        raise UserInputError(f"{run}/summary.json: expected a run that fell, got survived")
    scenario = sc.load_scenario(run / "scenario.yaml")
    if not isinstance(scenario.controller, sc.DynaFlow):
        raise UserInputError(f"{run}/scenario.yaml: controller: expected !DynaFlow, got {type(scenario.controller).__name__}")
    log = np.load(run / "log.npz")
    limits = failure_limits(sc.robot_config(scenario), scenario.failure)
    config = scenario.controller.planner
    planner = load_planner(config.checkpoint, config.flow_steps, batch=candidates, oscillation_gain=config.gains())
    rows = []
    for k in range(0, len(log["time"]), every):
        if log["time"][k] < from_time:
            continue
        x, command = log["state_estimated"][k], log["command"][k]
        c = conditioning(x, int(round(command[0])), command[1:])
        states, _ = planner.plan_batch(np.tile(x, (candidates, 1)), np.tile(c, (candidates, 1)),
                                       keys=np.arange(candidates) + candidates * k)
        falls = S.failed(states, *limits).any(axis=1)
        rows.append({"time": float(log["time"][k]), "to_fall_s": float(summary["fall_time"] - log["time"][k]),
                     "pitch": float(S.pitch(log["true_state"][k])), "height": float(log["true_state"][k][2]),
                     "falling_share": float(falls.mean()), "median_peak_pitch": float(np.median(S.pitch(states).max(axis=1)))})
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="a `dynaflow run` output folder of a run that fell")
    p.add_argument("--candidates", type=int, default=32, help="plans drawn per replayed tick (default 32)")
    p.add_argument("--every", type=int, default=2, help="replay every N-th control tick (default 2)")
    p.add_argument("--from-time", type=float, default=1.0, help="first replayed time (s, default 1.0)")
    args = p.parse_args(argv)
    if args.candidates < 1 or args.every < 1:
        raise SystemExit(f"--candidates and --every: expected >= 1, got {args.candidates}, {args.every}")
    enable_compilation_cache()
    rows = foresight(args.run, args.candidates, args.every, args.from_time)
    info = machine_info()
    print(f"{args.run}: {args.candidates} plans per tick; {info['cpu']}, JAX {info['jax']}")
    print("| t (s) | to fall (s) | executed pitch (rad) | height (m) | plans that fall | median peak pitch of the plans |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['time']:.2f} | {r['to_fall_s']:.2f} | {r['pitch']:+.2f} | {r['height']:.3f} | "
              f"{r['falling_share']:.0%} | {r['median_peak_pitch']:+.2f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
