"""The benchmark grids (quick, full) and the scenario of each cell, from standing (the keyframe).

Cells: tracking (gait x commanded v_x, and v_y / omega_z cells at v_x 1.0 trot), a trot -> bound -> trot
switch at 1.5 m/s, the push of scenarios/push_trial.yaml per gait, and the 450-action open-loop chain
corridor of scenarios/open_loop_chain.yaml per gait. Every receding-horizon cell runs the same controller
(CONTROLLER), the push and corridor cells keep their scenario file's duration, push and failure criterion.
"""

from __future__ import annotations

import dataclasses

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.oscillation import gain_table
from dynaflow_drake.robot.config import REPO_ROOT, Go1Config

# 25 Hz replanning with a 2-plan temporal ensemble and the bound's front legs' oscillation gain, as the shipped
# scenarios (the best of the shipped model's grid)
CONTROLLER = {"actions_per_plan": 2, "latency_ticks": 0, "flow_steps": 1, "ensemble_plans": 2,
              "oscillation_gain": {"bound": {"front": 1.2}}}
RAMP_S = 1.0  # the command ramps from standing over this long
SCENARIOS = REPO_ROOT / "scenarios"


@dataclasses.dataclass(frozen=True)
class Grid:
    """Cells and seeds of one grid (seeds first_seed .. first_seed + seeds - 1 are the trials' random_seed: planner
    noise keys)."""

    name: str
    seeds: int
    duration: float  # s, of tracking and switch cells
    gaits: tuple[str, ...]
    speeds: tuple[float, ...]  # commanded v_x per gait
    turns: tuple[tuple[float, float, float], ...]  # extra trot cells (v_x, v_y, omega_z)
    switch_times: tuple[float, float] | None  # trot -> bound, bound -> trot (s), at 1.5 m/s; None: no switch cell
    push_gaits: tuple[str, ...]
    corridor_gaits: tuple[str, ...]
    settle_s: float = 2.0  # metrics count the ticks from here on
    first_seed: int = 0

    def seed_list(self) -> list[int]:
        """The trials' random seeds, one per trial of each cell."""
        return list(range(self.first_seed, self.first_seed + self.seeds))


GRIDS = {
    "quick": Grid("quick", seeds=3, duration=6.0, gaits=("trot", "bound"), speeds=(0.5, 1.5), turns=(),
                  switch_times=(2.0, 4.0), push_gaits=("trot",), corridor_gaits=("trot",)),
    "full": Grid("full", seeds=10, duration=10.0, gaits=("trot", "bound"), speeds=(0.5, 1.0, 1.5, 2.0),
                 turns=((1.0, 0.3, 0.0), (1.0, -0.3, 0.0), (1.0, 0.0, 0.5), (1.0, 0.0, -0.5)),
                 switch_times=(4.0, 7.0), push_gaits=("trot", "bound"), corridor_gaits=("trot", "bound")),
}


@dataclasses.dataclass(frozen=True)
class Cell:
    """One cell: kind tracking | switch | push | corridor, its (first) gait and commanded velocity."""

    name: str
    kind: str
    gait: str
    velocity: tuple[float, float, float]


def with_seeds(grid: Grid, seeds: int | None, first_seed: int | None) -> Grid:
    """The grid with another number of seeds and/or first seed (None: the grid's own); a one-line error if not >= 1 / >= 0."""
    if seeds is not None and seeds < 1:
        raise UserInputError(f"--seeds: expected >= 1 trials per cell, got {seeds}")
    if first_seed is not None and first_seed < 0:
        raise UserInputError(f"--first-seed: expected a seed >= 0, got {first_seed}")
    return dataclasses.replace(grid, seeds=grid.seeds if seeds is None else seeds,
                               first_seed=grid.first_seed if first_seed is None else first_seed)


def cells(grid: Grid) -> list[Cell]:
    """The grid's cells in table order."""
    out = [Cell(f"{g} vx={v:g}", "tracking", g, (v, 0.0, 0.0)) for g in grid.gaits for v in grid.speeds]
    out += [Cell(f"trot vx={v[0]:g} {_turn(v)}", "tracking", "trot", v) for v in grid.turns]
    if grid.switch_times is not None:
        out.append(Cell("switch trot>bound>trot vx=1.5", "switch", "trot", (1.5, 0.0, 0.0)))
    out += [Cell(f"push {g}", "push", g, (1.0, 0.0, 0.0)) for g in grid.push_gaits]
    out += [Cell(f"corridor {g}", "corridor", g, (0.5, 0.0, 0.0)) for g in grid.corridor_gaits]
    return out


def _turn(v) -> str:
    return f"vy={v[1]:+g}" if v[1] else f"wz={v[2]:+g}"


def describe(grid: Grid) -> str:
    """What the grid contains, in one sentence (CLI help and docs)."""
    parts = [f"{' and '.join(grid.gaits)} at v_x {', '.join(f'{v:g}' for v in grid.speeds)} m/s"]
    if grid.turns:
        parts.append("trot at " + " / ".join(f"vx={v[0]:g} {_turn(v)}" for v in grid.turns))
    if grid.switch_times is not None:
        parts.append(f"the trot→bound→trot switch at 1.5 m/s (at {grid.switch_times[0]:g} s and {grid.switch_times[1]:g} s)")
    if grid.push_gaits:
        parts.append(f"the push_trial.yaml push ({', '.join(grid.push_gaits)})")
    if grid.corridor_gaits:
        parts.append(f"the open_loop_chain.yaml corridor ({', '.join(grid.corridor_gaits)})")
    return (f"{grid.name}: " + ", ".join(parts) + f"; {grid.seeds} seeds, {grid.duration:g} s tracking and switch cells, "
            f"metrics after {grid.settle_s:g} s")


def _tracking_scenario(cell: Cell, grid: Grid):
    from dynaflow_drake.composition import scenario as sc  # pydrake: not at CLI startup (the CLI imports this module)

    commands = [sc.CommandSegment(0.0, cell.gait, list(cell.velocity), RAMP_S)]
    if cell.kind == "switch":
        t1, t2 = grid.switch_times
        commands += [sc.CommandSegment(t1, "bound", list(cell.velocity)), sc.CommandSegment(t2, "trot", list(cell.velocity))]
    return sc.Scenario(description=f"closed-loop benchmark: {cell.name}", duration=grid.duration, commands=commands)


def _file_scenario(cell: Cell, name: str):
    from dynaflow_drake.composition import scenario as sc  # pydrake: not at CLI startup (the CLI imports this module)

    s = sc.load_scenario(SCENARIOS / name)
    s.commands = [dataclasses.replace(c, gait=cell.gait) for c in s.commands]
    s.description = f"closed-loop benchmark: {cell.name} ({name})"
    return s


def corridor_chain() -> dict:
    """The open-loop chain of the corridor cells (open_loop_chain.yaml's): actions per segment (None: the horizon) and
    its path keeping (None: the schedule's fixed command), for results.json."""
    from dynaflow_drake.composition import scenario as sc  # pydrake: not at CLI startup (the CLI imports this module)

    chain = sc.load_scenario(SCENARIOS / "open_loop_chain.yaml").controller
    keep = chain.path_keeping
    if keep is not None:
        keep = {**dataclasses.asdict(keep), "path": {"type": type(keep.path).__name__, **dataclasses.asdict(keep.path)}}
    return {"actions_per_segment": chain.actions_per_segment, "path_keeping": keep}


def controller(actions_per_plan: int | None = None, ensemble_plans: int | None = None,
               command_feedback: bool = False, flow_steps: int | None = None, oscillation_gain: dict | None = None) -> dict:
    """The benchmark's controller settings (CONTROLLER), with another replanning window, plan ensemble, number of
    flow steps and oscillation gain ({}: none) if given, and with `command_feedback` the scenarios' default
    CommandFeedback (its fields, as results.json records them)."""
    horizon = Go1Config.horizon  # the plans' length (every shipped checkpoint's)
    out = dict(CONTROLLER)
    for flag, value, unit in (("actions-per-plan", actions_per_plan, "control ticks per plan"),
                              ("ensemble-plans", ensemble_plans, "plans averaged")):
        if value is None:
            continue
        if not 1 <= value <= horizon:
            raise UserInputError(f"--{flag}: expected 1..{horizon} {unit}, got {value}")
        out[flag.replace("-", "_")] = value
    if flow_steps is not None:
        if flow_steps < 1:
            raise UserInputError(f"--flow-steps: expected >= 1 integration steps per plan, got {flow_steps}")
        out["flow_steps"] = flow_steps
    if oscillation_gain is not None:
        gain_table(oscillation_gain, "--oscillation-gain")
        out["oscillation_gain"] = oscillation_gain
    if command_feedback:
        from dynaflow_drake.composition import scenario as sc  # pydrake: not at CLI startup

        out["command_feedback"] = dataclasses.asdict(sc.CommandFeedback())
    return out


def trial_scenarios(cell: Cell, grid: Grid, checkpoint: str, method: str, control: dict = CONTROLLER,
                    disturbances: tuple = (), compensation: list | None = None) -> list:
    """The cell's validated trial scenarios (one per seed) driven by the checkpoint under `control` (the corridor:
    its file's own replanning), or for method "expert" by the policy at that path (no corridor: []), each with
    `disturbances` added to the cell's and, if given, the robot's motors compensating `compensation` N·m of joint
    friction (robot.friction_compensation.torque); no replay, no plots."""
    from dynaflow_drake.composition import scenario as sc  # pydrake: not at CLI startup (the CLI imports this module)

    if cell.kind in ("tracking", "switch"):
        base = _tracking_scenario(cell, grid)
    else:
        base = _file_scenario(cell, "push_trial.yaml" if cell.kind == "push" else "open_loop_chain.yaml")
    base.visualization.replay_html, base.plots = False, False
    base.disturbances = list(base.disturbances) + list(disturbances)
    if compensation is not None:
        base.robot.friction_compensation = sc.FrictionCompensation(torque=list(compensation))
    if method == "expert":
        if cell.kind == "corridor":
            return []
        base.controller = sc.Expert(policy=checkpoint)
        return _validated([dataclasses.replace(base, random_seed=seed) for seed in grid.seed_list()])
    if cell.kind == "corridor":  # open loop: the chain's own planner settings, the benchmark's checkpoint
        base.controller.planner = dataclasses.replace(base.controller.planner, checkpoint=checkpoint,
                                                      flow_steps=control["flow_steps"])
        return _validated([dataclasses.replace(base, random_seed=seed) for seed in grid.seed_list()])
    gains = {gait: sc.LegGains(**legs) for gait, legs in control.get("oscillation_gain", {}).items()}
    planner = sc.PlannerConfig(checkpoint, control["flow_steps"], oscillation_gain=gains)
    base.controller = sc.DynaFlow(planner=planner,
                                  actions_per_plan=control["actions_per_plan"], latency_ticks=control["latency_ticks"],
                                  ensemble_plans=control.get("ensemble_plans", 1),
                                  command_feedback=_feedback(control.get("command_feedback")))
    return _validated([dataclasses.replace(base, random_seed=seed) for seed in grid.seed_list()])


def _feedback(fields: dict | None):
    from dynaflow_drake.composition import scenario as sc  # pydrake: not at CLI startup (the CLI imports this module)

    return None if fields is None else sc.CommandFeedback(**fields)


def _validated(trials: list) -> list:
    from dynaflow_drake.composition import scenario as sc  # pydrake: not at CLI startup (the CLI imports this module)

    for s in trials:
        sc.validate(s, cfg=sc.robot_config(s))
    return trials
