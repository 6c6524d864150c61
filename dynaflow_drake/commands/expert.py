"""CLI: `dynaflow expert train` (brax PPO on Φ) and `dynaflow expert eval` (any expert, targets of issue 3)."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import sys
from pathlib import Path

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.expert import get_expert
from dynaflow_drake.io import write_json_atomic
from dynaflow_drake.robot.config import GO1, REPO_ROOT

SHIPPED_POLICY = REPO_ROOT / "models" / "expert" / "expert_policy.npz"


def register(subparsers, bench) -> None:
    expert = subparsers.add_parser("expert", help="the gait-conditioned expert policy").add_subparsers(
        dest="expert_command", metavar="ACTION", required=True)

    train = expert.add_parser("train", help="train the expert with brax PPO on MJX (needs the `expert` extra; a GPU for the gpu config)")
    train.add_argument("--out", type=Path, required=True, help="run folder: expert_policy.npz, training_curve.json/.png")
    train.add_argument("--config", default="gpu",
                       help="PPO preset: gpu (one H100, ~7 min), cpu (a fine-tune on a 2-core CPU, 2 h) or cpu-tiny (smoke run)")
    train.add_argument("--timesteps", type=int, help="environment steps (default: the preset's)")
    train.add_argument("--max-minutes", type=float, help="wall-clock budget; training stops at the first evaluation past it")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--init-from", type=Path, help="start from a policy file (a fresh value network) or a run's "
                       "train_state.npz or folder (policy, value network and statistics): a fine-tune")
    train.add_argument("--reward-weight", action="append", default=[], metavar="TERM=W",
                       help="override one reward weight (docs/expert.md), e.g. contact_match=1.0; repeatable")
    train.add_argument("--resume", action="store_true", help="continue the run in --out from its latest evaluation")
    train.set_defaults(func=_train)

    ev = expert.add_parser("eval", help="fall rate, v_x tracking per speed bin and gait contact-pattern score over 5 s rollouts")
    ev.add_argument("--expert", default=str(SHIPPED_POLICY), help="'scripted' or a policy file/folder (default: the shipped policy)")
    ev.add_argument("--episodes", type=int, default=128, help="episodes per gait")
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument("--commands", choices=("issue", "declared"), default="issue",
                    help="command ranges: the issue's (v_x -1..2, v_y +-0.5, omega_z +-1) or the expert's declared range")
    ev.add_argument("--json", action="store_true", help="print the report as one JSON object instead of the table")
    ev.add_argument("--out", type=Path, help="also write the JSON report here")
    ev.set_defaults(func=_eval)


def _train(args) -> int:
    from dynaflow_drake.expert.ppo import preset, train  # JAX: only for this command

    ppo = preset(args.config)
    if args.timesteps is not None:
        if args.timesteps < 1:
            raise UserInputError(f"--timesteps: expected >= 1, got {args.timesteps}")
        ppo = dataclasses.replace(ppo, num_timesteps=args.timesteps)
    if args.max_minutes is not None:
        if args.max_minutes <= 0:
            raise UserInputError(f"--max-minutes: expected > 0, got {args.max_minutes}")
        ppo = dataclasses.replace(ppo, max_minutes=args.max_minutes)
    if importlib.util.find_spec("brax") is None:
        raise UserInputError("expert train needs brax: pip install -e '.[expert]'")
    from dynaflow_drake.expert.env import EnvConfig  # brax: checked above

    env_cfg = EnvConfig(weights=reward_weights(args.reward_weight))
    summary = train(args.out, GO1, ppo, seed=args.seed, env_cfg=env_cfg, init_from=args.init_from, resume=args.resume,
                    log=lambda s: print(s, flush=True))
    print(json.dumps(summary))
    return 0


def reward_weights(overrides: list[str]):
    """RewardWeights with TERM=W overrides; an unknown term or a bad number is a UserInputError."""
    from dynaflow_drake.expert.env import RewardWeights  # brax: only for training

    names, values = {f.name for f in dataclasses.fields(RewardWeights)}, {}
    for item in overrides:
        name, _, w = item.partition("=")
        if name not in names:
            raise UserInputError(f"--reward-weight {item}: expected TERM=W with TERM one of {sorted(names)}")
        try:
            values[name] = float(w)
        except ValueError:
            raise UserInputError(f"--reward-weight {item}: expected a number after '='") from None
    return RewardWeights(**values)


def _eval(args) -> int:
    from dynaflow_drake.expert.evaluate import EvalConfig, evaluate, format_report  # JAX: only for this command

    expert = get_expert(args.expert, GO1)
    ec = EvalConfig(episodes_per_gait=args.episodes, seed=args.seed)
    if args.commands == "declared":
        low, high = expert.command_range
        ec = dataclasses.replace(ec, command_low=tuple(low), command_high=tuple(high))
    log = lambda s: print(s, file=sys.stderr if args.json else sys.stdout, flush=True)
    report = evaluate(expert, GO1, ec, log=log)
    if args.out:
        write_json_atomic(args.out, report)
    print(json.dumps(report) if args.json else format_report(report))
    return 0
