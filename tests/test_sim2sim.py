"""Sim2sim pieces: the expert as a Drake system, the one-step gap, and the command's input checks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from dynaflow_drake import cli
from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.expert.policy import load_expert
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot import state as S
from dynaflow_drake.sim2sim import gap as G
from dynaflow_drake.commands.sim2sim import DEFAULT_EXPERT, DEFAULT_SCENARIO
from dynaflow_drake.composition.station import build_diagram
from dynaflow_drake.systems.drake_go1 import DrakeGo1Plant
from dynaflow_drake.composition import runner


@pytest.fixture(scope="module")
def expert(cfg):
    return load_expert(DEFAULT_EXPERT, cfg)


def test_expert_system_drives_the_station_like_a_manual_rollout(cfg, home, expert):
    """Tick k's action is act(x_k) and the plant applies it over tick k (no extra delay), on the MuJoCo station."""
    scenario = sc.load_scenario(scenario_text="{duration: 0.2, random_seed: 3, plots: false, visualization: {replay_html: false}, "
                                              f"controller: !Expert {{policy: {DEFAULT_EXPERT}}}, "
                                              "commands: [{gait: trot, velocity: [0.8, 0.0, 0.0]}]}")
    built = build_diagram(scenario, progress=False, expert=expert)
    logs = runner.simulate(built, progress=False).logs
    carry = expert.init_carry(jax.random.PRNGKey(3), 1)
    x, rollout = home, MujocoRollout(cfg)
    for k in range(len(logs["time"])):
        np.testing.assert_allclose(logs["true_state"][k], x, atol=1e-4)
        carry, u = expert.act(carry, jnp.asarray(x[None], jnp.float32), jnp.asarray([[0.8, 0.0, 0.0]], jnp.float32),
                              jnp.asarray([0], jnp.int32))
        u = np.asarray(u[0], dtype=float)
        np.testing.assert_allclose(logs["action"][k], u, atol=1e-4)
        x = rollout.step(x, u)


def test_group_gap_is_zero_for_equal_states_and_relative_to_the_step():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(20, S.STATE_DIM))
    nxt = X + 0.1 * rng.normal(size=X.shape)
    same = G.group_gap(X, nxt, nxt)
    assert all(g["rms_gap"] == 0.0 for g in same.values()) and same["orientation"]["angle_deg_mean"] < 1e-4
    off = G.group_gap(X, nxt, nxt + 0.05)
    assert off["joint_velocity"]["rms_gap"] == pytest.approx(0.05)
    assert off["joint_velocity"]["relative"] == pytest.approx(0.05 / off["joint_velocity"]["rms_step_change"])


def test_drake_next_reproduces_a_drake_run(cfg, home):
    """From a state of a running Drake simulation (moving joints, base in flight or contact), drake_next gives that
    simulation's next tick: the state goes in and out in the MuJoCo convention and the action acts from t = 0."""
    robot = sc.DrakeGo1()
    plant = DrakeGo1Plant(robot, cfg, home)
    sim = Simulator(plant)
    u = np.random.default_rng(4).uniform(-1, 1, 12)
    plant.GetInputPort("action").FixValue(sim.get_context(), u)
    states = []
    for k in range(1, 6):
        sim.AdvanceTo(k * cfg.control_dt)
        states.append(np.array(plant.GetOutputPort("state").Eval(sim.get_context())))
    X = np.array(states[2:4])
    nxt, _ = G.drake_next(X, np.array([u, u]), robot, cfg)
    assert np.abs(X[:, S.NQ:]).max() > 0.5  # it moves
    np.testing.assert_allclose(nxt, np.array(states[3:5]), atol=1e-6)


def test_expert_transitions_are_alive_states_with_their_actions(cfg, expert):
    X, U = G.expert_transitions(expert, cfg, episodes=2, steps=5)
    assert X.shape == (10, S.STATE_DIM) and U.shape == (10, S.ACTION_DIM)
    assert not S.failed(X, cfg.fail_height_tracking, cfg.fail_min_up_z).any() and np.abs(U).max() <= 1.0


@pytest.mark.parametrize("args, message", [
    (["--drake", "{time_step: 0.003}"], "--drake.time_step"),
    (["--seeds", "0"], "--seeds"),
    (["--scenario", "scenarios/hardware_trot.yaml"], "expected !MujocoGo1"),
])
def test_bad_input_is_a_one_line_error(tmp_path, capsys, args, message):
    code = cli.main(["sim2sim", "--checkpoint", "models/checkpoints/dynaflow_go1", "--out", str(tmp_path), *args])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_a_compensated_base_robot_is_refused():
    from dynaflow_drake.errors import UserInputError
    from dynaflow_drake.sim2sim.run import plant_scenarios

    base = sc.load_scenario(scenario_text="robot: !MujocoGo1 {friction_compensation: {torque: [0.3]}}")
    with pytest.raises(UserInputError, match="robot.friction_compensation: expected none"):
        plant_scenarios(base, sc.DrakeGo1())
    assert plant_scenarios(sc.Scenario(), sc.DrakeGo1())["drake"].robot.keyframe == "home"


class _RolloutPlanner:
    """The planner contract with small random actions (no checkpoint needed)."""

    def __init__(self, cfg):
        self.cfg, self.horizon, self.flow_steps = cfg, cfg.horizon, 1
        self._rollout = MujocoRollout(cfg)

    def plan(self, x0, c, key=None):
        U = 0.1 * np.random.default_rng(key).uniform(-1, 1, (self.horizon, 12))
        return self._rollout.rollout(x0, U), U


def test_bench_rows_and_the_reference_gap(cfg, expert):
    from dynaflow_drake.benchmark.sim2sim import bench, table

    rows = bench(DEFAULT_SCENARIO, ["{time_step: 0.002}", "{time_step: 0.001}"], 0.001, expert, _RolloutPlanner(cfg),
                 episodes=1, steps=3, overrides=["duration=0.2"], log=lambda *_: None)
    coarse, fine = rows
    assert all(g["rms_gap"] == 0.0 for g in fine["gap_to_reference"].values())  # the 1 ms setting is the reference
    assert coarse["gap_to_reference"]["joint_velocity"]["rms_gap"] > 0.0
    assert coarse["plant_realtime_factor"] > 0 and coarse["survived"] and fine["transitions"] == 3
    assert table(rows, 0.001).count("\n") == 3
