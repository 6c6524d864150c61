"""Command feedback: an integral outer loop on the command a DynaFlow plan is conditioned on, for B trials at once
(numpy or jax.numpy, `xp`); the Drake DynaFlowPlanner (B = 1) and the batched executor both call it.

The planner walks slower than commanded (the shipped small model trots 0.24 m/s short at 2 m/s), so the controller
conditions each plan on command + I, where every control tick I += gain * (command - measured) * control_dt on each
axis whose error is within `band` (conditional integration: nothing winds up while the robot accelerates from
standing or after a step in the command), clamped to +-limit. Axes: v_x, v_y (m/s, the base frame) and omega_z (rad/s,
the base yaw rate), measured on the state the controller sees. It acts only while the commanded gait is one of
`gaits` (otherwise the correction is zero, and it starts again from zero when such a gait returns): on the shipped
planner it makes the trot track its command but the bound at 1.5-2 m/s fall more often (docs/scenarios.md).
None (the default) or gain 0 is no feedback.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dynaflow_drake.robot import state as S


class Gains(NamedTuple):
    """A scenario CommandFeedback's numbers as tuples (hashable: part of a compiled loop's key; its `gains()`)."""

    gain: tuple
    band: tuple
    limit: tuple
    gaits: tuple  # gait ids (data.conditioning.GAITS)


def measured(x, xp=np):
    """(v_x, v_y, omega_z) (..., 3) of states x (..., 37): body-frame planar velocity and yaw rate."""
    return xp.concatenate([S.body_linear_velocity(x, xp)[..., :2], x[..., S.BASE_ANGVEL][..., 2:]], axis=-1)


def initial(batch: int, dtype=np.float64, xp=np):
    """No correction yet: (B, 3) zeros."""
    return xp.zeros((batch, 3), dtype)


def update(integral, gait, command, x, feedback: Gains | None, dt: float, xp=np):
    """The correction after one control tick: integral (B, 3), the commanded gait ids (B,), command (B, 3)
    [v_x, v_y, omega_z], seen states x (B, 37); `feedback` None: the integral stays zero."""
    if feedback is None:
        return integral
    error = command - measured(x, xp)
    gain, band, limit = (xp.asarray(v, integral.dtype) for v in (feedback.gain, feedback.band, feedback.limit))
    step = xp.where(xp.abs(error) <= band, gain * error * dt, xp.zeros((), integral.dtype))
    active = xp.isin(xp.asarray(gait), xp.asarray(feedback.gaits))[:, None]
    return xp.where(active, xp.clip(integral + step, -limit, limit), xp.zeros((), integral.dtype))
