"""CLI: `dynaflow model info`, `dynaflow bench physics`."""

from __future__ import annotations

import json

from dynaflow_drake.physics.model import load_model, model_hash
from dynaflow_drake.robot.config import GO1


def register(subparsers, bench) -> None:
    model = subparsers.add_parser("model", help="the Go1 model").add_subparsers(dest="model_command", metavar="ACTION", required=True)
    info = model.add_parser("info", help="print the model's key numbers as one JSON object")
    info.set_defaults(func=_model_info)

    physics = bench.add_parser("physics", help="time Φ: MJX and MuJoCo C forward, gradient, batched throughput against bare mjx.step")
    physics.add_argument("--horizon", type=int, default=16)
    physics.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 16, 64, 256])
    physics.add_argument("--repeats", type=int, default=10)
    physics.add_argument("--no-grad", action="store_true", help="skip the gradient (its compile takes ~1 min on CPU)")
    physics.add_argument("--no-mujoco-c", action="store_true", help="skip the batched MuJoCo C column (slow at GPU batch sizes)")
    physics.set_defaults(func=_bench_physics)


def _model_info(args) -> int:
    m = load_model(GO1)
    print(json.dumps({
        "model_path": GO1.to_dict()["model_path"],
        "nq": m.nq, "nv": m.nv, "nu": m.nu, "nbody": m.nbody, "ngeom": m.ngeom,
        "total_mass": float(m.body_subtreemass[1]),
        "control_dt": GO1.control_dt, "substeps": GO1.substeps, "timestep": float(m.opt.timestep),
        "kp": GO1.kp, "kd": GO1.kd, "action_scale": list(GO1.action_scale), "nominal_pose": list(GO1.nominal_pose),
        "joint_names": list(GO1.joint_names), "model_hash": model_hash(GO1),
    }))
    return 0


def _bench_physics(args) -> int:
    from dynaflow_drake.benchmark.physics import run  # JAX: only for this command

    return run(args)
