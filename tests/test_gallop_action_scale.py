"""The gallop action scale where it is chosen: the training-config key, a state-only clip that fits a robot of any
scale, the scenario's robot field, the inverse-dynamics data re-expressed in another scale."""

import dataclasses

import numpy as np
import pytest

from dynaflow_drake.composition import scenario as sc
from dynaflow_drake.data.action_scale import rescale_actions
from dynaflow_drake.data.dataset import Dataset, load_dataset, make_meta, save_dataset
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.flow.config import TrainConfig
from dynaflow_drake.robot.config import ACTION_SCALES


def test_training_config_names_the_robots_action_scale(cfg):
    assert TrainConfig().action_scale == "default" and TrainConfig().robot() == cfg
    assert TrainConfig.from_dict({"action_scale": "gallop"}).robot().action_scale == ACTION_SCALES["gallop"]
    with pytest.raises(UserInputError, match="action_scale: expected one of"):
        TrainConfig.from_dict({"action_scale": "galop"})


def test_a_state_only_clip_loads_for_a_robot_of_any_scale(tmp_path, random_action_dataset, cfg):
    _, ds = random_action_dataset
    gallop = cfg.with_action_scale("gallop")
    save_dataset(tmp_path / "clip.npz", dataclasses.replace(ds, actions=None))
    assert load_dataset(tmp_path / "clip.npz", gallop).actions is None
    with pytest.raises(UserInputError, match="action_scale"):  # actions of one scale do not fit a robot of another
        load_dataset(random_action_dataset[0], gallop)


def test_the_scenario_robot_has_an_action_scale(cfg):
    s = sc.load_scenario(scenario_text="{robot: !MujocoGo1 {action_scale: gallop}}")
    assert sc.robot_config(s).action_scale == ACTION_SCALES["gallop"]
    assert sc.robot_config(sc.load_scenario(scenario_text="{robot: !MujocoGo1 {}}")).action_scale == cfg.action_scale
    with pytest.raises(UserInputError, match=r"robot\.action_scale: expected one of"):
        sc.robot_config(sc.load_scenario(scenario_text="{robot: !MujocoGo1 {action_scale: galop}}"))


def test_rescaled_actions_keep_every_joint_target(random_action_dataset, cfg):
    _, ds = random_action_dataset
    new, robot = rescale_actions(ds, cfg, "gallop", "here")
    np.testing.assert_allclose(robot.action_to_target(new.actions), cfg.action_to_target(ds.actions), atol=1e-6)
    assert tuple(new.meta["conventions"]["action_scale"]) == ACTION_SCALES["gallop"] and new.meta["model_hash"] != ds.meta["model_hash"]
    with pytest.raises(UserInputError, match="cannot express"):  # a smaller scale does not reach the same targets
        rescale_actions(dataclasses.replace(ds, actions=np.ones_like(ds.actions)), cfg, [0.1] * 12, "here")
    with pytest.raises(UserInputError, match="no actions"):
        rescale_actions(dataclasses.replace(ds, actions=None), cfg, "gallop", "here")
