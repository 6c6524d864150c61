"""Training-time augmentation of sampled windows (each off unless the training config turns it on).

- Initial-state perturbation (the DynaFlow authors' release): uniform noise on chosen parts of each window's
  first state x0 before Φ rolls out from it, with c recomputed from the perturbed state; the target X1 stays
  the demonstrated future, so the plan learns to steer back from states the demonstrations never visit.
- Gait-id dropout: the gait one-hot of a random fraction of windows set to zeros (an "unknown gait" input).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from dynaflow_drake.data.conditioning import COND_SLICES, with_state
from dynaflow_drake.robot import state as S

# The parts of x0 the perturbation may touch, by their config names (units: rad, m/s, rad/s).
PERTURBABLE = {"joint_position": S.JOINT_POS, "base_linear_velocity": S.BASE_LINVEL, "base_angular_velocity": S.BASE_ANGVEL}


def perturbation_scale(magnitudes: dict) -> np.ndarray:
    """(37,) half-widths of the uniform x0 noise from {part name: magnitude}."""
    scale = np.zeros(S.STATE_DIM, np.float32)
    for name, magnitude in magnitudes.items():
        scale[PERTURBABLE[name]] = magnitude
    return scale


def augment(batch: dict, key, scale, gait_dropout: float) -> dict:
    """The batch with x0 perturbed by U(-scale, scale) (c recomputed from it) and a `gait_dropout` fraction of the
    gait one-hots zeroed; scale (37,) of zeros and gait_dropout 0 return it unchanged (traced once either way)."""
    out = dict(batch)
    kx, kg = jax.random.split(key)
    if np.any(scale):
        x0 = batch["x0"] + jnp.asarray(scale) * jax.random.uniform(kx, batch["x0"].shape, minval=-1.0, maxval=1.0)
        out["x0"], out["cond"] = x0, with_state(batch["cond"], x0, xp=jnp)
    if gait_dropout > 0:
        drop = jax.random.uniform(kg, batch["x0"].shape[:1]) < gait_dropout
        gait = COND_SLICES["gait"]
        out["cond"] = out["cond"].at[:, gait].set(jnp.where(drop[:, None], 0.0, out["cond"][:, gait]))
    return out
