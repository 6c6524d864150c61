"""!TrunkTorque: its wrench per tick, and a held robot yawed by it on the Drake path and (slow) on the batched one."""

import numpy as np
import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.disturbances import trunk_torque as tt
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S

HOLD = """duration: 0.6
controller: !HoldPose {}
disturbances: [!TrunkTorque {torque: [0.0, 0.0, !Uniform {min: 8.0, max: 12.0}], start_time: 0.1, duration: 0.3}]
plots: false
visualization: {replay_html: false}
"""


def test_wrench_holds_the_torque_on_its_ticks():
    w = tt.wrench(tt.TrunkTorque([1.0, -2.0, 3.0], 0.1, 0.3), 0.02, 30)
    on = np.flatnonzero(np.abs(w).sum(axis=1))
    np.testing.assert_array_equal(on, np.arange(5, 20))
    assert np.array_equal(w[5], [1.0, -2.0, 3.0, 0.0, 0.0, 0.0])
    with pytest.raises(UserInputError, match=r"disturbances\[0\]\.torque: expected 3 values"):
        sc.load_scenario(scenario_text="disturbances: [!TrunkTorque {torque: [1.0]}]")


def _drake(trial):
    from dynaflow_drake.composition.runner import simulate
    from dynaflow_drake.composition.station import build_diagram

    result = simulate(build_diagram(trial, progress=False), progress=False)
    return result.states()[1], result.logs["wrench"]


def test_the_torque_yaws_the_held_robot_on_the_drake_path():
    X, wrench = _drake(sc.load_scenario(scenario_text=HOLD))
    assert 8.0 <= wrench[10, 2] <= 12.0 and not wrench[:5].any() and not wrench[10, 3:].any()
    yaw = S.yaw(X)
    assert abs(yaw[5]) < 1e-3 and yaw.max() > 0.05 and 5 <= np.argmax(yaw) <= 21  # turned left while the torque acts


@pytest.mark.slow
def test_the_batched_executor_agrees_on_shared_seeds():
    import dataclasses

    from dynaflow_drake.composition import batched

    trials = [dataclasses.replace(sc.load_scenario(scenario_text=HOLD), random_seed=s) for s in range(16)]
    r = batched.rollout_trials(trials)
    for b in (0, 9):
        X, _ = _drake(trials[b])
        assert np.abs(X[:, :7] - r.states[b, : len(X), :7]).max() < 1e-4  # MJX float32 vs MuJoCo C float64
