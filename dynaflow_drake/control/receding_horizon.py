"""The receding-horizon timing of DynaFlow control, for B trials at once (pure numpy).

Control ticks k = 0, 1, ... On ticks with k % actions_per_plan == 0 the caller plans from x_k and submits
the plan (actions (B, H, A) and a per-trial `usable` mask); trial b's plan takes effect at tick
k + latency_ticks, and its index i is always the action for tick k + i, so it executes indices
[latency_ticks, latency_ticks + actions_per_plan). An unusable plan (NaN/inf, too late) is dropped: the
last good plan keeps running up to its horizon, then the hold action 0 (the nominal pose), which is also
the action before the first plan takes effect. Each tick's `action(k)` must be asked once, in tick order.

Temporal ensembling (`ensemble_plans` m > 1, as in action-chunking policies): the core keeps the last m plans
that took effect, and the action of tick k is the mean of their actions for tick k (plan s, requested at tick
s, contributes its index k - s while that is within its horizon). m = 1 is the plain receding horizon above,
bit for bit. Consecutive plans that disagree on the gait phase then blend instead of jumping, which is what
makes replanning every tick work (docs/scenarios.md, "Replanning rate").

Since latency_ticks <= actions_per_plan, at most one plan per trial is pending at a time (a plan is due
before the next one is submitted), so the state is fixed-size arrays; `state_vector` / `set_state_vector`
flatten them, e.g. into a Drake discrete state.
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.state import ACTION_DIM


class RecedingHorizon:
    """Plan queue of B trials: the last `ensemble_plans` plans that took effect (newest first) and the ticks they
    were requested at, one pending plan and the tick it takes effect at (-1: none), and the ticks each trial held
    the zero action."""

    def __init__(self, batch: int, horizon: int, actions_per_plan: int, latency_ticks: int = 0,
                 action_dim: int = ACTION_DIM, dtype=np.float64, ensemble_plans: int = 1):
        if not (0 <= latency_ticks <= actions_per_plan and 1 <= actions_per_plan <= horizon - latency_ticks):
            raise UserInputError(f"planner: expected 0 <= latency_ticks <= actions_per_plan <= horizon ({horizon}) - latency_ticks, "
                                 f"got actions_per_plan={actions_per_plan}, latency_ticks={latency_ticks}")
        if not 1 <= ensemble_plans <= horizon:
            raise UserInputError(f"planner: expected 1 <= ensemble_plans <= horizon ({horizon}), got {ensemble_plans}")
        self.batch, self.horizon, self.actions_per_plan, self.latency_ticks = batch, horizon, actions_per_plan, latency_ticks
        self.ensemble_plans = ensemble_plans
        self.active = np.zeros((batch, ensemble_plans, horizon, action_dim), dtype)
        self.pending = np.zeros((batch, horizon, action_dim), dtype)
        self.has_active = np.zeros((batch, ensemble_plans), bool)
        self.active_start = np.zeros((batch, ensemble_plans), np.int64)
        self.pending_start = np.zeros(batch, np.int64)
        self.pending_at = np.full(batch, -1, np.int64)
        self.hold_ticks = np.zeros(batch, np.int64)

    def wants_plan(self, k: int) -> bool:
        """Whether tick k plans."""
        return k % self.actions_per_plan == 0

    def submit(self, k: int, actions, usable) -> None:
        """The plans made at tick k: actions (B, H, A); trials whose `usable` (B,) is False keep what they had."""
        self._promote(k)
        usable = np.asarray(usable, bool)
        self.pending[usable] = np.asarray(actions)[usable]
        self.pending_start[usable], self.pending_at[usable] = k, k + self.latency_ticks

    def action(self, k: int) -> np.ndarray:
        """The actions (B, A) applied over tick k: the mean of the active plans' indices k - start that lie within
        the horizon, else 0 (counted as held)."""
        self._promote(k)
        i = k - self.active_start
        ok = self.has_active & (i < self.horizon)  # (B, m)
        count = ok.sum(axis=1)
        self.hold_ticks += count == 0
        b, j = np.nonzero(ok)
        total = np.zeros((self.batch, self.active.shape[3]), self.active.dtype)
        np.add.at(total, b, self.active[b, j, i[b, j]])
        return total / np.maximum(count, 1)[:, None].astype(self.active.dtype)

    def _promote(self, k: int) -> None:
        due = (self.pending_at >= 0) & (self.pending_at <= k)
        for ring in (self.active, self.active_start, self.has_active):  # the oldest plan drops out
            ring[due] = np.roll(ring[due], 1, axis=1)
        self.active[due, 0], self.active_start[due, 0], self.has_active[due, 0] = self.pending[due], self.pending_start[due], True
        self.pending_at[due] = -1

    _FIELDS = ("active", "pending", "has_active", "active_start", "pending_start", "pending_at", "hold_ticks")

    def state_vector(self) -> np.ndarray:
        """The whole state as one float64 vector (integers are exact)."""
        return np.concatenate([np.ravel(getattr(self, f)).astype(np.float64) for f in self._FIELDS])

    def set_state_vector(self, v) -> None:
        """Restore a state_vector() of a core of the same shape."""
        v, arrays = np.asarray(v, np.float64), [getattr(self, f) for f in self._FIELDS]
        size = sum(a.size for a in arrays)
        if v.shape != (size,):
            raise ValueError(f"RecedingHorizon.set_state_vector: expected {size} values, got shape {v.shape}")
        offset = 0
        for a in arrays:
            a[...] = v[offset:offset + a.size].reshape(a.shape)
            offset += a.size
