"""The Go1 simulated in MuJoCo C as a Drake LeafSystem.

The simulator state lives in Drake discrete state: [x (37) | tau (12) | accel (3) | foot force (4)],
where x = qpos||qvel is the full MuJoCo state (warm start is off, so nothing else carries
over between steps) and the rest are the measurements of the last tick. One periodic
discrete update per control_dt runs cfg.substeps MuJoCo steps of the motor PD law
tau = clip(kp (q* - q) + kd (dq* - dq) + tau_ff). A step on which MuJoCo warns (a NaN or huge
acceleration, position or velocity: physics.instability) makes the state NaN, and it stays NaN: the
runner ends the run as diverged. Every output depends on discrete state only, so the plant has no
direct feedthrough.
"""

from __future__ import annotations

import mujoco
import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dynaflow_drake.physics import instability
from dynaflow_drake.physics.model import body_id, foot_contact_forces, foot_geom_ids, keyframe_state, load_model
from dynaflow_drake.robot import friction_compensation
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import GO1, Go1Config
from dynaflow_drake.robot.low_level import LOW_CMD_SIZE, LOW_STATE_SIZE

_TAU, _ACC, _FOOT = slice(37, 49), slice(49, 52), slice(52, 56)
_TAU_FF = slice(48, 60)  # of the low command
GRAVITY = np.array([0.0, 0.0, -9.81])


def action_to_low_cmd(cfg: Go1Config, u: np.ndarray) -> np.ndarray:
    """The low-level command that executes action u exactly as Φ does."""
    q_target = cfg.action_to_target(np.asarray(u, dtype=float))
    return np.concatenate([q_target, np.zeros(12), np.full(12, cfg.kp), np.full(12, cfg.kd), np.zeros(12)])


def _rotate_to_body(quat: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    conj = quat * np.array([1.0, -1.0, -1.0, -1.0])
    mujoco.mju_rotVecQuat(out, v, conj / np.linalg.norm(conj))
    return out


class MujocoGo1Plant(LeafSystem):
    """Go1 in MuJoCo. Inputs: `action` (12) or `low_cmd` (60), `applied_wrench` (6, world, Drake order
    [torque; force] at the trunk CoM), all optional. Outputs: `state` (37), `low_state` (50).
    `model`: a model to simulate instead of load_model(cfg) (e.g. edited by disturbances.registry.edit_model); its
    actuator gain relative to cfg.kp scales each motor's torque (the motor strength). `compensation`
    (robot.friction_compensation): the feed-forward torque an `action` command carries (a `low_cmd` carries its own)."""

    def __init__(self, cfg: Go1Config = GO1, initial_state: np.ndarray | None = None, model: mujoco.MjModel | None = None,
                 compensation: friction_compensation.Compensation | None = None):
        super().__init__()
        self.cfg = cfg
        self._compensation = compensation
        self._m = load_model(cfg) if model is None else model
        self._strength = self._m.actuator_gainprm[:, 0] / cfg.kp
        self._m.actuator_gainprm[:, 0] = 1.0  # ctrl carries strength (kp q* + kd dq* + tau_ff)
        self._m.actuator_ctrllimited[:] = 0
        self._d = mujoco.MjData(self._m)
        self._trunk = body_id(self._m, "trunk")
        self._feet = foot_geom_ids(self._m)
        x0 = keyframe_state(cfg) if initial_state is None else np.asarray(initial_state, dtype=float)
        S.check_state(x0, "initial_state", batch=False)
        self._xd = self.DeclareDiscreteState(np.concatenate([x0, np.zeros(19)]))
        self.DeclarePeriodicDiscreteUpdateEvent(cfg.control_dt, 0.0, self._update)
        self._action = self.DeclareVectorInputPort("action", S.ACTION_DIM)
        self._low_cmd = self.DeclareVectorInputPort("low_cmd", LOW_CMD_SIZE)
        self._wrench = self.DeclareVectorInputPort("applied_wrench", 6)
        deps = {self.xd_ticket()}
        self.DeclareVectorOutputPort("state", S.STATE_DIM, self._calc_state, prerequisites_of_calc=deps)
        self.DeclareVectorOutputPort("low_state", LOW_STATE_SIZE, self._calc_low_state, prerequisites_of_calc=deps)

    def set_state(self, context, x: np.ndarray) -> None:
        """Overwrite the 37-d state in a context (measurements are zeroed)."""
        S.check_state(x, "x", batch=False)
        context.get_mutable_discrete_state(self._xd).SetFromVector(np.concatenate([x, np.zeros(19)]))

    def _command(self, context, x: np.ndarray) -> np.ndarray:
        has_cmd, has_act = self._low_cmd.HasValue(context), self._action.HasValue(context)
        if has_cmd and has_act:
            raise RuntimeError("MujocoGo1Plant: connect either `action` or `low_cmd`, not both")
        if has_cmd:
            cmd, port = np.asarray(self._low_cmd.Eval(context)), "low_cmd"
        else:
            u = np.asarray(self._action.Eval(context)) if has_act else np.zeros(S.ACTION_DIM)
            cmd, port = action_to_low_cmd(self.cfg, u), "action"
            if self._compensation is not None:
                cmd[_TAU_FF] = friction_compensation.torque(self._compensation, cmd[:12], x[S.JOINT_POS])
        if not np.all(np.isfinite(cmd)):
            raise ValueError(f"MujocoGo1Plant: non-finite value on input port `{port}` at t={context.get_time():.3f}")
        return cmd

    def _update(self, context, discrete_state) -> None:
        m, d = self._m, self._d
        xd = context.get_discrete_state(self._xd).get_value()
        x = xd[: S.STATE_DIM]
        if not np.all(np.isfinite(x)):  # diverged: stays so (the runner ends the run)
            return
        q_t, dq_t, kp, kd, tau = np.split(self._command(context, x), 5)
        d.time = context.get_time()
        d.qpos[:] = x[: S.NQ]
        d.qvel[:] = x[S.NQ :]
        m.actuator_biasprm[:, 1] = -kp * self._strength
        m.actuator_biasprm[:, 2] = -kd * self._strength
        d.ctrl[:] = self._strength * (kp * q_t + kd * dq_t + tau)
        d.xfrc_applied[:] = 0.0
        if self._wrench.HasValue(context):
            w = np.asarray(self._wrench.Eval(context))
            d.xfrc_applied[self._trunk, :3] = w[3:]
            d.xfrc_applied[self._trunk, 3:] = w[:3]
        v_before = d.qvel[:3].copy()
        warnings = instability.step(m, d, self.cfg.substeps)
        accel_world = (d.qvel[:3] - v_before) / self.cfg.control_dt - GRAVITY
        out = np.empty_like(xd)
        out[: S.NQ], out[S.NQ : S.STATE_DIM] = d.qpos, d.qvel
        if warnings:  # MuJoCo reset the simulation to qpos0: the state is lost, not the robot standing again
            out[: S.STATE_DIM] = np.nan
        out[_TAU] = d.actuator_force
        out[_ACC] = _rotate_to_body(d.qpos[3:7], accel_world)
        out[_FOOT] = foot_contact_forces(m, d, self._feet)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(out)

    def _calc_state(self, context, output: BasicVector) -> None:
        output.SetFromVector(context.get_discrete_state(self._xd).get_value()[: S.STATE_DIM])

    def _calc_low_state(self, context, output: BasicVector) -> None:
        xd = context.get_discrete_state(self._xd).get_value()
        output.SetFromVector(np.concatenate([
            xd[S.JOINT_POS], xd[S.JOINT_VEL], xd[_TAU], xd[S.BASE_QUAT], xd[S.BASE_ANGVEL], xd[_ACC], xd[_FOOT],
        ]))
