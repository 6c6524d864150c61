"""Stations and diagrams from scenarios, with stub planners of the planner contract (no checkpoint needed)."""

import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_data

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot.config import GO1, REPO_ROOT
from dynaflow_drake.composition.station import build_diagram, make_station, realize_disturbances
from dynaflow_drake.composition import runner
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.systems.command_source import Segment, command_at
from dynaflow_drake.composition.path_chain import chain_summary
from dynaflow_drake.systems.open_loop import Chain, chain_plans

SIM_SCENARIOS = [p for p in sorted((REPO_ROOT / "scenarios").glob("*.yaml"))  # not the hardware ones
                 if (yaml_load_data(p.read_text()).get("robot") or {}).get("_tag", "!MujocoGo1") == "!MujocoGo1"]


class RolloutPlanner:
    """Random actions drawn from the key; states = the MuJoCo rollout of them (Φ's semantics)."""

    def __init__(self, cfg=GO1, amplitude=0.1):
        self.cfg, self.horizon, self.flow_steps = cfg, cfg.horizon, 1
        self.amplitude = amplitude
        self._rollout = MujocoRollout(cfg)

    def plan(self, x0, c, key=None):
        U = self.amplitude * np.random.default_rng(key).uniform(-1, 1, (self.horizon, 12))
        return self._rollout.rollout(x0, U), U


class CodedPlanner:
    """Action i of call n is the constant (n * horizon + i) * STEP: the executed actions reveal which plan and
    index drove each tick. Calls listed in `bad` return NaN (actions or states); calls in `slow` sleep."""

    STEP = 1e-3

    def __init__(self, cfg=GO1, nan_actions=(), nan_states=(), slow=(), sleep_s=0.0):
        self.cfg, self.horizon, self.flow_steps = cfg, cfg.horizon, 1
        self.nan_actions, self.nan_states, self.slow, self.sleep_s = set(nan_actions), set(nan_states), set(slow), sleep_s
        self.calls = []

    def plan(self, x0, c, key=None):
        n = len(self.calls)
        self.calls.append((np.array(x0), np.array(c), key))
        if n in self.slow:
            time.sleep(self.sleep_s)
        U = np.repeat(((n * self.horizon + np.arange(self.horizon)) * self.STEP)[:, None], 12, axis=1)
        X = np.zeros((self.horizon, 37))
        if n in self.nan_actions:
            U[3] = np.nan
        if n in self.nan_states:
            X[7, 2] = np.inf
        return X, U


def _scenario(text: str) -> sc.Scenario:
    return sc.load_scenario(scenario_text="{visualization: {replay_html: false}, plots: false, " + text + "}")


def _run(scenario, planner=None):
    built = build_diagram(scenario, planner=planner, progress=False)
    result = runner.simulate(built, progress=False)
    return built, result


def _expected_actions(n_ticks, per_plan, latency, horizon, plan_ok, step):
    """Tick k's action under the documented timing: plan j (call j+1, after the warm-up call) is computed at
    tick per_plan*j, active from tick per_plan*j + latency; rejected plans leave the last good plan running."""
    out = np.zeros(n_ticks)
    active = None
    for k in range(n_ticks):
        if k >= latency and (k - latency) % per_plan == 0 and plan_ok((k - latency) // per_plan):
            active = (k - latency) // per_plan
        if active is not None and 0 <= k - per_plan * active < horizon:
            out[k] = ((active + 1) * horizon + k - per_plan * active) * step
    return out


def test_sim_station_exports_the_contract_ports():
    station = make_station(sc.MujocoGo1(), GO1)
    inputs = {station.get_input_port(i).get_name() for i in range(station.num_input_ports())}
    outputs = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    assert inputs == {"action", "applied_wrench"} and outputs == {"state_estimated", "low_state", "true_state"}
    assert station.GetOutputPort("low_state").size() == 50 and station.GetOutputPort("state_estimated").size() == 37


@pytest.mark.parametrize("path", SIM_SCENARIOS, ids=lambda p: p.stem)
def test_each_shipped_scenario_builds(path):
    scenario = sc.load_scenario(path)
    structure = build_diagram(scenario, structure_only=True)
    assert structure.diagram.GetSystems()
    if scenario.controller.__class__ is sc.OpenLoopChain:
        scenario = sc.load_scenario(path, overrides=["controller.num_actions=40", "duration=0.8"])
    init = scenario.robot.initial_state
    if init is not None and not (Path(init.dataset).exists() or (REPO_ROOT / init.dataset).exists()):
        pytest.skip(f"{init.dataset} is made by the user (docs/mocap.md); tests/test_gallop_scenario.py covers it")
    built = build_diagram(scenario, planner=RolloutPlanner(), progress=False)
    names = {s.get_name() for s in built.diagram.GetSystems()}
    assert {"station", "commands", "logger"} <= names
    expected = {sc.DynaFlow: "dynaflow_planner", sc.OpenLoopChain: "open_loop_actions", sc.HoldPose: "hold_pose"}
    assert expected[type(scenario.controller)] in names
    assert ("disturbance_wrench" in names) == bool(scenario.disturbances)


@pytest.mark.parametrize("latency", [0, 2])
def test_planner_timing_latency_and_inputs(latency):
    scenario = _scenario(f"duration: 0.6, controller: !DynaFlow {{actions_per_plan: 5, latency_ticks: {latency}}},"
                         " commands: [{gait: bound, velocity: [0.7, 0.1, 0.2]}]")
    planner = CodedPlanner()
    built, result = _run(scenario, planner)
    n = len(result.logs["time"])
    assert n == 30 and len(planner.calls) == 1 + 6  # the warm-up call at construction, then one plan per 5 ticks
    expected = _expected_actions(n, 5, latency, 16, lambda j: True, CodedPlanner.STEP)
    np.testing.assert_allclose(result.logs["action"][:, 0], expected, atol=1e-12)
    for j, (x0, c, key) in enumerate(planner.calls[1:]):
        np.testing.assert_array_equal(x0, result.logs["state_estimated"][5 * j])
        np.testing.assert_allclose(c[-3:], [0.7, 0.1, 0.2])
        assert c[33 + 1] == 1.0  # gait one-hot: bound
    assert result.planner_status == {"plans": 6, "rejected_nonfinite": 0, "rejected_late": 0, "hold_ticks": latency}


def test_nan_plans_never_reach_the_plant():
    # Calls 2-4 (plans 1-3) are bad: plan 0 keeps running to its horizon (ticks 0-15), then 4 hold ticks.
    scenario = _scenario("duration: 0.6, controller: !DynaFlow {actions_per_plan: 5}")
    planner = CodedPlanner(nan_actions={2, 4}, nan_states={3})
    built, result = _run(scenario, planner)
    actions = result.logs["action"]
    assert np.isfinite(actions).all() and np.isfinite(result.logs["true_state"]).all()
    ok = lambda j: j not in (1, 2, 3)  # noqa: E731
    np.testing.assert_allclose(actions[:, 0], _expected_actions(30, 5, 0, 16, ok, CodedPlanner.STEP), atol=1e-12)
    assert (actions[16:20] == 0).all() and actions[20, 0] > 0
    assert result.planner_status == {"plans": 6, "rejected_nonfinite": 3, "rejected_late": 0, "hold_ticks": 4}
    assert [kind for _, kind, _ in built.planner_system.events] == ["rejected_nonfinite"] * 3


def test_late_plans_are_discarded():
    scenario = _scenario("duration: 0.4, controller: !DynaFlow {actions_per_plan: 5, max_latency_ms: 10}")
    planner = CodedPlanner(slow={2, 3, 4}, sleep_s=0.03)
    built, result = _run(scenario, planner)
    assert result.planner_status == {"plans": 4, "rejected_nonfinite": 0, "rejected_late": 3, "hold_ticks": 4}
    assert (result.logs["action"][16:] == 0).all()
    assert sorted(built.planner_system.latencies_ms)[-3] >= 30


def test_open_loop_chain_replay_equals_the_chained_plans():
    scenario = sc.load_scenario(REPO_ROOT / "scenarios" / "open_loop_chain.yaml",
                                overrides=["visualization.replay_html=false", "plots=false"])
    built, result = _run(scenario, RolloutPlanner(amplitude=0.3))
    chain = built.chain
    assert chain.actions.shape == (450, 12) and chain.states.shape == (450, 37) and len(chain.segment_starts) == 38
    # each segment starts from the previous segment's last planned state
    rollout = MujocoRollout(GO1)
    for s in chain.segment_starts[1:]:
        np.testing.assert_allclose(rollout.rollout(chain.states[s - 1], chain.actions[s:s + 1])[0], chain.states[s], atol=1e-12)
    np.testing.assert_array_equal(result.logs["action"], chain.actions)
    _, X = result.states()
    assert X.shape == (451, 37)
    np.testing.assert_allclose(X[1:], chain.states, atol=1e-9)
    summary = runner.summarize(built, result)
    assert summary["chain"]["max_state_deviation"] < 1e-9 and summary["chain"]["compared_ticks"] == 450
    assert summary["chain"]["max_xy_divergence"] < 1e-9 and summary["chain"]["final_xy_divergence"] < 1e-9
    assert set(summary["corridor"]) >= {"reached_end", "stayed_inside", "passed", "max_lateral"}
    assert summary["corridor_planned"]["max_lateral"] == pytest.approx(summary["corridor"]["max_lateral"], abs=1e-9)


class SteeredPlanner(RolloutPlanner):
    """RolloutPlanner that records the command part of each conditioning vector it is given."""

    def __init__(self):
        super().__init__()
        self.commands = []

    def plan(self, x0, c, key=None):
        self.commands.append(np.array(c[-3:]))
        return super().plan(x0, c, key)


def test_a_steered_chain_plans_each_segment_with_the_command_from_its_start_state():
    planner, seen = SteeredPlanner(), []

    def steer(t, command, x):
        seen.append((t, np.array(command), np.array(x)))
        return command + [0.0, 0.1 * len(seen), 0.0, -0.01 * len(seen)]

    segments = [Segment(0.0, 1, (0.5, 0.0, 0.0), 1.0)]
    x0 = keyframe_state(GO1)
    chain = chain_plans(planner, x0, lambda t: command_at(segments, t), 40, GO1, 12, seed=0, progress=False, steer=steer)
    assert chain.segment_starts == [0, 12, 24, 36] and [t for t, _, _ in seen] == pytest.approx([0.0, 0.24, 0.48, 0.72])
    np.testing.assert_array_equal(seen[0][2], x0)
    for j, s in enumerate(chain.segment_starts[1:], start=1):  # steered from the previous segment's last planned state
        np.testing.assert_array_equal(seen[j][2], chain.states[s - 1])
        np.testing.assert_allclose(seen[j][1], command_at(segments, s * GO1.control_dt))
    expected = np.array([command_at(segments, s * GO1.control_dt) + [0.0, 0.1 * (j + 1), 0.0, -0.01 * (j + 1)]
                         for j, s in enumerate(chain.segment_starts)])
    np.testing.assert_allclose(chain.commands, expected)
    np.testing.assert_allclose(np.array(planner.commands), expected[:, 1:])  # what the planner was conditioned on


def test_observation_latency_and_noise():
    scenario = _scenario("duration: 0.3, controller: !HoldPose {}, "
                         "robot: !MujocoGo1 {observation: {latency_ticks: 2, noise_std: {joint_velocity: 0.05}}}")
    _, result = _run(scenario)
    est, true = result.logs["state_estimated"], result.logs["true_state"]
    np.testing.assert_array_equal(est[2:, :25], true[:-2, :25])
    np.testing.assert_array_equal(est[:2, :25], np.tile(true[0, :25], (2, 1)))
    noise = est[2:, 25:] - true[:-2, 25:]
    assert 0.03 < noise.std() < 0.07
    _, again = _run(scenario)
    np.testing.assert_array_equal(again.logs["state_estimated"], est)


def test_pushes_are_seeded_and_act_on_their_ticks():
    text = ("random_seed: {seed}, disturbances: [!Push {{magnitude: !Uniform {{min: 10, max: 50}}, "
            "start_time: !Uniform {{min: 0.1, max: 0.3}}}}]")
    a, b, c = (realize_disturbances(_scenario(text.format(seed=s)), GO1).pushes() for s in (1, 1, 2))
    assert a == b and a != c
    scenario = _scenario("duration: 0.5, controller: !HoldPose {}, "
                         "disturbances: [!Push {start_time: 0.1, duration: 0.1, magnitude: 30, direction_deg: 90}]")
    _, result = _run(scenario)
    force = result.logs["wrench"][:, 3:]
    on = np.flatnonzero(np.linalg.norm(force, axis=1))
    np.testing.assert_array_equal(on, np.arange(5, 10))
    np.testing.assert_allclose(force[5], [0.0, 30.0, 0.0], atol=1e-12)
    assert result.final["true_state"][1] > result.logs["true_state"][5, 1] + 1e-3  # pushed towards +y


def test_command_schedule_ramps_and_switches():
    segs = [Segment(0.0, 0, (1.5, 0.0, 0.0), 1.0), Segment(4.0, 1, (1.5, 0.0, 0.0))]
    np.testing.assert_allclose(command_at(segs, 0.5), [0, 0.75, 0, 0])
    np.testing.assert_allclose(command_at(segs, 3.99), [0, 1.5, 0, 0])
    np.testing.assert_allclose(command_at(segs, 4.0), [1, 1.5, 0, 0])


def test_planner_for_another_robot_is_refused():
    import dataclasses

    scenario = _scenario("duration: 0.1, controller: !DynaFlow {}")
    with pytest.raises(UserInputError, match=r"controller.planner.checkpoint: .*fields: \['kp'\]"):
        build_diagram(scenario, planner=RolloutPlanner(cfg=dataclasses.replace(GO1, kp=30.0)), progress=False)


def test_chain_summary_measures_the_executed_base_against_the_plan():
    planned = np.zeros((10, 37))
    planned[:, 0] = np.arange(1, 11) * 0.1
    X = np.vstack([np.zeros(37), planned])  # X[k + 1] is the state after action k
    X[6:, 0] += 0.3
    X[9:, 1] += 0.4  # off by (0.3, 0.4) from tick 8 on
    chain = Chain(np.zeros((10, 12)), planned, [0, 5], [1.0, 1.0], np.array([[0, 0.5, 0, 0.1], [0, 0.6, 0, -0.2]]))
    s = chain_summary(chain, X)
    assert (s["compared_ticks"], s["max_xy_divergence"], s["final_xy_divergence"]) == (10, pytest.approx(0.5), pytest.approx(0.5))
    assert s["max_base_position_deviation"] == pytest.approx(0.5)
    assert s["commanded"] == {"vx_min": 0.5, "vx_max": 0.6, "wz_max_abs": 0.2}
    short = chain_summary(chain, X[:7])  # a run stopped after 6 ticks
    assert (short["compared_ticks"], short["final_xy_divergence"]) == (6, pytest.approx(0.3))
