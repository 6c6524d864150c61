"""Does a single plan follow its command? Plans from the same dataset states under swept v_x commands.

For each gait, `n_states` states of that gait are drawn from the dataset (seeded); each is planned once per
commanded v_x (same fixed noise), and the plan's mean body-frame forward speed over its horizon is fitted
against the command by least squares: gain 1 means the plan's speed moves one for one with the command, 0 means
the plan ignores it. The intercept and the mean speed per command are reported beside it. The dataset may come
from another model version: its states are only the plans' starting points.
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.data.conditioning import GAITS, conditioning
from dynaflow_drake.data.dataset import load_dataset
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.robot import state as S


def command_response(checkpoint, dataset, commands=(0.0, 0.5, 1.0, 1.5, 2.0), n_states: int = 48, seed: int = 0) -> dict:
    """{gait: {gain, intercept, mean_speed per command}} of the checkpoint's plans from dataset states."""
    ds = load_dataset(dataset, check_model=False)  # its states are only starting points for the plans
    commands = np.asarray(commands, float)
    planner = load_planner(checkpoint, fixed_noise_seed=seed, batch=n_states)
    rng = np.random.default_rng(seed)
    out = {}
    for gait in ("trot", "bound"):
        g = GAITS.index(gait)
        where = np.argwhere(ds.gait[:, : ds.n_steps - planner.horizon] == g)
        if len(where) < n_states:
            raise UserInputError(f"{dataset}: fewer than {n_states} states of gait {gait}")
        pick = where[rng.choice(len(where), n_states, replace=False)]
        x0 = ds.states[pick[:, 0], pick[:, 1]].astype(np.float64)
        speeds = []
        for v in commands:
            c = conditioning(x0, np.full(n_states, g), np.tile([v, 0.0, 0.0], (n_states, 1)))
            states, _ = planner.plan_batch(x0, c)
            speeds.append(S.body_linear_velocity(states)[..., 0].mean(axis=1))  # (n_states,)
        speeds = np.stack(speeds)  # (commands, n_states)
        gain, intercept = np.polyfit(np.repeat(commands, n_states), speeds.ravel(), 1)
        out[gait] = {"gain": float(gain), "intercept": float(intercept),
                     "mean_speed": {f"{v:g}": float(s) for v, s in zip(commands, speeds.mean(axis=1))}}
    return {"checkpoint": str(checkpoint), "dataset": str(dataset), "n_states": n_states, "seed": seed, "gaits": out}


def format_response(r: dict) -> str:
    """A small table of command_response output."""
    lines = [f"{r['checkpoint']}: plan speed vs commanded v_x ({r['n_states']} states per gait from {r['dataset']})"]
    for gait, g in r["gaits"].items():
        speeds = ", ".join(f"{v}: {s:.2f}" for v, s in g["mean_speed"].items())
        lines.append(f"  {gait}: gain {g['gain']:.3f}, intercept {g['intercept']:.2f} m/s; mean speed per command {speeds}")
    return "\n".join(lines)
