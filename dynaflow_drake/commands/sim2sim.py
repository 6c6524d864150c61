"""CLI `dynaflow sim2sim`: the PPO expert and the DynaFlow planner on the MuJoCo and the Drake Go1, same commands
and seeds; closed-loop metrics per plant, the one-step dynamics gap per state group, and the overlay figure.
Writes sim2sim.json, sim2sim.md (the tables) and sim2sim.png into --out."""

from __future__ import annotations

import dataclasses
from pathlib import Path

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import write_bytes_atomic, write_json_atomic
from dynaflow_drake.machine import machine_info
from dynaflow_drake.robot.config import REPO_ROOT

DEFAULT_SCENARIO = REPO_ROOT / "scenarios" / "trot_closed_loop.yaml"
DEFAULT_EXPERT = REPO_ROOT / "models" / "expert" / "expert_policy.npz"


def register(subparsers, bench) -> None:
    p = subparsers.add_parser("sim2sim", help="expert and DynaFlow on the MuJoCo and Drake plants: metrics, one-step gap, figure")
    p.add_argument("--checkpoint", type=Path, required=True, help="DynaFlow checkpoint folder")
    p.add_argument("--expert", type=Path, default=DEFAULT_EXPERT, help="expert policy file (default: models/expert/expert_policy.npz)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="base scenario with a !MujocoGo1 robot (default: trot_closed_loop)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a base scenario field")
    p.add_argument("--drake", default="{}", metavar="YAML", help="!DrakeGo1 settings, e.g. '{time_step: 0.002, contact_model: hydroelastic}'")
    p.add_argument("--seeds", type=int, default=2, help="random seeds per controller and plant (default 2)")
    p.add_argument("--episodes", type=int, default=8, help="expert episodes for the one-step gap (default 8)")
    p.add_argument("--steps", type=int, default=50, help="ticks per gap episode (default 50)")
    p.set_defaults(func=_sim2sim)

    b = bench.add_parser("drake-plant", help="cost and fidelity of Drake plant settings in a scenario (realtime factor, one-step gaps)")
    b.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO, help="scenario with a !MujocoGo1 robot and a !DynaFlow controller")
    b.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY.PATH=VALUE", help="override a scenario field")
    b.add_argument("--settings", nargs="+", default=None, metavar="YAML",
                   help="!DrakeGo1 field mappings (default: a time-step and contact sweep)")
    b.add_argument("--reference-dt", type=float, default=0.00025, help="time step of the reference for the discretization gap (s)")
    b.add_argument("--expert", type=Path, default=DEFAULT_EXPERT, help="expert policy that makes the gap transitions")
    b.add_argument("--episodes", type=int, default=6, help="expert episodes for the gap (default 6)")
    b.add_argument("--steps", type=int, default=50, help="ticks per gap episode (default 50)")
    b.add_argument("--repeats", type=int, default=2, help="closed-loop runs per setting; the best realtime factor counts (default 2)")
    b.add_argument("--out", type=Path, default=None, help="also write drake_plant.json and drake_plant.md here")
    b.set_defaults(func=_bench)


def _sim2sim(args) -> int:
    from dynaflow_drake.composition import scenario as sc  # pydrake: only for this command
    from dynaflow_drake.expert.policy import load_expert  # JAX: only for this command
    from dynaflow_drake.sim2sim import gap as G  # JAX: only for this command
    from dynaflow_drake.sim2sim import report  # matplotlib: only for this command
    from dynaflow_drake.sim2sim.run import PLANTS, plant_scenarios, run_once  # JAX: only for this command
    from dynaflow_drake.composition.station import load_scenario_planner  # pydrake: only for this command

    for name in ("seeds", "episodes", "steps"):
        if getattr(args, name) < 1:
            raise UserInputError(f"--{name}: expected >= 1, got {getattr(args, name)}")
    base = sc.load_scenario(args.scenario, overrides=args.overrides)
    drake_text = "{robot: !DrakeGo1 " + args.drake + "}"
    drake_robot = sc.load_scenario(args.scenario, scenario_text=drake_text, overrides=args.overrides).robot
    drake_robot.validate("--drake")
    scenarios = plant_scenarios(base, drake_robot)
    cfg = sc.robot_config(base)
    controller = base.controller if isinstance(base.controller, sc.DynaFlow) else sc.DynaFlow()
    planner_config = dataclasses.replace(controller.planner, checkpoint=str(args.checkpoint))
    controller = dataclasses.replace(controller, planner=planner_config)
    planner, checkpoint = load_scenario_planner(planner_config)
    expert = load_expert(args.expert, cfg)

    runs, traces = {}, {}
    for name in ("expert", "dynaflow"):
        runs[name], traces[name] = {}, {}
        for plant in PLANTS:
            runs[name][plant] = []
            for seed in range(args.seeds):
                s = dataclasses.replace(scenarios[plant], random_seed=seed, controller=controller)
                r = run_once(s, name, planner=planner, expert=expert)
                runs[name][plant].append(r["summary"])
                if seed == 0:
                    traces[name][plant] = r
                print(f"[sim2sim] {name:>8} on {plant:>6}, seed {seed}: survived {r['summary']['survived']}, "
                      f"distance {r['summary']['distance']:.2f} m", flush=True)
    means = {c: {p: report.mean_over_seeds(runs[c][p]) for p in PLANTS} for c in runs}

    X, U = G.expert_transitions(expert, cfg, args.episodes, args.steps)
    drake_dt = scenarios["drake"].robot.time_step
    fine_cfg = dataclasses.replace(cfg, substeps=round(cfg.control_dt / drake_dt))  # MuJoCo at the Drake time step
    next_mj, next_mj_fine = G.mujoco_next(X, U, cfg), G.mujoco_next(X, U, fine_cfg)
    next_drake, gap_wall = G.drake_next(X, U, scenarios["drake"].robot, cfg)
    gaps = {"mujoco_vs_drake": G.group_gap(X, next_mj, next_drake),
            "mujoco_at_drake_time_step_vs_drake": G.group_gap(X, next_mj_fine, next_drake),
            "mujoco_vs_mujoco_at_drake_time_step": G.group_gap(X, next_mj, next_mj_fine)}
    print(f"[sim2sim] one-step gap over {len(X)} transitions ({gap_wall:.1f} s of Drake stepping)", flush=True)

    fine = f"MuJoCo at {fine_cfg.timestep * 1e3:g} ms"
    titles = {"mujoco_vs_drake": f"MuJoCo ({cfg.timestep * 1e3:g} ms steps) vs Drake",
              "mujoco_at_drake_time_step_vs_drake": f"{fine} vs Drake (the model difference at one time step)",
              "mujoco_vs_mujoco_at_drake_time_step": f"MuJoCo vs {fine} (MuJoCo's own time-step error)"}
    tables = f"## Closed loop ({args.scenario.name}, seeds 0..{args.seeds - 1}, seed means)\n\n{report.closed_loop_table(means)}\n"
    for key, title in titles.items():
        tables += f"\n## One-step gap, {title}: {len(X)} expert transitions\n\n{report.gap_table(gaps[key])}\n"
    out = Path(args.out)
    write_json_atomic(out / "sim2sim.json", {
        "scenario": str(args.scenario), "checkpoint": str(checkpoint), "expert": str(args.expert),
        "drake_robot": dataclasses.asdict(scenarios["drake"].robot),
        "seeds": args.seeds, "runs": runs, "means": means,
        "gap": {"transitions": len(X), "episodes": args.episodes, "steps": args.steps, **gaps}})
    write_bytes_atomic(out / "sim2sim.md", tables.encode())
    write_bytes_atomic(out / "sim2sim.png", report.figure(traces))
    print(tables)
    print(f"wrote {out / 'sim2sim.json'}, sim2sim.md, sim2sim.png")
    return 0


def _bench(args) -> int:
    from dynaflow_drake.composition import scenario as sc  # pydrake: only for this command
    from dynaflow_drake.expert.policy import load_expert  # JAX: only for this command
    from dynaflow_drake.benchmark.sim2sim import DEFAULT_SETTINGS, bench, table  # JAX: only for this command
    from dynaflow_drake.composition.station import load_scenario_planner  # pydrake: only for this command

    if not args.reference_dt > 0 or min(args.episodes, args.steps, args.repeats) < 1:
        raise UserInputError("--reference-dt, --episodes, --steps, --repeats: expected positive values")
    base = sc.load_scenario(args.scenario, overrides=args.overrides)
    if not isinstance(base.controller, sc.DynaFlow):
        raise UserInputError(f"{args.scenario}: controller: expected !DynaFlow, got !{type(base.controller).__name__}")
    planner, checkpoint = load_scenario_planner(base.controller.planner)
    expert = load_expert(args.expert, sc.robot_config(base))
    rows = bench(args.scenario, list(args.settings or DEFAULT_SETTINGS), args.reference_dt, expert, planner,
                 args.episodes, args.steps, args.overrides, args.repeats)
    text = table(rows, args.reference_dt)
    print(text)
    if args.out is not None:
        write_json_atomic(args.out / "drake_plant.json", {"scenario": str(args.scenario), "checkpoint": str(checkpoint),
                                                          "reference_dt": args.reference_dt, "machine": machine_info(), "rows": rows})
        write_bytes_atomic(args.out / "drake_plant.md", (text + "\n").encode())
    return 0
