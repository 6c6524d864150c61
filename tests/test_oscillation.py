"""The oscillation gain (flow.oscillation): per gait and leg pair, a plan's actions scaled about their mean, in every
planner path, and the benchmark's option for it."""

import numpy as np
import pytest

from dynaflow_drake.benchmark import grid as G
from dynaflow_drake.commands.benchmark import parse_gain
from dynaflow_drake.data.conditioning import COND_DIM, COND_SLICES, GAITS
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow import oscillation
from dynaflow_drake.robot.config import GO1, REPO_ROOT

CKPT = REPO_ROOT / "models" / "checkpoints" / "dynaflow_go1"
BOUND_FRONT = {"bound": {"front": 1.5}}


def _cond(gaits):
    c = np.zeros((len(gaits), COND_DIM), np.float32)
    c[np.arange(len(gaits)), COND_SLICES["gait"].start + np.array([GAITS.index(g) for g in gaits])] = 1.0
    c[:, COND_SLICES["gravity"]] = [0.0, 0.0, -1.0]
    c[:, COND_SLICES["command"]] = [1.5, 0.0, 0.0]
    return c


def test_gain_table_rows_and_errors():
    table = oscillation.gain_table({"bound": {"front": 1.2, "rear": 0.9}})
    assert table.shape == (len(GAITS), 12)
    assert np.allclose(table[GAITS.index("bound")], [1.2] * 6 + [0.9] * 6) and np.all(table[GAITS.index("trot")] == 1.0)
    assert oscillation.gain_table({}) is None
    for spec, expected in [({"walk": {"front": 1.2}}, "x: unknown gait 'walk'"),
                           ({"bound": {"middle": 1.2}}, "x.bound: unknown leg pair 'middle'"),
                           ({"bound": {"front": 0.0}}, "x.bound.front: expected a gain in (0, 5], got 0.0"),
                           ({"bound": {"front": float("nan")}}, "x.bound.front: expected a gain in (0, 5], got nan")]:
        with pytest.raises(UserInputError) as e:
            oscillation.gain_table(spec, "x")
        assert str(e.value).startswith(expected) and "\n" not in str(e.value)


def test_scale_about_the_plan_mean_per_gait_and_leg_pair():
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.6, 0.6, (2, 16, 12)).astype(np.float32)
    out = np.asarray(oscillation.scale(actions, _cond(["trot", "bound"]), oscillation.gain_table(BOUND_FRONT)))
    assert np.array_equal(out[0], actions[0])  # trot: no gain, bit for bit
    assert np.array_equal(out[1, :, 6:], actions[1, :, 6:])  # the bound's rear legs: gain 1
    mean = actions[1, :, :6].mean(axis=0)
    assert np.allclose(out[1, :, :6], np.clip(mean + 1.5 * (actions[1, :, :6] - mean), -1, 1), atol=1e-6)
    assert np.allclose(out[1, :, :6].mean(axis=0), mean, atol=1e-6)  # the mean stays where no value clips
    wide = np.asarray(oscillation.scale(np.full((1, 16, 12), 0.9, np.float32) * np.sign(np.arange(16) - 7.5)[None, :, None],
                                        _cond(["bound"]), oscillation.gain_table(BOUND_FRONT)))
    assert wide.max() == 1.0 and wide.min() == -1.0  # clipped to the action box


def test_planner_executes_and_rolls_out_the_scaled_actions():
    from dynaflow_drake.flow.planner import load_planner
    from dynaflow_drake.physics.model import keyframe_state

    x0 = np.tile(keyframe_state(GO1), (2, 1))
    c = _cond(["trot", "bound"])
    keys = np.array([3, 3], np.uint32)  # the same noise for both rows and both planners
    plain = load_planner(CKPT, batch=2, warm_up=False)
    gained = load_planner(CKPT, batch=2, warm_up=False, oscillation_gain=BOUND_FRONT)
    (X0, U0), (X1, U1) = plain.plan_batch(x0, c, keys=keys), gained.plan_batch(x0, c, keys=keys)
    assert np.array_equal(U1[0], U0[0]) and np.array_equal(X1[0], X0[0])  # the trot plan is untouched
    assert np.array_equal(U1[1, :, 6:], U0[1, :, 6:])
    assert U1[1, :, :6].std(axis=0).mean() > 1.2 * U0[1, :, :6].std(axis=0).mean()
    assert np.allclose(X1[1], gained._c_rollout.rollout(x0[1:], U1[1:].astype(np.float64))[0])  # states: Φ(scaled)
    U_jax, finite = gained.sample_actions(gained.params, x0.astype(np.float32), c, keys)  # the batched executor's path
    assert bool(finite.all()) and np.allclose(np.asarray(U_jax), U1, atol=1e-6)


def test_sa_plans_scale_their_actions_and_keep_their_states():
    from dynaflow_drake.flow.planner import load_planner
    from dynaflow_drake.physics.model import keyframe_state

    x0, c, keys = np.tile(keyframe_state(GO1), (2, 1)), _cond(["trot", "bound"]), np.array([4, 4], np.uint32)
    sa = REPO_ROOT / "models" / "checkpoints" / "sa_go1"
    (X0, U0), (X1, U1) = (load_planner(sa, batch=2, warm_up=False, oscillation_gain=g).plan_batch(x0, c, keys=keys)
                          for g in (None, BOUND_FRONT))
    assert np.array_equal(X1, X0)  # SA-State: the flow's own states
    assert np.allclose(U1, oscillation.scale(U0, c, oscillation.gain_table(BOUND_FRONT)), atol=1e-6)
    assert not np.allclose(U1[1, :, :6], U0[1, :, :6])


def test_benchmark_default_and_option():
    assert G.controller()["oscillation_gain"] == {"bound": {"front": 1.2}}  # as the shipped bound scenarios
    assert G.controller(oscillation_gain={})["oscillation_gain"] == {}
    cell = next(c for c in G.cells(G.GRIDS["quick"]) if c.name == "bound vx=1.5")
    trial = G.trial_scenarios(cell, G.GRIDS["quick"], str(CKPT), "dynaflow")[0]
    assert trial.controller.planner.gains() == {"bound": {"front": 1.2, "rear": 1.0}}
    corridor = next(c for c in G.cells(G.GRIDS["quick"]) if c.kind == "corridor")
    assert G.trial_scenarios(corridor, G.GRIDS["quick"], str(CKPT), "dynaflow")[0].controller.planner.gains() == {}
    assert parse_gain(None) is None and parse_gain(["none"]) == {}
    assert parse_gain(["bound.front=1.3", "bound.rear=0.9"]) == {"bound": {"front": 1.3, "rear": 0.9}}
    with pytest.raises(UserInputError, match="expected GAIT.LEGS=K"):
        parse_gain(["bound=1.3"])
    with pytest.raises(UserInputError, match="--oscillation-gain.bound: unknown leg pair 'hind'"):
        G.controller(oscillation_gain=parse_gain(["bound.hind=1.3"]))
