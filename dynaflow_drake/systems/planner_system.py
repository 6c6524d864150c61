"""DynaFlowPlanner: receding-horizon control with any planner object of the planner contract.

Timing (control ticks k = 0, 1, ... at t_k = k control_dt). The system has one periodic unrestricted
update per tick. Drake applies unrestricted updates before discrete ones at the same time, so at
tick k the update reads `state_estimated` = x_k (the plant has not stepped yet), and the action it
writes is the one the plant applies over [t_k, t_k+1). The receding-horizon timing (which ticks plan,
latency_ticks, fallback to the last good plan, the hold action 0) is control.receding_horizon's, the
core the batched Monte Carlo backend runs too; on planning ticks this system calls planner.plan(x_k, c_k).
latency_ticks = 0 is the ideal synchronous planner; ensemble_plans > 1 averages overlapping plans (the core's
temporal ensembling); command_feedback conditions each plan on the command plus control.command_feedback's integral
of its tracking error, updated every tick (discrete state, as the batched executor keeps it).

A plan with a NaN/inf (states or actions), or one whose wall-clock time exceeds max_latency_ms, is
discarded, counted and logged. The core's state and the counters live in discrete state (output
`status`); wall-clock latencies and the event log are measurements kept on the instance
(`latencies_ms`, `events`).
"""

from __future__ import annotations

import logging
import time

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dynaflow_drake.control import command_feedback as cf
from dynaflow_drake.control import receding_horizon as rh
from dynaflow_drake.control.receding_horizon import plan_key
from dynaflow_drake.data.conditioning import conditioning
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.systems.command_source import COMMAND_SIZE

log = logging.getLogger(__name__)

STATUS = ("plans", "rejected_nonfinite", "rejected_late", "hold_ticks")
# Discrete group "meta": the tick counter and the planner's counters (hold_ticks is the core's).
_META = ("tick", "plans", "rejected_nonfinite", "rejected_late")
_M = {name: i for i, name in enumerate(_META)}


class DynaFlowPlanner(LeafSystem):
    """Inputs `state_estimated` (37), `command` (4: gait id, v_x, v_y, omega_z). Outputs `action` (12),
    `status` (4: plans requested, rejected non-finite, rejected late, ticks on the hold action).
    No output depends on an input directly (no feedthrough)."""

    def __init__(self, planner, cfg: Go1Config, actions_per_plan: int, latency_ticks: int = 0,
                 max_latency_ms: float | None = None, seed: int = 0, warm_up_state: np.ndarray | None = None,
                 warm_up_command: np.ndarray | None = None, ensemble_plans: int = 1,
                 command_feedback: cf.Gains | None = None):
        super().__init__()
        self.planner = planner
        self.cfg = cfg
        self.horizon = int(planner.horizon)
        rh.check_timing(self.horizon, actions_per_plan, latency_ticks, ensemble_plans)
        self._plans0 = rh.initial(1, self.horizon, ensemble_plans)  # the core's state; its layout for from_vector
        self.actions_per_plan = actions_per_plan
        self.latency_ticks = latency_ticks
        self.max_latency_ms = max_latency_ms
        self.seed = seed
        self.command_feedback = command_feedback
        self.latencies_ms: list[float] = []
        self.events: list[tuple[float, str, str]] = []
        self.warm_up_ms: float | None = None
        if warm_up_state is not None:
            self._warm_up(warm_up_state, warm_up_command)
        self._plans = self.DeclareDiscreteState(rh.to_vector(self._plans0))  # no plan yet
        self._meta = self.DeclareDiscreteState(len(_META))
        self._action = self.DeclareDiscreteState(S.ACTION_DIM)
        self._integral = self.DeclareDiscreteState(3)  # command_feedback's correction of [v_x, v_y, omega_z]
        self._state_in = self.DeclareVectorInputPort("state_estimated", S.STATE_DIM)
        self._command_in = self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self.DeclarePeriodicUnrestrictedUpdateEvent(cfg.control_dt, 0.0, self._update)
        self.DeclareVectorOutputPort("action", S.ACTION_DIM, self._calc_action,
                                     prerequisites_of_calc={self.discrete_state_ticket(self._action)})
        self.DeclareVectorOutputPort("status", len(STATUS), self._calc_status,
                                     prerequisites_of_calc={self.discrete_state_ticket(self._meta),
                                                            self.discrete_state_ticket(self._plans)})

    def _warm_up(self, x0: np.ndarray, command: np.ndarray) -> None:
        """One plan at construction so that compilation never happens on a tick; checks the planner's output."""
        t0 = time.perf_counter()
        states, actions = self.planner.plan(x0, self._conditioning(x0, command), key=plan_key(self.seed, 0))
        self.warm_up_ms = 1e3 * (time.perf_counter() - t0)
        if actions is None:
            raise UserInputError("planner: returned no actions (a state-only model cannot drive the robot)")
        self._check_shapes(states, actions)

    def _check_shapes(self, states, actions) -> None:
        want_s, want_a = (self.horizon, S.STATE_DIM), (self.horizon, S.ACTION_DIM)
        if np.shape(states) != want_s or np.shape(actions) != want_a:
            raise RuntimeError(f"planner.plan: expected states {want_s} and actions {want_a}, got {np.shape(states)} and {np.shape(actions)}")

    @staticmethod
    def _conditioning(x: np.ndarray, command: np.ndarray) -> np.ndarray:
        return conditioning(np.asarray(x, dtype=float), int(round(command[0])), np.asarray(command[1:], dtype=float))

    def _update(self, context, state) -> None:
        plans = rh.from_vector(context.get_discrete_state(self._plans).get_value(), self._plans0)
        meta = context.get_discrete_state(self._meta).get_value().copy()
        k = int(meta[_M["tick"]])
        integral = context.get_discrete_state(self._integral).get_value()
        planning = rh.wants_plan(k, self.actions_per_plan)
        if planning or self.command_feedback is not None:  # the inputs are read once, and only where used
            x = np.asarray(self._state_in.Eval(context), dtype=float)
            command = np.asarray(self._command_in.Eval(context), dtype=float)
        if self.command_feedback is not None:
            integral = cf.update(integral[None], [int(round(command[0]))], command[None, 1:], x[None],
                                 self.command_feedback, self.cfg.control_dt)[0]
        if planning:
            actions, usable = self._request_plan(context.get_time(), x, command, meta, integral)
            plans = rh.submit(plans, k, actions[None], [usable], self.latency_ticks)
        plans, action = rh.action(plans, k)
        meta[_M["tick"]] = k + 1
        state.get_mutable_discrete_state(self._plans).SetFromVector(rh.to_vector(plans))
        state.get_mutable_discrete_state(self._meta).SetFromVector(meta)
        state.get_mutable_discrete_state(self._action).SetFromVector(action[0])
        state.get_mutable_discrete_state(self._integral).SetFromVector(integral)

    def _request_plan(self, t: float, x: np.ndarray, command: np.ndarray, meta: np.ndarray,
                      integral: np.ndarray) -> tuple[np.ndarray, bool]:
        """Call the planner on this tick's state `x` and `command` corrected by `integral`: (actions, usable); an
        unusable plan is counted and logged."""
        command = command.copy()
        command[1:] += integral
        index = int(meta[_M["plans"]])
        meta[_M["plans"]] += 1
        t0 = time.perf_counter()
        states, actions = self.planner.plan(x, self._conditioning(x, command), key=plan_key(self.seed, index))
        latency_ms = 1e3 * (time.perf_counter() - t0)
        self.latencies_ms.append(latency_ms)
        if actions is None:
            raise RuntimeError("planner.plan returned no actions")
        self._check_shapes(states, actions)
        actions = np.asarray(actions, dtype=float)
        if not (np.isfinite(states).all() and np.isfinite(actions).all()):
            meta[_M["rejected_nonfinite"]] += 1
            self._event(t, "rejected_nonfinite", f"plan {index} contains NaN/inf; kept the last good plan")
            return actions, False
        if self.max_latency_ms is not None and latency_ms > self.max_latency_ms:
            meta[_M["rejected_late"]] += 1
            self._event(t, "rejected_late", f"plan {index} took {latency_ms:.1f} ms > max_latency_ms {self.max_latency_ms:g}")
            return actions, False
        return actions, True

    def _event(self, t: float, kind: str, detail: str) -> None:
        self.events.append((t, kind, detail))
        log.warning("t=%.3f s: %s", t, detail)

    def _calc_action(self, context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._action).get_value())

    def _calc_status(self, context, output: BasicVector) -> None:
        meta = context.get_discrete_state(self._meta).get_value()
        plans = rh.from_vector(context.get_discrete_state(self._plans).get_value(), self._plans0)
        output.SetFromVector([meta[_M[name]] for name in _META[1:]] + [plans.hold_ticks[0]])
