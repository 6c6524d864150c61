"""Oscillation gain: a plan's actions scaled about their mean over the horizon, per gait and leg pair.

A one-step flow plan is the network's estimate of the mean future, and a mean of slightly different strides has a
smaller swing than any one of them: the shipped small planner's front-leg actions in the bound at 1.5 m/s swing
0.6-0.8 times as far as the expert's that made its data, and there the bound's front legs fold on landing and the
base dives nose-down (docs/scenarios.md). The gain g scales each plan's deviation from its mean,
u'_k = clip(m + g (u_k - m), -1, 1) with m the plan's mean action, per joint; Φ then rolls out u', so the planned
states remain the rollout of the actions executed.
"""

from __future__ import annotations

import math

import numpy as np

from dynaflow_drake.data.conditioning import COND_SLICES, GAITS
from dynaflow_drake.errors import UserInputError

LEGS = {"front": slice(0, 6), "rear": slice(6, 12)}  # FR, FL | RR, RL: three joints each
MAX_GAIN = 5.0


def gain_table(spec: dict, where: str = "oscillation_gain") -> np.ndarray | None:
    """{gait: {leg pair: gain}} -> (len(GAITS), 12) per-joint gains (1 where not named); None for an empty spec.
    A gait, leg pair or gain out of range is a one-line UserInputError naming `where`."""
    if not spec:
        return None
    table = np.ones((len(GAITS), 12), np.float32)
    for gait, legs in spec.items():
        if gait not in GAITS:
            raise UserInputError(f"{where}: unknown gait {gait!r}; expected one of {list(GAITS)}")
        for leg, gain in legs.items():
            if leg not in LEGS:
                raise UserInputError(f"{where}.{gait}: unknown leg pair {leg!r}; expected one of {list(LEGS)}")
            if not (isinstance(gain, (int, float)) and math.isfinite(gain) and 0 < gain <= MAX_GAIN):
                raise UserInputError(f"{where}.{gait}.{leg}: expected a gain in (0, {MAX_GAIN:g}], got {gain!r}")
            table[GAITS.index(gait), LEGS[leg]] = gain
    return table


def scale(actions, cond, table):
    """actions (B, H, 12) scaled about each plan's mean by the row of `table` (G, 12) of its gait (one-hot in cond
    (B, 39)), clipped to [-1, 1]; a joint of gain 1 keeps its actions bit for bit (pure JAX)."""
    import jax.numpy as jnp  # JAX: only where a planner samples (scenario validation needs gain_table alone)

    gains = jnp.asarray(table)[jnp.argmax(cond[:, COND_SLICES["gait"]], axis=1)][:, None, :]
    mean = actions.mean(axis=1, keepdims=True)
    return jnp.where(gains == 1.0, actions, jnp.clip(mean + gains * (actions - mean), -1.0, 1.0))
