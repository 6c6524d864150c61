"""The safety layer (pure, simulated clock) and the Go1Hardware config."""

import dataclasses
import typing

import numpy as np
import pytest
from pydrake.common.yaml import yaml_load_typed

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.hardware import codec
from dynaflow_drake.hardware.config import GainPhase, Go1Hardware, SitDownPhase, WalkPhase
from dynaflow_drake.hardware.safety import Desired, Fault, Measured, Phase, SafetyLayer
from dynaflow_drake.hardware.udp import to_low_cmd

HW = Go1Hardware(stand_up=GainPhase(0.1, 80.0, 2.0), hold=GainPhase(0.05, 60.0, 1.5), walk=WalkPhase(0.1),
                 sit_down=SitDownPhase(0.2, 70.0, 3.0))
DT = HW.period


def measured(cfg, t, q=None, dq=None, tau=None):
    z = np.zeros(12)
    return Measured(t, np.asarray(cfg.nominal_pose) if q is None else q, z if dq is None else dq, z if tau is None else tau)


def run(layer, cfg, t_end, action=np.zeros(12), state_until=np.inf, t0=0.0, follow=False, **kw):
    """Cycles every DT from t0, a state arriving a quarter cycle before each until state_until; [(t, cmd, report)].
    follow: the measured joints are the last command's targets (a robot that tracks perfectly)."""
    out, last = [], None
    for k in range(round((t_end - t0) / DT)):
        t = t0 + k * DT
        if t <= state_until:
            if follow and out and not out[-1][1].is_damping:
                kw["q"] = out[-1][1].q
            last = measured(cfg, t - DT / 4, **kw)
        cmd, rep = layer.step(t, last, Desired(t, action) if action is not None else None, False)
        out.append((t, cmd, rep))
    return out


def test_waits_in_damping_until_the_first_state(cfg):
    layer = SafetyLayer(HW, cfg)
    cmd, rep = layer.step(0.0, None, Desired(0.0, np.zeros(12)), False)
    assert cmd.is_damping and rep.phase == Phase.WAITING and rep.faults == Fault.NONE
    np.testing.assert_array_equal(cmd.kd, HW.damping_kd)


def test_stands_up_holds_then_ramps_to_the_planner(cfg):
    layer = SafetyLayer(HW, cfg)
    q_meas = np.asarray(cfg.nominal_pose) + 0.05
    stand = np.asarray(cfg.nominal_pose)
    u = np.full(12, 0.1)
    target = cfg.action_to_target(u)
    log = run(layer, cfg, 0.4, action=u, q=q_meas)
    phases = [rep.phase for _, _, rep in log]
    assert phases == sorted(phases) and set(phases) == {Phase.STAND_UP, Phase.HOLD, Phase.WALK}
    su, hold, walk = HW.stand_up, HW.hold, HW.walk
    for t, cmd, rep in log:
        assert rep.faults == Fault.NONE
        if t < su.duration:  # from the measured pose to the stand pose, smoothly, with the stand-up gains
            s = (t / su.duration) ** 2 * (3 - 2 * t / su.duration)
            expected, kp, kd = q_meas + s * (stand - q_meas), su.kp, su.kd
        elif t < su.duration + hold.duration:
            expected, kp, kd = stand, hold.kp, hold.kd
        else:  # targets and gains blend to the planner's and Go1Config's
            a = min(1.0, (t - su.duration - hold.duration) / walk.ramp_seconds)
            expected, kp, kd = stand + a * (target - stand), hold.kp + a * (cfg.kp - hold.kp), hold.kd + a * (cfg.kd - hold.kd)
        np.testing.assert_allclose(cmd.q, expected, atol=1e-12)
        np.testing.assert_allclose(cmd.kp, kp, atol=1e-12)
        np.testing.assert_allclose(cmd.kd, kd, atol=1e-12)
    assert layer.phase_starts() == pytest.approx({"stand_up": 0.0, "hold": su.duration, "walk": su.duration + hold.duration})


def test_sit_down_blends_to_the_pose_and_faults_still_give_damping(cfg):
    layer = SafetyLayer(HW, cfg)
    u = np.full(12, 0.1)
    last = run(layer, cfg, 0.4, action=u, follow=True)[-1][1].q
    assert layer.sitting_done(0.4)  # nothing requested: nothing to wait for
    layer.sit_down(0.4)
    log = run(layer, cfg, 0.7, action=np.full(12, np.nan), t0=0.4, follow=True, q=last)  # the planner is ignored now
    sit = HW.sit_down
    for t, cmd, rep in log:  # targets and gains blend from the walk's to the sit-down's
        s = min(1.0, (t - 0.4) / sit.duration)
        s = s * s * (3 - 2 * s)
        np.testing.assert_allclose(cmd.q, last + s * (np.asarray(sit.pose) - last), atol=1e-9)
        np.testing.assert_allclose(cmd.kp, cfg.kp + s * (sit.kp - cfg.kp), atol=1e-9)
        assert rep.phase == Phase.SIT_DOWN and rep.faults == Fault.NONE
        assert layer.sitting_done(t) == (t - 0.4 >= sit.duration)
    cmd, rep = layer.step(0.7 + HW.watchdog_gap_s + DT, measured(cfg, 0.7), None, False)
    assert cmd.is_damping and rep.faults == Fault.STALE_STATE and layer.sitting_done(0.71)


def test_stale_state_gives_damping_within_one_cycle_after_the_gap(cfg):
    layer = SafetyLayer(HW, cfg)
    log = run(layer, cfg, 0.4, state_until=0.3)
    t_last = 0.3 - DT / 4  # arrival of the last state
    first = next(t for t, cmd, _ in log if cmd.is_damping)
    assert t_last + HW.watchdog_gap_s < first <= t_last + HW.watchdog_gap_s + DT
    assert all(not cmd.is_damping for t, cmd, _ in log if t < first)
    assert all(rep.faults & Fault.STALE_STATE for t, _, rep in log if t >= first)
    # Latched: fresh states afterwards do not bring the servo back.
    cmd, rep = layer.step(0.5, measured(cfg, 0.5), Desired(0.5, np.zeros(12)), False)
    assert cmd.is_damping and rep.phase == Phase.DAMPING


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf, 1.5, "short"])
def test_invalid_action_is_replaced_by_damping_counted_not_latched(cfg, bad):
    layer = SafetyLayer(HW, cfg)
    run(layer, cfg, 0.4)  # reach RUN
    u = np.zeros(11) if bad == "short" else np.where(np.arange(12) == 3, bad, 0.0)
    cmd, rep = layer.step(0.4, measured(cfg, 0.4), Desired(0.4, u), False)
    assert cmd.is_damping and rep.faults == Fault.INVALID_COMMAND and rep.invalid_commands == 1
    cmd, rep = layer.step(0.402, measured(cfg, 0.402), Desired(0.402, np.zeros(12)), False)
    assert not cmd.is_damping and rep.phase == Phase.WALK and rep.invalid_commands == 1


def test_estop_stale_command_and_overspeed_latch(cfg):
    layer = SafetyLayer(HW, cfg)
    run(layer, cfg, 0.4)
    cmd, rep = layer.step(0.4, measured(cfg, 0.4), Desired(0.4, np.zeros(12)), True)
    assert cmd.is_damping and rep.faults == Fault.ESTOP
    assert layer.step(0.402, measured(cfg, 0.402), Desired(0.402, np.zeros(12)), False)[0].is_damping

    layer = SafetyLayer(HW, cfg)
    run(layer, cfg, 0.4)
    t = 0.4 + HW.command_timeout_s + DT
    cmd, rep = layer.step(t, measured(cfg, t), Desired(0.398, np.zeros(12)), False)
    assert cmd.is_damping and rep.faults == Fault.STALE_COMMAND

    layer = SafetyLayer(HW, cfg)
    run(layer, cfg, 0.4)
    dq = np.zeros(12)
    dq[5] = HW.velocity_limit[5] * 1.01
    cmd, rep = layer.step(0.4, measured(cfg, 0.4, dq=dq), Desired(0.4, np.zeros(12)), False)
    assert cmd.is_damping and rep.faults == Fault.OVERSPEED


def test_power_protect_trips_after_consecutive_cycles_only(cfg):
    layer = SafetyLayer(HW, cfg)
    run(layer, cfg, 0.4)
    per_joint = HW.power_limit_w / 12 * 1.1
    dq, tau = np.full(12, 10.0), np.full(12, per_joint / 10.0)
    t = 0.4
    for _ in range(HW.power_trip_cycles - 1):  # one short of tripping, then a calm cycle resets the count
        t += DT
        assert not layer.step(t, measured(cfg, t, dq=dq, tau=tau), Desired(t, np.zeros(12)), False)[0].is_damping
    t += DT
    assert not layer.step(t, measured(cfg, t), Desired(t, np.zeros(12)), False)[0].is_damping
    for k in range(HW.power_trip_cycles):
        t += DT
        cmd, rep = layer.step(t, measured(cfg, t, dq=dq, tau=tau), Desired(t, np.zeros(12)), False)
        assert cmd.is_damping == (k == HW.power_trip_cycles - 1)
    assert rep.faults == Fault.POWER and rep.power_w > HW.power_limit_w


def test_random_inputs_give_damping_or_a_safe_encodable_command(cfg):
    """Whatever the planner and the sensors say, what leaves is damping or within every limit."""
    rng = np.random.default_rng(0)
    hw = dataclasses.replace(HW, stand_up=GainPhase(0.0), hold=GainPhase(0.0), walk=WalkPhase(DT), velocity_limit=[1e9] * 12,
                             power_limit_w=1e12)
    layer = SafetyLayer(hw, cfg)
    n_damping = n_bounded = 0
    for k in range(3000):
        t = k * DT
        q = rng.uniform(-4, 4, 12)
        dq = rng.normal(0, 20, 12)
        u = rng.uniform(-1, 1, 12)
        if rng.random() < 0.1:
            u[rng.integers(12)] = rng.choice([np.nan, np.inf, -1e30, 1.01])
        cmd, rep = layer.step(t, Measured(t, q, dq, np.zeros(12)), Desired(t, u), False)
        codec.encode_low_cmd(to_low_cmd(cmd))  # never raises
        if cmd.is_damping:
            n_damping += 1
            assert rep.faults == Fault.INVALID_COMMAND
            continue
        assert np.all(np.isfinite(cmd.q)) and np.all((cmd.q >= layer.lower) & (cmd.q <= layer.upper))
        assert np.all(layer.lower >= np.asarray(hw.position_lower)) and np.all(layer.lower >= np.asarray(cfg.joint_lower))
        predicted = cmd.kp * (cmd.q - q) + cmd.kd * (cmd.dq - dq) + cmd.tau
        in_range = (cmd.q > layer.lower) & (cmd.q < layer.upper)  # the position limit wins over the torque bound
        assert np.all(np.abs(predicted[in_range]) <= layer.torque_limit[in_range] + 1e-9)
        unbounded = cfg.kp * (np.clip(cfg.action_to_target(u), layer.lower, layer.upper) - q) - cfg.kd * dq
        n_bounded += bool(np.any(np.abs(unbounded) > layer.torque_limit))
    assert 0 < n_damping < 3000 and layer.invalid_commands == n_damping
    assert n_bounded > 1000  # the torque bound was needed, not just satisfied


def test_config_loads_as_a_tagged_union_member_and_validates():
    @dataclasses.dataclass
    class Other:
        x: float = 0.0

    @dataclasses.dataclass
    class Scenario:
        robot: typing.Union[Other, Go1Hardware] = dataclasses.field(default_factory=Other)

    s = yaml_load_typed(schema=Scenario, data="robot: !Go1Hardware {robot_ip: 127.0.0.1, local_port: 9000, velocity_limit: [1,1,1,1,1,1,1,1,1,1,1,1], "
                                              "stand_up: {duration: 2, kp: 50}, walk: {kd: 0.5}}")
    assert isinstance(s.robot, Go1Hardware) and s.robot.robot_ip == "127.0.0.1" and s.robot.local_port == 9000
    assert s.robot.stand_up == GainPhase(2.0, 50.0, GainPhase().kd) and s.robot.walk == WalkPhase(kd=0.5)
    s.robot.validate()
    Go1Hardware().validate()
    for field, value, key in (("robot_ip", "0.0.0.0", "robot.robot_ip"), ("robot_ip", "robot", "robot.robot_ip"),
                              ("local_ip", "eth0", "robot.local_ip"),
                              ("robot_port", 70000, "robot.robot_port"), ("watchdog_gap_s", 0.001, "robot.watchdog_gap_s"),
                              ("position_lower", [0.0] * 11, "robot.position_lower"), ("base_state_source", "vicon", "robot.base_state_source"),
                              ("power_limit_w", float("nan"), "robot.power_limit_w"),
                              ("hold", GainPhase(-1.0), "robot.hold.duration"), ("walk", WalkPhase(kp=-1.0), "robot.walk.kp"),
                              ("sit_down", SitDownPhase(pose=[0.0] * 3), "robot.sit_down.pose"), ("link", "fork", "robot.link"),
                              ("realtime_priority", 100, "robot.realtime_priority")):
        with pytest.raises(UserInputError, match=key):
            dataclasses.replace(Go1Hardware(), **{field: value}).validate()
