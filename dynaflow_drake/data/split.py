"""The train / held-out split of a dataset by trajectory (windows never straddle the split)."""

from __future__ import annotations

import numpy as np

from dynaflow_drake.data.dataset import Dataset
from dynaflow_drake.data.metrics import fell
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.config import GO1, Go1Config


def split_by_trajectory(ds: Dataset, held_out_fraction: float = 0.1, seed: int = 0, exclude_failed: bool = True,
                        cfg: Go1Config = GO1) -> tuple[np.ndarray, np.ndarray]:
    """(train_idx, held_idx): a random split of trajectory indices; fallen trajectories are left out of both by default."""
    if not 0.0 <= held_out_fraction < 1.0:
        raise UserInputError(f"held_out_fraction: expected a value in [0, 1), got {held_out_fraction}")
    candidates = np.flatnonzero(~fell(ds.states, cfg)) if exclude_failed else np.arange(ds.n_trajectories)
    if candidates.size == 0:
        raise UserInputError("dataset: no trajectory left to split (every trajectory falls)")
    perm = np.random.default_rng(seed).permutation(candidates)
    n_held = int(round(held_out_fraction * perm.size))
    if held_out_fraction > 0 and perm.size >= 2:
        n_held = min(max(n_held, 1), perm.size - 1)
    return np.sort(perm[n_held:]), np.sort(perm[:n_held])
