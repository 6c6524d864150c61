"""The action scale is a per-checkpoint setting: recorded in the manifest, used by Φ, refused where a robot disagrees."""

import json

import jax
import numpy as np
import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.baselines.inverse_dynamics import IDConfig, InverseDynamics, check_same_robot, init_params
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.flow.normalizer import Standardizer
from dynaflow_drake.flow.planner import load_planner
from dynaflow_drake.flow.train import Trainer
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.physics.mujoco_rollout import MujocoRollout
from dynaflow_drake.robot.config import ACTION_SCALES, GO1, REPO_ROOT
from dynaflow_drake.composition.station import build_diagram

GALLOP = GO1.with_action_scale("gallop")


@pytest.fixture(scope="module")
def gallop_checkpoint(arrays, tmp_path_factory):
    """A small DynaFlow checkpoint made for the gallop action scale (Trainer.create's robot argument), its weights
    perturbed at random so that it plans non-zero actions (a fresh network's adaLN-zero output is u = 0)."""
    trainer = Trainer.create(TrainConfig.from_dict({"model": "small", "batch_size": 8, "steps": 1}), arrays, robot=GALLOP)
    leaves, tree = jax.tree_util.tree_flatten(trainer.state["ema_params"])
    keys = jax.random.split(jax.random.PRNGKey(0), len(leaves))
    noisy = [p + 0.2 * jax.random.normal(k, p.shape, p.dtype) for p, k in zip(leaves, keys)]
    trainer.state["ema_params"] = jax.tree_util.tree_unflatten(tree, noisy)
    out = tmp_path_factory.mktemp("gallop") / "dynaflow"
    trainer.save(out, "synthetic")
    return out


def test_named_and_custom_scales(cfg):
    assert cfg.action_scale == ACTION_SCALES["default"] == (0.3, 0.5, 0.5) * 4  # trot/bound unchanged
    assert GALLOP.action_scale == ACTION_SCALES["gallop"] and model_hash(GALLOP) != model_hash(cfg)
    assert cfg.with_action_scale([0.4] * 12).action_scale == (0.4,) * 12
    for bad in ("galop", [0.3] * 11, [-0.3] * 12, [float("nan")] * 12):
        with pytest.raises(UserInputError, match="action_scale"):
            cfg.with_action_scale(bad)


def test_the_scale_round_trips_through_a_checkpoint_into_phi(gallop_checkpoint, home):
    manifest = json.loads((gallop_checkpoint / "checkpoint.json").read_text())
    assert manifest["conventions"]["action_scale"] == list(ACTION_SCALES["gallop"])
    assert manifest["model_hash"] == model_hash(GALLOP)
    planner = load_planner(gallop_checkpoint, c_rollout=True)
    assert planner.cfg.action_scale == ACTION_SCALES["gallop"]
    states, actions = planner.plan(home, np.zeros(39), key=0)
    assert np.abs(actions).max() > 0.1
    np.testing.assert_allclose(states, MujocoRollout(GALLOP).rollout(home, actions))  # Φ with the checkpoint's scale
    assert np.abs(states - MujocoRollout(GO1).rollout(home, actions)).max() > 1e-3  # and not the default one


def test_a_scenario_whose_robot_disagrees_is_refused_in_one_line(gallop_checkpoint):
    scenario = sc.load_scenario(REPO_ROOT / "scenarios" / "trot_closed_loop.yaml")
    with pytest.raises(UserInputError) as e:
        build_diagram(scenario, planner=load_planner(gallop_checkpoint, c_rollout=True), progress=False)
    assert "action_scale" in str(e.value) and "\n" not in str(e.value)


def test_an_inverse_dynamics_model_of_another_scale_is_refused(cfg):
    config = IDConfig(hidden=(4,))
    model = InverseDynamics(config, cfg, Standardizer(np.zeros(72, np.float32), np.ones(72, np.float32)),
                            init_params(config, jax.random.PRNGKey(0)))
    check_same_robot(model, cfg, "here")
    with pytest.raises(UserInputError, match="action_scale"):
        check_same_robot(model, GALLOP, "here")
