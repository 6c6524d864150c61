"""CLI `dynaflow train-id`: the inverse-dynamics model of the Guidance and Tracker baselines."""

from __future__ import annotations

import json
from pathlib import Path

def register(subparsers, bench) -> None:
    p = subparsers.add_parser("train-id", help="train the inverse-dynamics MLP (x_t, x_t+1) -> u_t on a dataset with actions")
    p.add_argument("--dataset", type=Path, required=True, help="Simulation Rollouts (a dataset with actions)")
    p.add_argument("--out", type=Path, required=True, help="checkpoint directory to create")
    p.add_argument("--steps", type=int, help="Adam steps (default 4000)")
    p.add_argument("--batch-size", type=int, help="transitions per step (default 512)")
    p.add_argument("--hidden", type=int, nargs="+", metavar="WIDTH", help="hidden layer widths (default 512 512)")
    p.add_argument("--learning-rate", type=float, help="Adam learning rate (default 1e-3)")
    p.add_argument("--held-out-fraction", type=float, help="trajectories held out for the held-out error (default 0.1)")
    p.add_argument("--seed", type=int, help="split, initialization and batch seed (default 0)")
    p.add_argument("--action-scale", metavar="NAME", help="re-express the data's actions in this action scale first (e.g. "
                   "gallop, for checkpoints trained with it; docs/evaluation.md)")
    p.set_defaults(func=_train_id)


def _train_id(args) -> int:
    from dynaflow_drake.baselines.id_train import train_inverse_dynamics  # JAX: only for this command
    from dynaflow_drake.baselines.inverse_dynamics import IDConfig  # flax: only for this command

    given = {"steps": args.steps, "batch_size": args.batch_size, "hidden": args.hidden, "learning_rate": args.learning_rate,
             "held_out_fraction": args.held_out_fraction, "seed": args.seed}
    config = IDConfig.from_dict({k: v for k, v in given.items() if v is not None}, source="train-id")
    held = train_inverse_dynamics(args.dataset, config, args.out, action_scale=args.action_scale)
    print(json.dumps({k: held[k] for k in ("transitions", "action_rmse", "action_mae")}
                     | {"one_step_residual_median": held["one_step_residual"]["with_id_action"]["median"],
                        "floor_median": held["one_step_residual"]["with_recorded_action"]["median"]}))
    print(f"checkpoint: {args.out}")
    return 0
