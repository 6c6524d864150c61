"""CLI: `dynaflow train`, `dynaflow sample`, `dynaflow bench train`, `dynaflow bench plan`."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path


def register(subparsers, bench) -> None:
    train = subparsers.add_parser("train", help="train DynaFlow (or a baseline) on a dataset")
    train.add_argument("--dataset", type=Path, required=True)
    train.add_argument("--config", default="default",
                       help="preset (default, default-fast, command-fast, small, command-small, gallop) or a YAML/JSON file")
    train.add_argument("--method", choices=("dynaflow", "vanilla", "sa"), help="overrides the config's method")
    train.add_argument("--steps", type=int, help="overrides the config's number of steps")
    train.add_argument("--batch-size", type=int, help="overrides the config's global batch size")
    train.add_argument("--out", type=Path, required=True)
    train.add_argument("--mix", type=Path, metavar="DATASET",
                       help="a second dataset (e.g. recovery data) that supplies the config's mix_fraction of every batch")
    train.add_argument("--resume", action="store_true", help="continue the checkpoint in --out")
    train.add_argument("--max-minutes", type=float, help="stop (with a checkpoint) after this much wall time")
    train.add_argument("--init-from", type=Path, metavar="CHECKPOINT",
                       help="start from a checkpoint's EMA weights, normalizers and step (fresh optimizer), e.g. a shipped one")
    train.add_argument("--cpu-devices", type=int, metavar="N",
                       help="on a CPU host, split it into N JAX devices that train in parallel (e.g. the core count; "
                            "about 2x the windows/s on 2 cores, docs/training.md)")
    train.add_argument("--distributed", action="store_true", help="multi-host: call jax.distributed.initialize() first (env-configured)")
    train.set_defaults(func=_train)

    sample = subparsers.add_parser("sample", help="sample plans from held-out windows of a dataset")
    sample.add_argument("--checkpoint", type=Path, required=True)
    sample.add_argument("--dataset", type=Path, required=True)
    sample.add_argument("--n", type=int, default=16)
    sample.add_argument("--flow-steps", type=int, default=1)
    sample.add_argument("--seed", type=int, default=0)
    sample.add_argument("--out", type=Path, required=True, help=".npz with x0, cond, states, actions, reference")
    sample.set_defaults(func=_sample)

    bt = bench.add_parser("train", help="training step time, windows/s, compile time, peak memory, minutes per 25.6 M windows")
    bt.add_argument("--config", default="default", help="preset or file (e.g. default-fast)")
    bt.add_argument("--method", choices=("dynaflow", "vanilla", "sa"), default="dynaflow")
    bt.add_argument("--batch-size", type=int, help="overrides the config's batch size")
    bt.add_argument("--steps", type=int, default=20)
    bt.add_argument("--cpu-devices", type=int, metavar="N", help="as for train")
    bt.add_argument("--lock", metavar="FILE", help="time the steps while holding this file lock (parallel benches time one at a time)")
    bt.set_defaults(func=_bench_train)

    bp = bench.add_parser("plan", help="one replan's latency (p50/p95) of a checkpoint")
    bp.add_argument("--checkpoint", type=Path, required=True)
    bp.add_argument("--flow-steps", type=int, default=1)
    bp.add_argument("--repeats", type=int, default=200)
    bp.set_defaults(func=_bench_plan)


def _train(args) -> int:
    from dynaflow_drake.jax_setup import use_cpu_devices  # JAX: only for this command

    if args.cpu_devices is not None:
        use_cpu_devices(args.cpu_devices)  # before any JAX computation starts the backend
    from dynaflow_drake.flow.config import TrainConfig  # flax: only for this command
    from dynaflow_drake.flow.train import NonFiniteError, train  # JAX: only for this command

    if args.distributed:
        import jax  # JAX: only for this command

        jax.distributed.initialize()
    config = TrainConfig.load(args.config)
    overrides = {k: v for k, v in (("method", args.method), ("steps", args.steps), ("batch_size", args.batch_size)) if v is not None}
    config = dataclasses.replace(config, **overrides)
    try:
        max_seconds = None if args.max_minutes is None else 60 * args.max_minutes
        last = train(args.dataset, config, args.out, resume=args.resume, max_seconds=max_seconds, init_from=args.init_from,
                     mix=args.mix)
    except NonFiniteError as e:
        print(f"dynaflow train: stopped: {e}")
        return 1
    print(json.dumps(last))
    print(f"checkpoint: {args.out}")
    return 0


def _sample(args) -> int:
    from dynaflow_drake.flow.evaluation import sample_held_out  # JAX: only for this command

    summary = sample_held_out(args.checkpoint, args.dataset, args.n, args.flow_steps, args.seed, args.out)
    print(json.dumps(summary))
    return 0


def _bench_train(args) -> int:
    from dynaflow_drake.jax_setup import use_cpu_devices  # JAX: only for this command

    if args.cpu_devices is not None:
        use_cpu_devices(args.cpu_devices)  # before any JAX computation starts the backend
    from dynaflow_drake.benchmark.training import bench_train  # JAX: only for this command

    print(json.dumps(bench_train(args.config, args.method, args.batch_size, args.steps, args.lock)))
    return 0


def _bench_plan(args) -> int:
    from dynaflow_drake.benchmark.training import bench_plan  # JAX: only for this command

    print(json.dumps(bench_plan(args.checkpoint, args.flow_steps, args.repeats)))
    return 0
