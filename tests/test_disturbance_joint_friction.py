"""!JointFriction: its YAML entry, draw and model edit, the MuJoCo plant stepping the edited model, and (slow) the
batched executor against the Drake diagram on shared seeds, friction-loss trials run as their own MJX structure."""

import dataclasses
import re

import numpy as np
import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.disturbances import joint_friction as jf
from dynaflow_drake.disturbances import registry
from dynaflow_drake.disturbances.base import Uniform
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.model import load_model
from dynaflow_drake.robot import state as S

PLAYGROUND = "!JointFriction {frictionloss: [0.3, 0.3, 1.0], armature: [0.005]}"  # MuJoCo Playground's feet-only Go1


def _entry(text: str):
    return sc.load_scenario(scenario_text=f"disturbances: [{text}]").disturbances[0]


def test_entry_loads_draws_and_checks():
    d = _entry("!JointFriction {damping: [1.0, 2.0, 2.0], frictionloss: [!Uniform {min: 0.1, max: 0.3}], scale: 2}")
    assert d.damping == [1.0, 2.0, 2.0] and d.frictionloss == [Uniform(0.1, 0.3)] and d.armature == []
    drawn = jf.draw(d, registry.entry_rng(d, 7, 0))
    assert 0.1 <= drawn.frictionloss[0] <= 0.3 and drawn.damping == [1.0, 2.0, 2.0]
    assert jf.draw(d, registry.entry_rng(d, 7, 0)) == drawn and jf.draw(d, registry.entry_rng(d, 8, 0)) != drawn
    for bad, key in (("{frictionloss: [0.3, 0.3]}", "frictionloss"), ("{damping: [-1.0]}", "damping[0]"), ("{scale: -1}", "scale")):
        with pytest.raises(UserInputError, match=re.escape(f"disturbances[0].{key}: expected")):
            _entry("!JointFriction " + bad)


def test_edit_sets_each_joint_type_and_an_empty_entry_is_exact(cfg):
    m0 = load_model(cfg)
    assert not jf.edit_model(m0, jf.JointFriction()) and jf.structure(jf.JointFriction()) is None
    for field in ("dof_damping", "dof_frictionloss", "dof_armature"):
        assert np.array_equal(getattr(m0, field), getattr(load_model(cfg), field))
    m = registry.edit_model(load_model(cfg), ((jf, jf.draw(_entry(PLAYGROUND), np.random.default_rng(0))),))
    legs = m.dof_frictionloss[6:].reshape(4, 3)
    assert np.array_equal(legs, np.tile([0.3, 0.3, 1.0], (4, 1))) and np.all(m.dof_armature[6:] == 0.005)
    assert not m.dof_frictionloss[:6].any() and np.array_equal(m.dof_damping, load_model(cfg).dof_damping)
    assert jf.structure(_entry(PLAYGROUND)) == (True, True, True)
    assert jf.structure(dataclasses.replace(_entry(PLAYGROUND), scale=0.0)) is None  # no friction rows


def test_the_plant_steps_the_edited_model_and_friction_slows_the_joints(mid_stride, step_edited):
    u = np.random.default_rng(3).uniform(-1, 1, 12)
    states = []
    for text in (PLAYGROUND, "!JointFriction {}"):
        x, x_mujoco = step_edited(((jf, jf.draw(_entry(text), np.random.default_rng(0))),), mid_stride, u)
        assert np.abs(x - x_mujoco).max() < 1e-9
        states.append(x)
    assert np.abs(states[0][S.JOINT_VEL]).sum() < np.abs(states[1][S.JOINT_VEL]).sum()  # dry friction brakes the joints


@pytest.mark.slow
def test_batched_structures_and_drake_agree_on_shared_seeds():
    """Four trials with Playground friction and four without, in one batch: the executor runs the friction-loss
    structure apart (its trials agree with their Drake runs) and the others bit for bit as a batch of their own."""
    from dynaflow_drake.composition import batched
    from dynaflow_drake.composition.runner import simulate, summarize
    from dynaflow_drake.composition.station import build_diagram

    base = sc.load_scenario(scenario_text="""duration: 1.0
failure: push
controller: !DynaFlow {planner: {checkpoint: models/checkpoints/dynaflow_go1}, actions_per_plan: 3}
commands: [{start_time: 0.0, gait: trot, velocity: [1.0, 0.0, 0.0], ramp_time: 0.5}]
plots: false
visualization: {replay_html: false}
""")
    friction = [dataclasses.replace(base, random_seed=10 + b, disturbances=[_entry(PLAYGROUND)]) for b in range(4)]
    plain = [dataclasses.replace(base, random_seed=20 + b) for b in range(4)]
    mixed = batched.rollout_trials([t for pair in zip(friction, plain) for t in pair])
    alone = batched.rollout_trials(plain)
    n = alone.states.shape[1]
    assert np.array_equal(mixed.states[1::2, :n], alone.states) and np.array_equal(mixed.survived[1::2], alone.survived)
    assert np.abs(mixed.states[0::2, :n, :3] - alone.states[:, :, :3]).max() > 1e-3, "friction should change the trace"
    for b in (0, 2):
        built = build_diagram(friction[b // 2], progress=False)
        result = simulate(built, progress=False)
        X, U, s = result.states()[1], result.logs["action"], summarize(built, result)
        # as for the other kinds (test_montecarlo_disturbances): the first plan to rounding, the trace within a trot's swing
        assert np.abs(U[:3] - mixed.actions[b, :3]).max() < 2e-3
        assert np.abs(X[:, 2] - mixed.states[b, : len(X), 2]).max() < 0.05 and bool(mixed.survived[b]) == s["survived"]
