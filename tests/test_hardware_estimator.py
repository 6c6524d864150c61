"""The hardware state estimator against the emulated Go1's ground truth."""

import mujoco
import numpy as np
import pytest

from dynaflow_drake.hardware import codec
from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.hardware.emulator import EmulatedGo1
from dynaflow_drake.hardware.estimator import KinematicEstimator, LegKinematics, external_state, rotation
from dynaflow_drake.hardware.udp import low_state_vector
from dynaflow_drake.physics.model import FOOT_GEOMS, load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.low_level import LOW_STATE

HW = Go1Hardware()
DT = HW.period


def servo(cfg, u) -> codec.LowCmd:
    cmd = codec.LowCmd()
    j = slice(0, 12)
    cmd.q[j], cmd.dq[j], cmd.kp[j], cmd.kd[j] = cfg.action_to_target(u), 0.0, cfg.kp, cfg.kd
    return cmd


def trot_like(t):
    """Diagonal pairs lift in turn at 2 Hz: the base sways and rocks, feet leave the ground."""
    u = np.zeros(12)
    ph = np.sin(2 * np.pi * 2.0 * t)
    u[[1, 10]], u[[2, 11]] = 0.4 * max(ph, 0), -0.6 * max(ph, 0)
    u[[4, 7]], u[[5, 8]] = 0.4 * max(-ph, 0), -0.6 * max(-ph, 0)
    return u


@pytest.fixture(scope="module")
def trot_run(cfg):
    """(true states, estimates, contacts) of 3 s of trot_like motion, sampled at 500 Hz."""
    robot, est = EmulatedGo1(cfg, DT), KinematicEstimator(HW, cfg)
    truth, estimates, contacts, x = [], [], [], None
    for k in range(round(3.0 / DT)):
        robot.apply(servo(cfg, trot_like(k * DT)))
        robot.step()
        low = low_state_vector(codec.decode_low_state(codec.encode_low_state(robot.low_state())), HW)  # through the wire format
        x = est.initial(low) if x is None else est.update(x, low, DT)
        truth.append(robot.state)
        estimates.append(x)
        contacts.append(est.contacts(low))
    return np.array(truth), np.array(estimates), np.array(contacts)


def test_leg_kinematics_match_mujoco_at_any_trunk_pose(cfg):
    legs = LegKinematics(cfg)
    m = load_model(cfg)
    d = mujoco.MjData(m)
    rng = np.random.default_rng(0)
    sites = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, n) for n in FOOT_GEOMS]
    for _ in range(5):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        q = np.asarray(cfg.nominal_pose) + rng.uniform(-0.3, 0.3, 12)
        d.qpos[:] = np.concatenate([rng.normal(size=3), quat, q])
        mujoco.mj_kinematics(m, d)
        p, jac = legs(q)
        np.testing.assert_allclose(d.qpos[:3] + p @ rotation(quat).T, d.site_xpos[sites], atol=1e-12)
        eps = 1e-6
        for j in range(12):
            dq = np.zeros(12)
            dq[j] = eps
            fd = (legs(q + dq)[0] - legs(q - dq)[0]) / (2 * eps)
            np.testing.assert_allclose(jac[:, :, j], fd, atol=1e-7)
    # Each foot depends only on its own leg's three joints.
    p, jac = legs(np.asarray(cfg.nominal_pose))
    for leg in range(4):
        others = np.delete(np.arange(12), np.arange(3 * leg, 3 * leg + 3))
        assert np.all(jac[leg][:, others] == 0.0)


def test_orientation_and_joints_are_the_measurements(trot_run):
    truth, est, _ = trot_run
    np.testing.assert_allclose(est[:, S.BASE_QUAT], truth[:, S.BASE_QUAT], atol=1e-6)  # float32 on the wire
    np.testing.assert_allclose(est[:, S.JOINT_POS], truth[:, S.JOINT_POS], atol=1e-6)
    np.testing.assert_allclose(est[:, S.BASE_ANGVEL], truth[:, S.BASE_ANGVEL], atol=1e-5)
    np.testing.assert_allclose(est[:, S.JOINT_VEL], truth[:, S.JOINT_VEL], atol=1e-5)


def test_height_and_velocity_track_the_truth_while_feet_lift(trot_run):
    truth, est, contacts = trot_run
    settle = round(0.5 / DT)
    truth, est, contacts = truth[settle:], est[settle:], contacts[settle:]
    assert (~contacts).any(axis=1).mean() > 0.3  # feet really were in the air a good part of the time
    assert np.abs(est[:, 2] - truth[:, 2]).max() < 0.01
    v_true, v_est = S.body_linear_velocity(truth), S.body_linear_velocity(est)
    rms_true = np.sqrt(np.mean(v_true**2, axis=0))
    rms_err = np.sqrt(np.mean((v_est - v_true) ** 2, axis=0))
    assert np.all(rms_err < 0.05)
    assert np.all(rms_err < 0.5 * rms_true)  # much better than "not moving"
    # Dead-reckoned x, y drift little over 2.5 s of rocking in place.
    assert np.abs((est[-1, :2] - est[0, :2]) - (truth[-1, :2] - truth[0, :2])).max() < 0.05


def test_contacts_follow_the_foot_force_threshold(cfg):
    est = KinematicEstimator(HW, cfg)
    low = np.zeros(50)
    low[LOW_STATE["foot_force"]] = [HW.contact_threshold + 1, HW.contact_threshold - 1, 300.0, 0.0]
    np.testing.assert_array_equal(est.contacts(low), [True, False, True, False])


def test_external_base_state_is_used_as_given(cfg):
    rng = np.random.default_rng(1)
    low = rng.normal(size=50)
    base = np.concatenate([[0.1, -0.2, 0.3], [2.0, 0.0, 0.0, 0.0], [0.5, 0.0, -0.1], [0.0, 0.2, 0.0]])
    x = external_state(base, low)
    np.testing.assert_array_equal(x[0:3], base[0:3])
    np.testing.assert_array_equal(x[S.BASE_QUAT], [1.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(x[S.BASE_LINVEL], base[7:10])
    np.testing.assert_array_equal(x[S.BASE_ANGVEL], base[10:13])
    np.testing.assert_array_equal(x[S.JOINT_POS], low[LOW_STATE["q"]])
    np.testing.assert_array_equal(x[S.JOINT_VEL], low[LOW_STATE["dq"]])
    for bad in (np.where(np.arange(13) == 4, np.nan, base), np.concatenate([base[:3], np.zeros(4), base[7:]]), base[:12]):
        with pytest.raises(ValueError, match="base_state"):
            external_state(bad, low)
