"""A dataset's actions re-expressed in another action scale: the same joint-position targets, so the same
transitions. u' = (q_target(u) - nominal) / scale', with q_target the data's action map (clipped to the joint
limits); the conventions and model hash in the metadata follow the new scale."""

from __future__ import annotations

import dataclasses

import numpy as np

from dynaflow_drake.data.dataset import Dataset
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.model import model_hash
from dynaflow_drake.robot.config import Go1Config


def rescale_actions(ds: Dataset, robot: Go1Config, scale, where: str) -> tuple[Dataset, Go1Config]:
    """(ds with its actions in `scale`, the robot of that scale); `robot` is the data's. UserInputError if a target
    needs |u'| > 1 in the new scale."""
    if ds.actions is None:
        raise UserInputError(f"{where}: no actions to re-express in action scale {scale!r}")
    new = robot.with_action_scale(scale)
    actions = (robot.action_to_target(ds.actions.astype(np.float64)) - np.asarray(new.nominal_pose)) / np.asarray(new.action_scale)
    worst = float(np.abs(actions).max(initial=0.0))
    if worst > 1.0 + 1e-6:
        raise UserInputError(f"{where}: action scale {scale!r} cannot express these actions' joint targets (|u| up to {worst:.2f} > 1)")
    meta = {**ds.meta, "conventions": new.to_dict(), "model_hash": model_hash(new),
            "actions_rescaled_from": list(robot.action_scale)}
    return dataclasses.replace(ds, actions=np.clip(actions, -1.0, 1.0).astype(np.float32), meta=meta), new
