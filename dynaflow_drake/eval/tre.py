"""Trajectory Reconstruction Error: MSE between a reference trajectory and a generated one (and its speed bias).

TRE(X̃, X̂) = mean over the H steps and the 37 state dimensions of (X̂ - X̃)², per sample, in raw
state units (DynaFlow paper, Sec. VI-A). It is meaningful only when the generated trajectory
starts from the reference's x0 and every method draws the same initial Gaussian sample.
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S


def _check_pair(reference, generated) -> tuple[np.ndarray, np.ndarray]:
    reference, generated = np.asarray(reference, np.float64), np.asarray(generated, np.float64)
    if reference.shape != generated.shape or reference.ndim < 2 or reference.shape[-1] != S.STATE_DIM:
        raise UserInputError(f"TRE: expected reference and generated of the same shape (..., H, 37), got {reference.shape} and {generated.shape}")
    return reference, generated


def tre(reference, generated) -> np.ndarray:
    """Per-sample TRE: reference and generated (..., H, 37) -> (...,)."""
    reference, generated = _check_pair(reference, generated)
    return ((generated - reference) ** 2).mean(axis=(-2, -1))


def tre_by_group(reference, generated) -> dict[str, np.ndarray]:
    """Per-sample MSE restricted to each state group of robot.state.GROUPS (the headline TRE weights them by size)."""
    reference, generated = _check_pair(reference, generated)
    sq = (generated - reference) ** 2
    return {name: sq[..., sl].mean(axis=(-2, -1)) for name, sl in S.GROUPS.items()}


def speed_bias(reference, generated) -> np.ndarray:
    """Per-sample |mean base-frame v_x| (m/s) of generated minus reference's: < 0 when plans walk slower, either way."""
    reference, generated = _check_pair(reference, generated)
    speed = lambda x: np.abs(S.body_linear_velocity(x, np)[..., 0].mean(axis=-1))
    return speed(generated) - speed(reference)
