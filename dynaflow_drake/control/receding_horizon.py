"""The receding-horizon core of DynaFlow control, for B trials at once: pure functions of arrays (numpy or jax.numpy,
`xp`), which the Drake DynaFlowPlanner (B = 1, numpy) and the batched executor (inside its jitted scan) both call.

Control ticks k = 0, 1, ... On ticks with k % actions_per_plan == 0 the caller plans from x_k and submits the
plan (actions (B, H, A) and a per-trial `usable` mask); trial b's plan takes effect at tick k + latency_ticks,
and its index i is always the action for tick k + i, so it executes indices [latency_ticks, latency_ticks +
actions_per_plan). An unusable plan (NaN/inf, too late) is dropped: the last good plan keeps running up to its
horizon, then the hold action 0 (the nominal pose), which is also the action before the first plan takes effect.
Each tick's `action(plans, k)` is asked once, in tick order.

Temporal ensembling (`ensemble_plans` m > 1, as in action-chunking policies): the core keeps the last m plans
that took effect, and the action of tick k is the mean of their actions for tick k (plan s, requested at tick
s, contributes its index k - s while that is within its horizon). m = 1 is the plain receding horizon above,
bit for bit. Consecutive plans that disagree on the gait phase then blend instead of jumping, which is what
makes replanning every tick work (docs/scenarios.md, "Replanning rate").

Since latency_ticks <= actions_per_plan, at most one plan per trial is pending at a time (a plan is due before
the next one is submitted), so the state is fixed-size arrays (`Plans`); `to_vector` / `from_vector` flatten
them, e.g. into a Drake discrete state.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.state import ACTION_DIM


class Plans(NamedTuple):
    """The last m plans that took effect (newest first) and the ticks they were requested at, one pending plan and
    the tick it takes effect at (-1: none), and the ticks each trial held the zero action."""

    active: object  # (B, m, H, A)
    active_start: object  # (B, m)
    has_active: object  # (B, m) bool
    pending: object  # (B, H, A)
    pending_start: object  # (B,)
    pending_at: object  # (B,)
    hold_ticks: object  # (B,)


def plan_key(seed: int, plan_index: int) -> int:
    """The deterministic PRNG key (an int) for the plan_index-th plan of a run with this seed."""
    return int(np.random.SeedSequence([seed, plan_index]).generate_state(1)[0])


def check_timing(horizon: int, actions_per_plan: int, latency_ticks: int = 0, ensemble_plans: int = 1) -> None:
    """Refuse settings the core cannot run (one-line UserInputError)."""
    if not (0 <= latency_ticks <= actions_per_plan and 1 <= actions_per_plan <= horizon - latency_ticks):
        raise UserInputError(f"planner: expected 0 <= latency_ticks <= actions_per_plan <= horizon ({horizon}) - latency_ticks, "
                             f"got actions_per_plan={actions_per_plan}, latency_ticks={latency_ticks}")
    if not 1 <= ensemble_plans <= horizon:
        raise UserInputError(f"planner: expected 1 <= ensemble_plans <= horizon ({horizon}), got {ensemble_plans}")


def initial(batch: int, horizon: int, ensemble_plans: int = 1, action_dim: int = ACTION_DIM, dtype=np.float64,
            xp=np) -> Plans:
    """No plan yet."""
    ints = np.int64 if xp is np else xp.int32
    return Plans(xp.zeros((batch, ensemble_plans, horizon, action_dim), dtype), xp.zeros((batch, ensemble_plans), ints),
                 xp.zeros((batch, ensemble_plans), bool), xp.zeros((batch, horizon, action_dim), dtype),
                 xp.zeros(batch, ints), xp.full(batch, -1, ints), xp.zeros(batch, ints))


def wants_plan(k, actions_per_plan: int):
    """Whether tick k plans."""
    return k % actions_per_plan == 0


def submit(plans: Plans, k, actions, usable, latency_ticks, xp=np) -> Plans:
    """The plans made at tick k: actions (B, H, A); trials whose `usable` (B,) is False keep what they had."""
    p = _promote(plans, k, xp)
    usable = xp.asarray(usable, bool)
    return p._replace(pending=xp.where(usable[:, None, None], xp.asarray(actions, p.pending.dtype), p.pending),
                      pending_start=xp.where(usable, k, p.pending_start),
                      pending_at=xp.where(usable, k + latency_ticks, p.pending_at))


def action(plans: Plans, k, xp=np):
    """(plans, the actions (B, A) applied over tick k): the mean of the active plans' indices k - start that lie within
    the horizon, else 0 (counted as held)."""
    p = _promote(plans, k, xp)
    horizon = p.active.shape[2]
    i = k - p.active_start
    ok = p.has_active & (i < horizon)  # (B, m)
    count = ok.sum(axis=1)
    index = xp.clip(i, 0, horizon - 1)[:, :, None, None]
    picked = xp.take_along_axis(p.active, index, axis=2)[:, :, 0]  # (B, m, A)
    kept = xp.where(ok[:, :, None], picked, xp.zeros((), p.active.dtype))
    total = kept[:, 0]
    for j in range(1, kept.shape[1]):  # newest first, one plan at a time (numpy's and XLA's sums round alike)
        total = total + kept[:, j]
    out = total / xp.maximum(count, 1)[:, None].astype(p.active.dtype)
    return p._replace(hold_ticks=p.hold_ticks + (count == 0)), out


def _promote(p: Plans, k, xp) -> Plans:
    """The pending plan of each trial whose time has come becomes the newest active one (the oldest drops out)."""
    due = (p.pending_at >= 0) & (p.pending_at <= k)

    def ring(a, newest):
        rolled = xp.concatenate([xp.expand_dims(newest, 1), a[:, :-1]], axis=1)
        return xp.where(due.reshape(due.shape + (1,) * (a.ndim - 1)), rolled, a)

    return p._replace(active=ring(p.active, p.pending), active_start=ring(p.active_start, p.pending_start),
                      has_active=ring(p.has_active, xp.ones_like(p.has_active[:, 0])),
                      pending_at=xp.where(due, -1, p.pending_at))


def to_vector(p: Plans) -> np.ndarray:
    """The whole state as one float64 vector (integers are exact)."""
    return np.concatenate([np.ravel(a).astype(np.float64) for a in p])


def from_vector(v, like: Plans) -> Plans:
    """A to_vector() of a state shaped as `like`, back as arrays of like's dtypes."""
    v, out, offset = np.asarray(v, np.float64), [], 0
    size = sum(a.size for a in like)
    if v.shape != (size,):
        raise ValueError(f"receding_horizon.from_vector: expected {size} values, got shape {v.shape}")
    for a in like:
        out.append(v[offset:offset + a.size].reshape(a.shape).astype(a.dtype))
        offset += a.size
    return Plans(*out)
