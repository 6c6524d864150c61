"""Drake LeafSystems that apply a run's realized disturbances (disturbances.registry) through the control cores.

* `WrenchSchedule`: the per-tick trunk wrench (pushes and the like), a source of the sim station's `applied_wrench`
  (world frame, Drake order [torque; force] at the trunk CoM).
* `ObservationSystem`: the state a controller sees, delayed by whole ticks and corrupted by per-tick noise
  (control.observation); the sim station's observer and the controller's sensor noise and observation latency.
* `CommandLinkSystem`: the action the plant applies (control.command_link: delayed, dropped and late commands).

Per-tick tables (wrench, noise, arrival ticks) are computed before the run by the disturbance kinds; the
systems' state (delay line, link) lives in Drake discrete state.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dynaflow_drake.control import command_link as link_core
from dynaflow_drake.control import observation as obs
from dynaflow_drake.robot import state as S

WRENCH_SIZE = 6


def _tick(context, control_dt: float) -> int:
    return round(context.get_time() / control_dt)


class WrenchSchedule(LeafSystem):
    """Output `wrench` (6) = table[k] at control tick k (zero after the table's last row)."""

    def __init__(self, table: np.ndarray, control_dt: float):
        super().__init__()
        self._table, self._dt = np.asarray(table, float), control_dt
        self.DeclareVectorOutputPort("wrench", WRENCH_SIZE, self._calc, prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output: BasicVector) -> None:
        k = _tick(context, self._dt)
        output.SetFromVector(self._table[k] if 0 <= k < len(self._table) else np.zeros(WRENCH_SIZE))


class ObservationSystem(LeafSystem):
    """Input `state_in` (37), output `state` (37) at control tick k: the input of `delay` ticks ago (x0 before
    there was one), plus tick k's noise, noise(k) -> (additive (37,), rotation (3,)) (None: none). delay = 0 is
    direct feedthrough."""

    def __init__(self, delay: int, noise, control_dt: float, x0: np.ndarray):
        super().__init__()
        if delay < 0:
            raise ValueError(f"ObservationSystem: expected delay >= 0, got {delay}")
        self._noise, self._delay, self._dt = noise, np.array([delay]), control_dt
        self._in = self.DeclareVectorInputPort("state_in", S.STATE_DIM)
        deps = {self.time_ticket()}
        if delay:
            self._xd = self.DeclareDiscreteState(np.ravel(obs.delay_buffer(np.asarray(x0, float)[None], [delay])))
            self.DeclarePeriodicDiscreteUpdateEvent(control_dt, 0.0, self._push)
            deps.add(self.xd_ticket())
        else:
            deps.add(self._in.ticket())
        self.DeclareVectorOutputPort("state", S.STATE_DIM, self._calc, prerequisites_of_calc=deps)

    def _buffer(self, context) -> np.ndarray:
        return context.get_discrete_state(self._xd).get_value().reshape(1, -1, S.STATE_DIM)

    def _push(self, context, discrete_state) -> None:
        x = np.asarray(self._in.Eval(context), float)[None]
        discrete_state.get_mutable_vector(self._xd).SetFromVector(np.ravel(obs.push(self._buffer(context), x)))

    def _calc(self, context, output: BasicVector) -> None:
        if self._delay[0]:
            buffer = self._buffer(context)
            x = obs.delayed(buffer, buffer[:, -1], self._delay)  # delay >= 1: the buffer's own row
        else:
            x = np.asarray(self._in.Eval(context), float)[None]
        if self._noise is not None:
            additive, rotation = self._noise(_tick(context, self._dt))
            x = obs.corrupt(x, np.asarray(additive)[None], np.asarray(rotation)[None])
        output.SetFromVector(x[0])


def table_noise(additive: np.ndarray, rotation: np.ndarray):
    """noise(k) for ObservationSystem from per-tick tables (ticks, 37) and (ticks, 3)."""
    def noise(k: int):
        if k >= len(additive):
            raise RuntimeError(f"ObservationSystem: tick {k} is past the {len(additive)} ticks it has noise for")
        return additive[k], rotation[k]

    return noise


class CommandLinkSystem(LeafSystem):
    """Input `action_in` (12), output `action` (12): what the plant applies at control tick k, the command sent at
    tick j arriving at arrivals[j] (-1: never)."""

    def __init__(self, arrivals: np.ndarray, control_dt: float):
        super().__init__()
        self._arrivals, self._dt = np.asarray(arrivals, np.int64), control_dt
        horizon = np.where(self._arrivals >= 0, self._arrivals - np.arange(len(self._arrivals)), 0)
        self._slots = int(horizon.max(initial=0)) + 1
        self._shapes = [(1, self._slots, S.ACTION_DIM), (1, self._slots), (1, S.ACTION_DIM)]
        self._in = self.DeclareVectorInputPort("action_in", S.ACTION_DIM)
        state0 = link_core.link_state(1, self._slots, S.ACTION_DIM)
        self._xd = self.DeclareDiscreteState(np.concatenate([np.ravel(a).astype(float) for a in state0]))
        self.DeclarePeriodicDiscreteUpdateEvent(control_dt, 0.0, self._update)
        self.DeclareVectorOutputPort("action", S.ACTION_DIM, self._calc,
                                     prerequisites_of_calc={self._in.ticket(), self.xd_ticket(), self.time_ticket()})

    def _step(self, context):
        v, state, offset = context.get_discrete_state(self._xd).get_value(), [], 0
        for shape in self._shapes:
            n = int(np.prod(shape))
            state.append(v[offset:offset + n].reshape(shape))
            offset += n
        state[1] = state[1].astype(np.int64)
        k = _tick(context, self._dt)
        if k >= len(self._arrivals):
            raise RuntimeError(f"CommandLinkSystem: tick {k} is past the {len(self._arrivals)} ticks it has arrivals for")
        u = np.asarray(self._in.Eval(context), float)[None]
        return link_core.link_step(state, k, u, self._arrivals[k:k + 1])

    def _update(self, context, discrete_state) -> None:
        state, _ = self._step(context)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(np.concatenate([np.ravel(a).astype(float) for a in state]))

    def _calc(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._step(context)[1][0])
