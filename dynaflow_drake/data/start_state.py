"""An initial state taken from a dataset: one stored state, lifted so that no foot is below the floor.

A retargeted clip (docs/mocap.md) starts mid-motion with feet in the floor; a simulation started
there would push them out violently. The base is raised by the deepest foot penetration, so the
lowest foot just touches the floor; everything else (pose, velocities) is the dataset's.
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.data.dataset import load_dataset
from dynaflow_drake.data.mocap_diagnostics import foot_clearance
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config


def lift_above_floor(x: np.ndarray, cfg: Go1Config) -> np.ndarray:
    """x (37,) in float64 with a unit quaternion and the base raised by the deepest foot penetration (if any)."""
    x = np.array(x, dtype=np.float64)
    x[S.BASE_QUAT] /= np.linalg.norm(x[S.BASE_QUAT])
    x[2] += max(0.0, -float(foot_clearance(cfg, x[None]).min()))
    return x


def dataset_state(path, trajectory: int, step: int, cfg: Go1Config, key: str = "initial_state") -> np.ndarray:
    """states[trajectory, step] of the dataset at `path` (checked against cfg's model), lifted above the floor."""
    ds = load_dataset(path, cfg)
    for name, index, size in (("trajectory", trajectory, ds.n_trajectories), ("step", step, ds.n_steps)):
        if not 0 <= index < size:
            raise UserInputError(f"{key}.{name}: expected an index in [0, {size}) ({path}), got {index}")
    return lift_above_floor(ds.states[trajectory, step], cfg)
