"""How far a planner's actions swing against the expert's that made its data, per gait and speed band and per joint.

For data windows of a dataset with recorded actions, one plan per window (the planner's own sampling, `--flow-steps`
Euler steps, noise key = window index) from the window's first state and conditioning; the swing is each joint's standard deviation about the plan's (or the
recorded window's) mean over the horizon, and the ratio planned / recorded tells how much the one-step plan (a mean
of futures) shrinks it. docs/scenarios.md ("The bound's front legs swing too little") has the figures.

    .venv/bin/python benchmarks/action_amplitude.py DATASET CHECKPOINT [CHECKPOINT ...] [--windows 128] [--flow-steps K]
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from dynaflow_drake.data.conditioning import COND_SLICES, GAITS
from dynaflow_drake.data.dataset import load_dataset
from dynaflow_drake.flow import batches
from dynaflow_drake.flow.planner import check_planner_checkpoint, load_planner

BANDS = {"trot, v_x > 1.4": ("trot", 1.4, 9.0), "bound, v_x 0.3-1.0": ("bound", 0.3, 1.0), "bound, v_x > 1.4": ("bound", 1.4, 9.0)}
JOINTS = ("FR hip", "FR thigh", "FR calf", "FL hip", "FL thigh", "FL calf",
          "RR hip", "RR thigh", "RR calf", "RL hip", "RL thigh", "RL calf")


def swing(U: np.ndarray) -> np.ndarray:
    """(12,) each joint's standard deviation about its window's mean, over windows and steps of U (N, H, 12)."""
    return (U - U.mean(axis=1, keepdims=True)).std(axis=(0, 1))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--windows", type=int, default=128, help="windows per band (default 128)")
    ap.add_argument("--flow-steps", type=int, default=1, help="Euler steps per plan (default 1, as shipped)")
    args = ap.parse_args()
    ds = load_dataset(args.dataset)
    if ds.actions is None:
        raise SystemExit(f"{args.dataset}: no recorded actions to compare with")
    arrays = batches.device_arrays(ds, np.arange(ds.states.shape[0]), 16)
    pool = jax.jit(batches.sample_windows, static_argnums=(2, 3))(arrays, jax.random.PRNGKey(1), 32 * args.windows, 16)
    gait = np.argmax(np.asarray(pool["cond"][:, COND_SLICES["gait"]]), axis=1)
    vx = np.asarray(pool["cond"][:, COND_SLICES["linvel"]][:, 0])
    for path in args.checkpoints:
        check_planner_checkpoint(path, ("dynaflow",))
        planner = load_planner(path, flow_steps=args.flow_steps, batch=args.windows, warm_up=False)
        keys = np.arange(args.windows, dtype=np.uint32)
        print(f"{path}, {args.flow_steps} flow step(s): planned / recorded swing per joint ({args.windows} windows per "
              f"band of {args.dataset})")
        print("| band | " + " | ".join(JOINTS) + " | action RMSE |")
        print("|---" * (len(JOINTS) + 2) + "|")
        for band, (name, lo, hi) in BANDS.items():
            idx = np.flatnonzero((gait == GAITS.index(name)) & (vx > lo) & (vx < hi))[: args.windows]
            if len(idx) < args.windows:
                print(f"| {band} | only {len(idx)} windows |")
                continue
            b = jax.tree_util.tree_map(lambda a: a[idx], pool)
            U = planner.plan_batch(np.asarray(b["x0"], np.float64), np.asarray(b["cond"]), keys=keys)[1]
            E = np.asarray(b["U"])
            ratio = swing(U) / swing(E)
            print(f"| {band} | " + " | ".join(f"{r:.2f}" for r in ratio) + f" | {np.sqrt(((U - E) ** 2).mean()):.3f} |")


if __name__ == "__main__":
    main()
