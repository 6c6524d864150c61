"""One-shot GPU run: train the expert with the gpu PPO preset, evaluate it, print the eval table last.

    python benchmarks/gpu_expert.py --out runs/expert_gpu [--timesteps N] [--max-minutes M] [--episodes N] [--ship]

Writes OUT/expert_policy.npz, OUT/training_curve.{json,png}, OUT/eval.json and OUT/train_summary.json.
--ship also copies the policy and its reports to models/expert/ (what `dynaflow expert eval` loads by default).
Needs jax (CUDA), flax, optax, mujoco, mujoco-mjx and brax; imports no pydrake.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from dynaflow_drake.commands.expert import SHIPPED_POLICY  # noqa: E402
from dynaflow_drake.expert.evaluate import EvalConfig, evaluate, format_report  # noqa: E402
from dynaflow_drake.expert.policy import load_expert  # noqa: E402
from dynaflow_drake.expert.ppo import CURVE_JSON, CURVE_PNG, preset, train  # noqa: E402
from dynaflow_drake.io import write_bytes_atomic, write_json_atomic  # noqa: E402
from dynaflow_drake.jax_setup import enable_compilation_cache  # noqa: E402
from dynaflow_drake.machine import machine_info  # noqa: E402
from dynaflow_drake.robot.config import GO1  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--config", default="gpu")
    ap.add_argument("--timesteps", type=int)
    ap.add_argument("--max-minutes", type=float)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--episodes", type=int, default=256, help="eval episodes per gait")
    ap.add_argument("--ship", action="store_true", help="copy the policy and reports to models/expert/")
    args = ap.parse_args()

    enable_compilation_cache()
    print(json.dumps({"machine": machine_info()}), flush=True)
    ppo = preset(args.config)
    if args.timesteps:
        ppo = dataclasses.replace(ppo, num_timesteps=args.timesteps)
    if args.max_minutes:
        ppo = dataclasses.replace(ppo, max_minutes=args.max_minutes)
    t0 = time.perf_counter()
    summary = train(args.out, GO1, ppo, seed=args.seed, log=lambda s: print(s, flush=True))
    write_json_atomic(args.out / "train_summary.json", summary)
    t1 = time.perf_counter()
    print(f"[gpu_expert] training took {t1 - t0:.0f} s; evaluating ...", flush=True)

    expert = load_expert(args.out / "expert_policy.npz", GO1)
    report = evaluate(expert, GO1, EvalConfig(episodes_per_gait=args.episodes, seed=args.seed), log=lambda s: print(s, flush=True))
    report["policy_training"] = expert.meta["training"]
    write_json_atomic(args.out / "eval.json", report)
    print(f"[gpu_expert] evaluation took {time.perf_counter() - t1:.0f} s", flush=True)
    if args.ship:
        dest = SHIPPED_POLICY.parent
        for name in ("expert_policy.npz", CURVE_JSON, CURVE_PNG, "eval.json", "train_summary.json"):
            if (args.out / name).exists():
                write_bytes_atomic(dest / name, (args.out / name).read_bytes())
        print(f"[gpu_expert] copied the policy and reports to {dest}", flush=True)
    print(format_report(report), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
