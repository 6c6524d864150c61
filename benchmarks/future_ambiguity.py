"""Are the data's futures ambiguous? Near-identical first states, and how much the futures that follow them differ.

A one-step DynaFlow plan is the conditional mean of the futures that follow its first state. If near-identical
states had different futures (a gait clock the state does not show, say), that mean would swing less than any of
them. For windows at one gait and commanded v_x (constant-command windows from --from-time on), each query window's
k nearest first states of other trajectories (in the checkpoint's state std units, base x/y left out) are found;
printed: their mean distance, the front-right thigh's peak-to-peak over the window for each neighbour and for their
mean, and the RMS spread of the neighbours' thigh angles about their mean against that of random pairs.
docs/training.md ("The data's futures are not ambiguous"):

    .venv/bin/python benchmarks/future_ambiguity.py data/cr12000_final [--trajectories 4000] [--queries 300]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dynaflow_drake.data.command_gap import constant_command_windows
from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.data.dataset import load_dataset
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S

H = 16
FR_THIGH = S.JOINT_POS.start + 1
CASES = (("bound", 1.5), ("trot", 1.5), ("bound", 1.0))


def ambiguity(states, commands, gait, std, gait_id: int, vx: float, from_step: int, queries: int, k: int, rng) -> dict:
    """The neighbour statistics of one (gait, v_x) case; windows with v_x within 0.1 of vx and little v_y, ω_z."""
    ok = constant_command_windows(commands, gait, H) & (gait[:, :-H] == gait_id)
    c = commands[:, :-H]
    ok &= (np.abs(c[..., 0] - vx) < 0.1) & (np.abs(c[..., 1]) < 0.15) & (np.abs(c[..., 2]) < 0.3)
    ok[:, :from_step] = False
    n, t = np.nonzero(ok)
    if len(n) < 2 * queries:
        raise UserInputError(f"{GAITS[gait_id]} at v_x {vx}: {len(n)} windows, need at least {2 * queries}")
    features = states[n, t, 2:] / std[2:]
    thigh = np.stack([states[n, t + j, FR_THIGH] for j in range(1, H + 1)], axis=1)  # (M, H)
    q = rng.choice(len(n), queries, replace=False)
    d = ((features[q, None, :] - features[None, :, :]) ** 2).sum(-1)
    d[n[q][:, None] == n[None, :]] = np.inf  # other trajectories only (also drops the query itself)
    nearest = np.argsort(d, axis=1)[:, :k]
    mean_future = thigh[nearest].mean(axis=1)
    return {"windows": int(len(n)), "distance": float(np.sqrt(np.take_along_axis(d, nearest, 1)).mean()),
            "ptp_each": float(np.ptp(thigh[nearest], axis=2).mean()), "ptp_mean": float(np.ptp(mean_future, axis=1).mean()),
            "spread": float(np.sqrt(((thigh[nearest] - mean_future[:, None]) ** 2).mean())),
            "random_pairs": float(np.sqrt(((thigh[q] - thigh[rng.choice(len(n), queries)]) ** 2).mean()))}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dataset")
    p.add_argument("--checkpoint", default="models/checkpoints/dynaflow_go1", help="whose state std scales the distance")
    p.add_argument("--trajectories", type=int, default=4000)
    p.add_argument("--queries", type=int, default=300)
    p.add_argument("--neighbours", type=int, default=8)
    p.add_argument("--from-time", type=float, default=0.8, help="s; leave out windows that start earlier")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    ds = load_dataset(a.dataset, check_model=False)
    sel = slice(0, a.trajectories)
    states, commands, gait = np.asarray(ds.states[sel]), np.asarray(ds.commands[sel]), np.asarray(ds.gait[sel])
    meta = json.loads((Path(a.checkpoint) / "checkpoint.json").read_text())
    std = np.asarray(meta["state_normalizer"]["std"])
    rng = np.random.default_rng(a.seed)
    from_step = int(round(a.from_time / ds.meta.get("control_dt", 0.02)))
    print(f"{a.dataset}: {len(states)} trajectories; {a.neighbours} nearest first states of other trajectories per "
          f"query, {a.queries} queries; front-right thigh over {H} steps (rad)")
    print("| gait | v_x | windows | neighbour distance (std) | peak-to-peak each / their mean | spread about the mean | random pairs |")
    print("|---|---|---|---|---|---|---|")
    for name, vx in CASES:
        r = ambiguity(states, commands, gait, std, GAITS.index(name), vx, from_step, a.queries, a.neighbours, rng)
        print(f"| {name} | {vx} | {r['windows']} | {r['distance']:.2f} | {r['ptp_each']:.3f} / {r['ptp_mean']:.3f} "
              f"({r['ptp_mean'] / r['ptp_each']:.2f}) | {r['spread']:.3f} | {r['random_pairs']:.3f} |")


if __name__ == "__main__":
    main()
