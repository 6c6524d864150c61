"""Command feedback (control.command_feedback): the integral rule, the scenario keys, the Drake planner system's
conditioning, and the batched executor against the Drake diagram."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

from dynaflow_drake.cli import main
from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.control import command_feedback as cf
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.robot.config import GO1, REPO_ROOT

FEEDBACK = sc.CommandFeedback(gain=[2.0, 1.0, 0.5], band=[0.3, 0.2, 0.1], limit=[0.05, 0.3, 0.3])


def _moving(vx: float, wz: float = 0.0) -> np.ndarray:
    x = keyframe_state(GO1).copy()
    x[3:7] = [1.0, 0.0, 0.0, 0.0]  # level, heading along x: world v_x is the body's
    x[19], x[24] = vx, wz
    return x


def test_update_integrates_within_the_band_and_clamps_to_the_limit():
    g, dt = FEEDBACK.gains(), 0.02
    x = np.stack([_moving(0.8, 0.05), _moving(0.3)])
    command = np.array([[1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    trot, bound = 0, 1
    i1 = cf.update(cf.initial(2), [trot, trot], command, x, g, dt)
    # trial 0: v_x error 0.2 in the band -> 2 * 0.2 * 0.02; omega_z error -0.05 in its band -> 0.5 * -0.05 * 0.02
    # trial 1: v_x error 0.7 outside the band -> nothing
    np.testing.assert_allclose(i1, [[0.008, 0.0, -0.0005], [0.0, 0.0, 0.0]], atol=1e-12)
    i = i1
    for _ in range(100):
        i = cf.update(i, [trot, trot], command, x, g, dt)
    np.testing.assert_allclose(i[0], [0.05, 0.0, -0.0505], atol=1e-12)  # v_x held at its limit 0.05
    np.testing.assert_array_equal(cf.update(i, [bound, trot], command, x, g, dt)[0], 0.0)  # not a feedback gait
    assert cf.update(i, [trot, trot], command, x, None, dt) is i
    jax_i = cf.update(jnp.asarray(i1), jnp.array([trot, trot]), jnp.asarray(command), jnp.asarray(x), g, dt, jnp)
    np.testing.assert_allclose(np.asarray(jax_i), cf.update(i1, [trot, trot], command, x, g, dt), atol=1e-12)


@pytest.mark.parametrize("value, expected", [
    ("{gaits: [walk]}", "controller.command_feedback.gaits: expected a non-empty list of ['trot', 'bound', 'gallop']"),
    ("{gain: [1, 2]}", "controller.command_feedback.gain: expected 3 values [v_x, v_y, omega_z], got [1, 2]"),
    ("{limit: [0.3, 0.3, -1]}", "controller.command_feedback.limit[2]: expected omega_z in [0, 2], got -1"),
    ("{gian: [1, 1, 1]}", "controller.command_feedback.gian: unknown key"),
])
def test_bad_feedback_is_one_line_and_exit_2(value, expected, tmp_path, capsys):
    rc = main(["run", str(REPO_ROOT / "scenarios" / "trot_closed_loop.yaml"), "--set",
               f"controller.command_feedback={value}", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and expected in err
    assert not (tmp_path / "out").exists()


def test_drake_planner_conditions_each_plan_on_the_corrected_command():
    from tests.test_station import CodedPlanner, _run, _scenario

    feedback = "{gain: [3, 3, 3], band: [5, 5, 5], limit: [2, 2, 2]}"
    scenario = _scenario("duration: 0.4, controller: !DynaFlow {actions_per_plan: 2, command_feedback: " + feedback + "},"
                         " commands: [{gait: trot, velocity: [0.7, 0.1, 0.2]}]")
    planner = CodedPlanner()
    _, result = _run(scenario, planner)
    g, seen = scenario.controller.command_feedback.gains(), result.logs["state_estimated"]
    integral, command = cf.initial(1), np.array([[0.7, 0.1, 0.2]])
    for k in range(len(seen)):
        integral = cf.update(integral, [0], command, seen[k][None], g, GO1.control_dt)
        if k % 2 == 0:
            np.testing.assert_allclose(planner.calls[1 + k // 2][1][-3:], command[0] + integral[0], atol=1e-12)
    assert np.abs(integral).min() > 0.01  # the correction is there to see (standing: the whole command is the error)


def test_batched_executor_agrees_with_the_drake_diagram():
    """The shipped planner under feedback strong enough to change its first plans: the batched executor's actions
    equal the Drake diagram's to MJX float32 rounding (test_montecarlo_disturbances' tolerance), and differ from the
    plain controller's."""
    from dynaflow_drake.composition import batched
    from tests.test_montecarlo_disturbances import N, TROT, _drake

    plain = sc.load_scenario(scenario_text=TROT)
    strong = sc.CommandFeedback(gain=[10.0, 10.0, 10.0], band=[5.0, 5.0, 5.0], limit=[0.5, 0.5, 0.5])
    trials = [dataclasses.replace(plain, random_seed=100 + 7 * b,
                                  controller=dataclasses.replace(plain.controller, command_feedback=strong))
              for b in range(N)]
    r = batched.rollout_trials(trials)
    X, U, s = _drake(trials[0])
    _, U_plain, _ = _drake(dataclasses.replace(plain, random_seed=100))
    first = 2 * trials[0].controller.actions_per_plan  # two plans: the second already sees a grown correction
    assert np.abs(U[:first] - r.actions[0, :first]).max() < 2e-3
    assert np.abs(U[:first] - U_plain[:first]).max() > 2e-2
    assert bool(r.survived[0]) == s["survived"]
