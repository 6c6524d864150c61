"""Open-loop execution: chain plans into one long action sequence, and a source that plays it."""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem
from tqdm import tqdm

from dynaflow_drake.data.conditioning import conditioning
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.control.receding_horizon import plan_key


@dataclasses.dataclass
class Chain:
    """Chained plans: actions (N, 12), the planned states after each action (N, 37), the tick at which each
    segment starts and the command [gait, v_x, v_y, omega_z] it was planned with."""

    actions: np.ndarray
    states: np.ndarray
    segment_starts: list[int]
    latencies_ms: list[float]
    commands: np.ndarray


def chain_plans(planner, x0: np.ndarray, command_at: Callable[[float], np.ndarray], num_actions: int, cfg: Go1Config,
                actions_per_segment: int | None = None, seed: int = 0, progress: bool = True,
                steer: Callable[[float, np.ndarray, np.ndarray], np.ndarray] | None = None) -> Chain:
    """Iterative sampling: segment j is planned from the last planned state x of segment j-1 (x0 for j = 0) with
    the command at its start time t (or steer(t, that command, x): plan-level feedback, e.g.
    control.path_keeping.PathKeeper); the first actions_per_segment (default: the horizon) actions are kept."""
    per = int(actions_per_segment or planner.horizon)
    if not 1 <= per <= planner.horizon:
        raise ValueError(f"chain_plans: expected 1 <= actions_per_segment <= {planner.horizon}, got {per}")
    actions, states, starts, latencies, commands = [], [], [], [], []
    x = np.asarray(x0, dtype=float)
    n_segments = -(-num_actions // per)
    for j in tqdm(range(n_segments), desc="chaining plans", unit="plan", disable=not progress):
        tick = j * per
        command = np.asarray(command_at(tick * cfg.control_dt), dtype=float)
        if steer is not None:
            command = np.asarray(steer(tick * cfg.control_dt, command, x), dtype=float)
        commands.append(command)
        c = conditioning(x, int(round(command[0])), command[1:])
        t0 = time.perf_counter()
        X, U = planner.plan(x, c, key=plan_key(seed, j))
        latencies.append(1e3 * (time.perf_counter() - t0))
        if U is None or not (np.isfinite(X).all() and np.isfinite(U).all()):
            raise RuntimeError(f"chain_plans: the plan of segment {j} (t = {tick * cfg.control_dt:.2f} s) has no finite actions/states")
        keep = min(per, num_actions - tick)
        actions.append(np.asarray(U[:keep], dtype=float))
        states.append(np.asarray(X[:keep], dtype=float))
        starts.append(tick)
        x = states[-1][-1]
    return Chain(np.concatenate(actions), np.concatenate(states), starts, latencies, np.array(commands))


class OpenLoopActionSource(LeafSystem):
    """Output `action` (12): actions[k] over control tick k, then 0 (the nominal pose) after the last one.
    A discrete tick counter (updated with the plant, at the same times) selects the action, so tick k of
    the plant reads actions[k] exactly."""

    def __init__(self, actions: np.ndarray, control_dt: float):
        super().__init__()
        actions = np.asarray(actions, dtype=float)
        if actions.ndim != 2 or actions.shape[1] != S.ACTION_DIM or not np.isfinite(actions).all():
            raise ValueError(f"OpenLoopActionSource: expected finite actions of shape (N, 12), got {actions.shape}")
        self._actions = actions
        self._tick = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(control_dt, 0.0, self._advance)
        self.DeclareVectorOutputPort("action", S.ACTION_DIM, self._calc, prerequisites_of_calc={self.xd_ticket()})

    @property
    def num_actions(self) -> int:
        """Length of the action sequence."""
        return len(self._actions)

    def _advance(self, context, discrete_state) -> None:
        discrete_state.get_mutable_vector(self._tick).SetFromVector(context.get_discrete_state(self._tick).get_value() + 1)

    def _calc(self, context, output: BasicVector) -> None:
        k = int(context.get_discrete_state(self._tick).get_value()[0])
        output.SetFromVector(self._actions[k] if k < len(self._actions) else np.zeros(S.ACTION_DIM))
