"""The MuJoCo Go1 plant as a Drake LeafSystem."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot.low_level import LOW_STATE
from dynaflow_drake.systems.mujoco_plant import MujocoGo1Plant, action_to_low_cmd


def _simulate(cfg, seconds, action=None, low_cmd=None, wrench=None):
    b = DiagramBuilder()
    plant = b.AddSystem(MujocoGo1Plant(cfg))
    if action is not None:
        b.Connect(b.AddSystem(ConstantVectorSource(action)).get_output_port(), plant.GetInputPort("action"))
    if low_cmd is not None:
        b.Connect(b.AddSystem(ConstantVectorSource(low_cmd)).get_output_port(), plant.GetInputPort("low_cmd"))
    if wrench is not None:
        b.Connect(b.AddSystem(ConstantVectorSource(wrench)).get_output_port(), plant.GetInputPort("applied_wrench"))
    state_log = LogVectorOutput(plant.GetOutputPort("state"), b, cfg.control_dt)
    low_log = LogVectorOutput(plant.GetOutputPort("low_state"), b, cfg.control_dt)
    sim = Simulator(b.Build())
    sim.AdvanceTo(seconds)
    ctx = sim.get_context()
    return state_log.FindLog(ctx).data().T, low_log.FindLog(ctx).data().T


def test_holding_nominal_pose_for_2s_keeps_height(cfg, home):
    X, low = _simulate(cfg, 2.0, action=np.zeros(12))
    assert X.shape[0] == 101
    assert np.all(np.isfinite(X)) and np.all(np.isfinite(low))
    assert np.abs(X[:, 2] - home[2]).max() < 0.02
    # Measurements: the feet carry the weight, the accelerometer reads +g upright.
    assert np.isclose(low[-1, LOW_STATE["foot_force"]].sum(), 12.743 * 9.81, rtol=0.05)
    assert np.isclose(low[-1, LOW_STATE["accel"]][2], 9.81, rtol=0.05)


def test_plant_step_equals_phi(cfg, home):
    rng = np.random.default_rng(4)
    U = rng.uniform(-1, 1, (10, 12))
    plant = MujocoGo1Plant(cfg)
    sim = Simulator(plant)
    ctx = sim.get_mutable_context()
    X = []
    for i, u in enumerate(U):
        plant.GetInputPort("action").FixValue(ctx, u)
        sim.AdvanceTo((i + 1) * cfg.control_dt)
        X.append(plant.GetOutputPort("state").Eval(ctx).copy())
    np.testing.assert_allclose(np.array(X), MujocoRollout(cfg).rollout(home, U), atol=1e-9)


def test_low_cmd_equals_action_and_wrench_pushes(cfg):
    u = np.full(12, 0.2)
    X_action, _ = _simulate(cfg, 0.5, action=u)
    X_cmd, _ = _simulate(cfg, 0.5, low_cmd=action_to_low_cmd(cfg, u))
    np.testing.assert_allclose(X_action, X_cmd, atol=1e-9)
    X_push, _ = _simulate(cfg, 0.5, action=u, wrench=np.array([0, 0, 0, 0, 40.0, 0]))
    assert X_push[-1, 1] - X_action[-1, 1] > 0.01  # +y force moves the base in +y


class _HoldFromState(LeafSystem):
    """A controller with direct feedthrough from the plant state: closing the loop must not be an algebraic loop."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("state", 37)
        self.DeclareVectorOutputPort("action", 12, lambda ctx, out: out.SetFromVector(np.zeros(12) * self.get_input_port().Eval(ctx)[0]))


def test_closed_loop_has_no_algebraic_loop(cfg):
    b = DiagramBuilder()
    plant = b.AddSystem(MujocoGo1Plant(cfg))
    ctrl = b.AddSystem(_HoldFromState())
    b.Connect(plant.GetOutputPort("state"), ctrl.get_input_port())
    b.Connect(ctrl.get_output_port(), plant.GetInputPort("action"))
    sim = Simulator(b.Build())
    sim.AdvanceTo(0.1)
    assert np.isfinite(plant.GetOutputPort("state").Eval(plant.GetMyContextFromRoot(sim.get_context()))).all()


def test_non_finite_action_is_refused(cfg):
    with pytest.raises(ValueError, match="non-finite value on input port `action`"):
        _simulate(cfg, 0.05, action=np.full(12, np.nan))
