"""The motors' friction compensation: its law, the scenario key and its errors, the MuJoCo plant (the same torque as
a low command's tau_ff, giving back what a !JointFriction takes), the MJX step against it, and the benchmark flag."""

import re

import numpy as np
import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.disturbances import joint_friction as jf
from dynaflow_drake.disturbances import registry
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.model import load_model
from dynaflow_drake.robot import friction_compensation as fc
from dynaflow_drake.robot import state as S
from dynaflow_drake.systems.mujoco_plant import MujocoGo1Plant, action_to_low_cmd

DRY = jf.JointFriction(frictionloss=[0.3, 0.3, 1.0])  # MuJoCo Playground's feet-only Go1's friction loss
COMP = fc.make([0.3, 0.3, 1.0], 0.02)


def test_the_law_points_to_the_target_and_fades_inside_the_band():
    assert fc.make([0.0], 0.02) is None and fc.make([0.0, 0.0, 0.0], 0.02) is None
    assert COMP.torque == (0.3, 0.3, 1.0) * 4 and fc.make([0.5], 0.1) == fc.Compensation((0.5,) * 12, 0.1)
    q = np.zeros(12)
    assert np.array_equal(fc.torque(COMP, q, q), np.zeros(12))
    far = fc.torque(COMP, np.full(12, 0.5), q)
    np.testing.assert_allclose(far, COMP.torque, rtol=1e-9)  # saturated: the whole torque, towards the target
    np.testing.assert_allclose(fc.torque(COMP, -np.full(12, 0.5), q), -far)
    near = fc.torque(COMP, np.full(12, 0.005), q)  # a quarter of the band: about a quarter of the torque
    np.testing.assert_allclose(near / far, np.tanh(0.25))


def _robot(text: str):
    return sc.load_scenario(scenario_text=f"robot: !MujocoGo1 {{friction_compensation: {text}}}").robot


def test_scenario_key_loads_and_bad_values_are_one_line_errors():
    assert sc.friction_compensation(_robot("{torque: [0.3, 0.3, 1.0]}")) == COMP
    assert sc.friction_compensation(_robot("{torque: [0.4], band: 0.05}")) == fc.make([0.4], 0.05)
    assert sc.friction_compensation(_robot("{torque: [0.0]}")) is None
    assert sc.friction_compensation(sc.MujocoGo1()) is None  # the default: none
    for text, key in (("{torque: [0.3, 0.3]}", "torque"), ("{torque: [-0.1]}", "torque[0]"),
                      ("{torque: [.nan]}", "torque[0]"), ("{torque: []}", "torque"), ("{torque: 0.3}", "torque"),
                      ("{torque: [0.3], band: 0}", "band"), ("{torq: [0.3]}", "torq")):
        with pytest.raises(UserInputError, match=re.escape(f"robot.friction_compensation.{key}: ")):
            _robot(text)
    with pytest.raises(UserInputError, match="friction_compensation: unknown key"):  # the Drake plant has no friction loss
        sc.load_scenario(scenario_text="robot: !DrakeGo1 {friction_compensation: {torque: [0.3]}}")


def _plant_step(cfg, x0, u=None, low_cmd=None, friction=None, compensation=None):
    model = registry.edit_model(load_model(cfg), ((jf, friction),)) if friction else None
    plant = MujocoGo1Plant(cfg, x0, model=model, compensation=compensation)
    context = plant.CreateDefaultContext()
    plant.GetInputPort("action" if low_cmd is None else "low_cmd").FixValue(context, u if low_cmd is None else low_cmd)
    return plant.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).get_value()[: S.STATE_DIM]


def test_the_plant_adds_it_to_an_action_and_it_gives_back_what_friction_takes(cfg, mid_stride):
    u = np.random.default_rng(3).uniform(-1, 1, 12)
    cmd = action_to_low_cmd(cfg, u)
    cmd[48:] = fc.torque(COMP, cmd[:12], mid_stride[S.JOINT_POS])
    compensated = _plant_step(cfg, mid_stride, u, compensation=COMP)
    np.testing.assert_allclose(compensated, _plant_step(cfg, mid_stride, low_cmd=cmd), atol=1e-12)
    # a low command carries its own feed-forward torque: the plant's compensation does not add to it
    np.testing.assert_allclose(_plant_step(cfg, mid_stride, low_cmd=cmd, compensation=COMP), compensated, atol=1e-12)
    free = _plant_step(cfg, mid_stride, u)
    braked = _plant_step(cfg, mid_stride, u, friction=DRY)
    restored = _plant_step(cfg, mid_stride, u, friction=DRY, compensation=COMP)
    gap = lambda x: np.abs(x[S.JOINT_VEL] - free[S.JOINT_VEL]).sum()  # noqa: E731
    assert gap(restored) < 0.5 * gap(braked)


def test_the_mjx_step_carries_the_same_torque(cfg, mid_stride):
    import jax

    from dynaflow_drake.physics.mjx_rollout import get_physics

    phys = get_physics(cfg)
    u = np.random.default_rng(5).uniform(-1, 1, 12).astype(np.float32)
    step = jax.jit(lambda x, u: phys.step(x, u, np.zeros(6, np.float32), compensation=COMP))
    x_mjx = np.asarray(step(mid_stride.astype(np.float32), u))
    x_plant = _plant_step(cfg, mid_stride, u.astype(float), compensation=COMP)
    x_plain = _plant_step(cfg, mid_stride, u.astype(float))
    assert np.abs(x_plant[S.JOINT_VEL] - x_plain[S.JOINT_VEL]).max() > 0.05  # the compensation shows
    np.testing.assert_allclose(x_mjx, x_plant, atol=2e-3)


def test_the_benchmark_flag_sets_every_trial_robot():
    from dynaflow_drake.benchmark import grid as G
    from dynaflow_drake.commands.benchmark import parse_compensation

    assert parse_compensation(None) is None and parse_compensation("0.3,0.3,1.0") == [0.3, 0.3, 1.0]
    for bad in ("0.3,0.3", "-1", "x", "nan", "11"):
        with pytest.raises(UserInputError, match=re.escape(f"--friction-compensation: expected one or three torques")):
            parse_compensation(bad)
    grid = G.with_seeds(G.GRIDS["quick"], 2, None)
    for cell in G.cells(grid):
        trials = G.trial_scenarios(cell, grid, "models/checkpoints/dynaflow_go1", "dynaflow", compensation=[0.5])
        assert trials and all(sc.friction_compensation(t.robot) == fc.make([0.5], 0.02) for t in trials), cell.name
        assert all(sc.friction_compensation(t.robot) is None
                   for t in G.trial_scenarios(cell, grid, "models/checkpoints/dynaflow_go1", "dynaflow"))


def test_the_hardware_safety_layer_sends_it_within_the_torque_limit(cfg):
    import dataclasses

    from dynaflow_drake.hardware.config import GainPhase, Go1Hardware, WalkPhase
    from dynaflow_drake.hardware.safety import Desired, Measured, Phase, SafetyLayer

    hw = Go1Hardware(stand_up=GainPhase(0.0), hold=GainPhase(0.0), walk=WalkPhase(0.0),
                     friction_compensation=fc.FrictionCompensation([0.3, 0.3, 1.0]))
    q = np.asarray(cfg.nominal_pose) + 0.01 * np.arange(12) / 12  # within a band of the targets: tanh's slope
    measured = Measured(0.0, q, np.zeros(12), np.zeros(12))

    def walk(hw, u):
        cmd, report = SafetyLayer(hw, cfg).step(0.0, measured, Desired(0.0, u), False)
        assert report.phase == Phase.WALK
        return cmd

    u = np.full(12, 0.02)
    cmd = walk(hw, u)
    np.testing.assert_allclose(cmd.tau, fc.torque(COMP, cfg.action_to_target(u), q), atol=1e-12)
    assert np.abs(cmd.tau).max() > 0.05 and np.all(walk(dataclasses.replace(hw, friction_compensation=None), u).tau == 0)
    far = walk(hw, np.ones(12))  # a target the PD torque limit cuts: the compensation is counted in that limit
    total = far.kp * (far.q - q) + far.tau
    assert np.all(np.abs(total) <= np.asarray(cfg.torque_limit) + 1e-9) and np.abs(total).max() > 20
    with pytest.raises(UserInputError, match=re.escape("robot.friction_compensation.torque: expected one value or three")):
        dataclasses.replace(hw, friction_compensation=fc.FrictionCompensation([0.3, 0.3])).validate()
    with pytest.raises(UserInputError, match=re.escape("robot.friction_compensation.band: expected")):
        dataclasses.replace(hw, friction_compensation=fc.FrictionCompensation([0.3], 0.0)).validate()
