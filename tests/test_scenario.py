"""Scenario schema: YAML loading with tags, overrides, the realized dump, and one-line errors naming the key."""

from pathlib import Path

import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.disturbances.base import Uniform
from dynaflow_drake.disturbances.push import Push
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import REPO_ROOT

SCENARIOS = sorted((REPO_ROOT / "scenarios").glob("*.yaml"))


def _write(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_shipped_scenarios_load():
    ours = {"trot_closed_loop", "bound_closed_loop", "gait_transition", "open_loop_chain", "push_trial", "stand"}
    assert {p.stem for p in SCENARIOS} >= ours
    for path in SCENARIOS:
        s = sc.load_scenario(path)
        assert s.description or path.stem not in ours, path


def test_shipped_scenarios_and_their_controller():
    s = sc.load_scenario(REPO_ROOT / "scenarios" / "trot_closed_loop.yaml")
    assert isinstance(s.controller, sc.DynaFlow) and isinstance(s.robot, sc.MujocoGo1)
    assert (s.controller.actions_per_plan, s.controller.replan_period, s.controller.ensemble_plans) == (2, 0.04, 2)
    assert s.commands[0].velocity[0] == 1.5 and s.commands[0].gait == "trot"
    g = sc.load_scenario(REPO_ROOT / "scenarios" / "gait_transition.yaml")
    assert [c.gait for c in g.commands] == ["trot", "bound"] and all(c.velocity[0] == 1.5 for c in g.commands)
    o = sc.load_scenario(REPO_ROOT / "scenarios" / "open_loop_chain.yaml")
    assert isinstance(o.controller, sc.OpenLoopChain) and o.controller.num_actions == 450 and o.duration == 9.0
    assert (o.corridor.length, o.corridor.width) == (4.0, 1.0)
    assert o.controller.actions_per_segment == 12 and isinstance(o.controller.path_keeping.path, sc.StraightLine)
    assert o.controller.planner.oscillation_gain == {} and s.controller.planner.gains() == {}
    for name in ("bound_closed_loop", "gait_transition"):  # the bound's front legs (flow.oscillation)
        planner = sc.load_scenario(REPO_ROOT / "scenarios" / f"{name}.yaml").controller.planner
        assert planner.gains() == {"bound": {"front": 1.2, "rear": 1.0}} and planner.key() != sc.PlannerConfig().key()
    assert sc.OpenLoopChain().path_keeping is None and sc.OpenLoopChain().actions_per_segment is None  # the paper's chain


def test_tags_select_variants_and_dump_round_trips(tmp_path):
    p = _write(tmp_path, """
duration: 3
robot: !MujocoGo1 {observation: {latency_ticks: 1, noise_std: {joint_velocity: 0.1}}}
controller: !OpenLoopChain {num_actions: 20, planner: {flow_steps: 2}, path_keeping: {path: !Waypoints {points: [[2, 0.5], [4, 0]]}}}
disturbances: [!Push {magnitude: 10}, !Push {magnitude: !Uniform {min: 5, max: 6}, seed: 3}]
""")
    s = sc.load_scenario(p)
    assert isinstance(s.controller, sc.OpenLoopChain) and s.controller.planner.flow_steps == 2
    assert s.controller.path_keeping.path == sc.Waypoints([[2.0, 0.5], [4.0, 0.0]])
    assert [type(d) for d in s.disturbances] == [Push, Push] and s.disturbances[1].magnitude == Uniform(5.0, 6.0)
    assert s.robot.observation.noise_std == {"joint_velocity": 0.1}
    again = sc.load_scenario(_write(tmp_path, sc.dump_scenario(s), "dumped.yaml"))
    assert again == s


def test_set_overrides_keep_the_rest_and_go_through_tagged_fields(tmp_path):
    base = REPO_ROOT / "scenarios" / "trot_closed_loop.yaml"
    s = sc.load_scenario(base, overrides=["controller.planner.flow_steps=4", "controller.latency_ticks=2",
                                          "duration=1.5", "robot.observation.latency_ticks=1"])
    assert isinstance(s.controller, sc.DynaFlow)
    assert (s.controller.planner.flow_steps, s.controller.latency_ticks, s.duration) == (4, 2, 1.5)
    assert s.controller.actions_per_plan == 2 and s.controller.planner.checkpoint.endswith("dynaflow_go1")
    assert s.robot.observation.latency_ticks == 1
    s = sc.load_scenario(base, overrides=["controller=!HoldPose {}"], scenario_text="{duration: 2, random_seed: 7}")
    assert isinstance(s.controller, sc.HoldPose) and (s.duration, s.random_seed) == (2.0, 7)
    s = sc.load_scenario(base, overrides=["disturbances=[!Push {magnitude: 12}]", "corridor.width=2"])
    assert s.disturbances == [Push(magnitude=12.0)] and s.corridor == sc.Corridor(width=2.0)


BAD = {
    "unknown key": ("durration: 3\n", "durration: unknown key"),
    "unknown nested key": ("controller: !DynaFlow {planner: {flowsteps: 2}}\n", "controller.planner.flowsteps: unknown key"),
    "wrong type": ("duration: abc\n", "duration: expected float, got 'abc'"),
    "non-integer": ("controller: !DynaFlow {actions_per_plan: 2.5}\n", "controller.actions_per_plan: expected int, got 2.5"),
    "unknown tag": ("controller: !Foo {}\n", "controller: unknown tag !Foo"),
    "python object tag": ("controller: !!python/object/apply:os.system {}\n", "controller: unknown tag tag:yaml.org,2002:python"),
    "python tag on a scalar": ("duration: !!python/object/apply:os.system ['true']\n", "invalid YAML"),
    "list expected": ("disturbances: {a: 1}\n", "disturbances: expected a list, got a mapping"),
    "string expected": ("robot: !MujocoGo1 {model: 3}\n", "robot.model: expected str, got 3"),
    "YAML syntax": ("duration: [1,\n", "invalid YAML at line"),
    "empty file": ("", "empty document"),
    "top-level list": ("[1, 2]\n", "expected a mapping of scenario fields"),
    "unknown gait": ("commands: [{gait: walk}]\n", "commands[0].gait: expected one of"),
    "inconsistent replan period": ("controller: !DynaFlow {replan_period: 0.2}\n", "controller.replan_period: expected"),
    "latency too long": ("controller: !DynaFlow {latency_ticks: 6}\n", "controller.latency_ticks: expected"),
    "unknown noise group": ("robot: !MujocoGo1 {observation: {noise_std: {foo: 1}}}\n", "robot.observation.noise_std.foo"),
    "tag on a plain field": ("corridor: !Corridor {}\n", "corridor: unexpected tag"),
    "bad range": ("disturbances: [!Push {magnitude: !Uniform {min: 5, max: 1}}]\n",
                  "disturbances[0].magnitude: expected a number or !Uniform {min, max} with min <= max"),
    "untagged range": ("disturbances: [!Push {magnitude: {min: 0, max: 1}}]\n",
                       "disturbances[0].magnitude: expected float or !Uniform {...}, got a mapping"),
    "old random tag": ("disturbances: [!RandomPush {}]\n", "disturbances[0]: unknown tag !RandomPush (expected one of !Push,"),
    "failure criterion": ("failure: never\n", "failure: expected one of"),
    "negative path gain": ("controller: !OpenLoopChain {path_keeping: {heading_gain: -1}}\n",
                           "controller.path_keeping.heading_gain: expected a number >= 0, got -1.0"),
    "waypoint at the start": ("controller: !OpenLoopChain {path_keeping: {path: !Waypoints {points: [[0, 0]]}}}\n",
                              "controller.path_keeping.path.points: expected points apart"),
    "oscillation gain of an unknown gait": ("controller: !DynaFlow {planner: {oscillation_gain: {walk: {front: 1.2}}}}\n",
                                            "controller.planner.oscillation_gain: unknown gait 'walk'"),
    "oscillation gain out of range": ("controller: !DynaFlow {planner: {oscillation_gain: {bound: {front: 0}}}}\n",
                                      "controller.planner.oscillation_gain.bound.front: expected a number in (0, 5], got 0"),
    "waypoint not a pair": ("controller: !OpenLoopChain {path_keeping: {path: !Waypoints {points: [[1]]}}}\n",
                            "controller.path_keeping.path.points: expected a list of [forward, left] pairs"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_scenarios_raise_one_line_naming_file_and_key(tmp_path, case):
    text, expected = BAD[case]
    path = _write(tmp_path, text)
    with pytest.raises(UserInputError) as e:
        sc.load_scenario(path)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(path)) and expected in msg, msg


@pytest.mark.parametrize("item, expected", [
    ("nokey", "expected key.path=value"),
    ("controller.planner.nope=1", "controller.planner has no field 'nope'"),
    ("duration.x=1", "duration is not a mapping"),
    ("controller.actions_per_plan=x", "controller.actions_per_plan: expected int"),
])
def test_bad_overrides(item, expected):
    with pytest.raises(UserInputError, match="--set") as e:
        sc.load_scenario(REPO_ROOT / "scenarios" / "trot_closed_loop.yaml", overrides=[item])
    assert expected in str(e.value) and "\n" not in str(e.value)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(UserInputError, match=r"robot.model: MJCF model file not found: nope.xml"):
        sc.robot_config(sc.load_scenario(_write(tmp_path, "robot: !MujocoGo1 {model: nope.xml}\n")))
    with pytest.raises(UserInputError, match=r"cannot read the scenario file"):
        sc.load_scenario(tmp_path / "absent.yaml")


def test_hardware_robot_is_a_tagged_variant():
    s = sc.load_scenario(scenario_text="{robot: !Go1Hardware {robot_port: 8008}, controller: !HoldPose {}}")
    assert type(s.robot).__name__ == "Go1Hardware" and s.robot.robot_port == 8008
    with pytest.raises(UserInputError, match="disturbances: expected an empty list with a hardware robot"):
        sc.load_scenario(scenario_text="{robot: !Go1Hardware {}, disturbances: [!Push {}]}")
    with pytest.raises(UserInputError, match="robot.robot_port: expected int"):
        sc.load_scenario(scenario_text="{robot: !Go1Hardware {robot_port: abc}}")
