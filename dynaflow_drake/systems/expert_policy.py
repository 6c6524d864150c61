"""An Expert (docs/CONTRACTS.md: init_carry / act, e.g. the trained PPO policy) as a Drake controller system.

Same timing as DynaFlowPlanner: one periodic unrestricted update per control tick, so the update at tick k
reads `state_estimated` = x_k and `command`, and writes the action the plant applies over [t_k, t_k+1).
The expert's carry (gait-clock phase, last action) lives in discrete state; the initial clock phase is drawn
from `seed`. The act function is compiled at construction, not on the first tick; the wall-clock time of each tick's
call is kept in `latencies_ms` (a measurement, like DynaFlowPlanner's).
"""

from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import Go1Config
from dynaflow_drake.systems.command_source import COMMAND_SIZE


class ExpertPolicy(LeafSystem):
    """Inputs `state_estimated` (37), `command` (4: gait id, v_x, v_y, omega_z). Output `action` (12), no feedthrough."""

    def __init__(self, expert, cfg: Go1Config, seed: int = 0, compile: bool = True):
        super().__init__()
        carry = expert.init_carry(jax.random.PRNGKey(seed), 1)
        self._keys = sorted(carry)
        self._sizes = [int(np.size(carry[k])) for k in self._keys]
        self._shapes = {k: np.shape(carry[k]) for k in self._keys}

        def act(flat, x, command, gait):
            c, u = expert.act(self._unflatten(flat, jnp), x[None], command[None], gait[None])
            return jnp.concatenate([jnp.ravel(c[k]).astype(jnp.float32) for k in self._keys]), jnp.clip(u[0], -1.0, 1.0)

        self._act = jax.jit(act)
        self.latencies_ms: list[float] = []
        flat0 = np.concatenate([np.ravel(np.asarray(carry[k], dtype=float)) for k in self._keys])
        if compile:
            self._act(flat0, np.zeros(S.STATE_DIM), np.zeros(3), np.int32(0))  # compile now, not on the first tick
        self._carry = self.DeclareDiscreteState(flat0)
        self._action = self.DeclareDiscreteState(S.ACTION_DIM)
        self._state_in = self.DeclareVectorInputPort("state_estimated", S.STATE_DIM)
        self._command_in = self.DeclareVectorInputPort("command", COMMAND_SIZE)
        self.DeclarePeriodicUnrestrictedUpdateEvent(cfg.control_dt, 0.0, self._update)
        self.DeclareVectorOutputPort("action", S.ACTION_DIM, self._calc_action,
                                     prerequisites_of_calc={self.discrete_state_ticket(self._action)})

    def _unflatten(self, flat, xp) -> dict:
        out, i = {}, 0
        for k, n in zip(self._keys, self._sizes):
            out[k] = xp.reshape(flat[i:i + n], self._shapes[k])
            i += n
        return out

    def _update(self, context, state) -> None:
        x = np.asarray(self._state_in.Eval(context), dtype=np.float32)
        command = np.asarray(self._command_in.Eval(context), dtype=float)
        flat = context.get_discrete_state(self._carry).get_value()
        t0 = time.perf_counter()
        carry, u = self._act(flat.astype(np.float32), x, command[1:].astype(np.float32), np.int32(round(command[0])))
        carry, u = np.asarray(carry, dtype=float), np.asarray(u, dtype=float)
        self.latencies_ms.append(1e3 * (time.perf_counter() - t0))
        state.get_mutable_discrete_state(self._carry).SetFromVector(carry)
        state.get_mutable_discrete_state(self._action).SetFromVector(u)

    def _calc_action(self, context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._action).get_value())
