"""State estimation for the Go1 hardware: the 37-d state x = qpos || qvel from LowState.

Input is the 50-d `low_state` vector (layout dynaflow_drake.robot.low_level.LOW_STATE,
foot forces in newtons). Joints come straight from the motors; the base comes either from
- "kinematic": orientation = IMU quaternion, angular velocity = gyroscope (body frame);
  contacts = foot force above `contact_threshold`; base velocity = a complementary filter
  that integrates the IMU's specific force plus gravity and pulls toward the stance-leg
  kinematic velocity v_b = -(J_i(q) dq + w x p_i) (feet in contact do not move), with weight
  `kinematic_velocity_weight` per sample; height = foot radius minus the mean world-z offset
  of the stance feet below the trunk; x, y = integrated velocity (dead reckoning);
- "external": a 13-d base state [position (3, world), quaternion wxyz (4), linear velocity
  (3, world), angular velocity (3, body)] from motion capture, in the 37-d state's order.
Foot positions p_i and Jacobians J_i come from MuJoCo kinematics on a scratch MjData with
the trunk at the origin, so they follow the project's Go1 model exactly.
"""

from __future__ import annotations

import mujoco
import numpy as np

from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.physics.model import FOOT_GEOMS, foot_geom_ids, load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import GO1, Go1Config
from dynaflow_drake.robot.low_level import LOW_STATE

BASE_STATE_DIM = 13


def rotation(quat: np.ndarray) -> np.ndarray:
    """World-from-body rotation matrix of a unit quaternion (w, x, y, z)."""
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat / np.linalg.norm(quat))
    return mat.reshape(3, 3)


class LegKinematics:
    """Foot positions and Jacobians in the trunk frame, from the Go1 MuJoCo model."""

    def __init__(self, cfg: Go1Config = GO1):
        self._m = load_model(cfg)
        self._d = mujoco.MjData(self._m)
        self._sites = [mujoco.mj_name2id(self._m, mujoco.mjtObj.mjOBJ_SITE, name) for name in FOOT_GEOMS]
        if min(self._sites) < 0:
            raise KeyError(f"model lacks foot sites {FOOT_GEOMS}")
        self.foot_radius = float(self._m.geom_size[foot_geom_ids(self._m)[0], 0])
        self.gravity = self._m.opt.gravity.copy()
        self._jac = np.zeros((3, self._m.nv))

    def __call__(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p (4, 3), J (4, 3, 12)): foot centres relative to the trunk and d p / d q, trunk frame."""
        d = self._d
        d.qpos[:7] = (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
        d.qpos[7:] = q
        mujoco.mj_kinematics(self._m, d)
        mujoco.mj_comPos(self._m, d)
        p = np.empty((4, 3))
        jac = np.empty((4, 3, S.NU))
        for i, site in enumerate(self._sites):
            p[i] = d.site_xpos[site]
            mujoco.mj_jacSite(self._m, d, self._jac, None, site)
            jac[i] = self._jac[:, 6:]
        return p, jac


class KinematicEstimator:
    """IMU orientation + stance-leg kinematics, as described in the module docstring."""

    def __init__(self, hw: Go1Hardware, cfg: Go1Config = GO1):
        self.hw = hw
        self.legs = LegKinematics(cfg)

    def contacts(self, low_state: np.ndarray) -> np.ndarray:
        """Feet in contact (4 bools, FR, FL, RR, RL)."""
        return low_state[LOW_STATE["foot_force"]] > self.hw.contact_threshold

    def initial(self, low_state: np.ndarray) -> np.ndarray:
        """First estimate: x = y = 0, height from the stance feet (the lowest foot if none), velocity from kinematics."""
        x = self._joints_and_attitude(low_state)
        R, p, v_kin, stance = self._legs(x, low_state)
        down = -(p @ R.T)[:, 2]
        x[2] = self.legs.foot_radius + (down[stance].mean() if stance.any() else down.max())
        x[S.BASE_LINVEL] = v_kin if stance.any() else 0.0
        return x

    def update(self, x_prev: np.ndarray, low_state: np.ndarray, dt: float) -> np.ndarray:
        """The estimate after one more LowState sample, dt seconds after the previous one."""
        x = self._joints_and_attitude(low_state)
        R, p, v_kin, stance = self._legs(x, low_state)
        accel_world = R @ low_state[LOW_STATE["accel"]] + self.legs.gravity
        v = x_prev[S.BASE_LINVEL] + accel_world * dt
        if stance.any():
            v = v + self.hw.kinematic_velocity_weight * (v_kin - v)
        x[S.BASE_LINVEL] = v
        x[0:3] = x_prev[0:3] + v * dt
        if stance.any():
            x[2] = self.legs.foot_radius - (p[stance] @ R.T)[:, 2].mean()
        return x

    def _joints_and_attitude(self, low_state: np.ndarray) -> np.ndarray:
        x = np.zeros(S.STATE_DIM)
        quat = low_state[LOW_STATE["quat"]]
        x[S.BASE_QUAT] = quat / np.linalg.norm(quat)
        x[S.JOINT_POS] = low_state[LOW_STATE["q"]]
        x[S.BASE_ANGVEL] = low_state[LOW_STATE["gyro"]]
        x[S.JOINT_VEL] = low_state[LOW_STATE["dq"]]
        return x

    def _legs(self, x: np.ndarray, low_state: np.ndarray):
        R = rotation(x[S.BASE_QUAT])
        p, jac = self.legs(x[S.JOINT_POS])
        stance = self.contacts(low_state)
        wx, wy, wz = x[S.BASE_ANGVEL]
        omega_cross = np.array([[0.0, -wz, wy], [wz, 0.0, -wx], [-wy, wx, 0.0]])
        v_body = -(jac @ x[S.JOINT_VEL] + p @ omega_cross.T)  # (4, 3) base velocity seen from each foot
        v_kin = R @ v_body[stance].mean(axis=0) if stance.any() else np.zeros(3)
        return R, p, v_kin, stance


def external_state(base_state: np.ndarray, low_state: np.ndarray) -> np.ndarray:
    """The 37-d state from a motion-capture base state (13, see module docstring) and the motors."""
    base_state = np.asarray(base_state, dtype=float)
    if base_state.shape != (BASE_STATE_DIM,) or not np.all(np.isfinite(base_state)) or not np.any(base_state[3:7]):
        raise ValueError(f"base_state: expected 13 finite values with a non-zero quaternion, got {base_state.tolist()}")
    x = np.zeros(S.STATE_DIM)
    x[0:3] = base_state[0:3]
    x[S.BASE_QUAT] = base_state[3:7] / np.linalg.norm(base_state[3:7])
    x[S.BASE_LINVEL] = base_state[7:10]
    x[S.BASE_ANGVEL] = base_state[10:13]
    x[S.JOINT_POS] = low_state[LOW_STATE["q"]]
    x[S.JOINT_VEL] = low_state[LOW_STATE["dq"]]
    return x
