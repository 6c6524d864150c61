"""The start and stop phases on the emulated Go1's physics, and the link's shared memory (no sockets, no clock)."""

import numpy as np
import pytest

from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.hardware.emulator import EmulatedGo1
from dynaflow_drake.hardware.mailbox import Mailbox, Record
from dynaflow_drake.hardware.safety import Desired, Measured, Phase, SafetyLayer
from dynaflow_drake.hardware.timing import LoopTimer
from dynaflow_drake.hardware.udp import to_low_cmd


def test_default_phases_never_sag_below_the_failure_height_and_sit_down_smoothly(cfg):
    """Lockstep at 500 Hz, each command computed from the state one step old (as over the wire), zero actions:
    from the keyframe the base stays above fail_height_tracking while standing up, holding and ramping into the walk."""
    hw = Go1Hardware()
    layer, robot, dt = SafetyLayer(hw, cfg), EmulatedGo1(cfg), hw.period
    t_sit = hw.stand_up.duration + hw.hold.duration + hw.walk.ramp_seconds + 0.5
    heights: dict[Phase, list[float]] = {}
    state = robot.low_state()
    for k in range(round((t_sit + hw.sit_down.duration + 0.2) / dt)):
        t = k * dt
        if t >= t_sit:
            layer.sit_down(t)
        cmd, rep = layer.step(t, Measured(t, state.q[:12].copy(), state.dq[:12].copy(), state.tau_est[:12].copy()),
                              Desired(t, np.zeros(12)), False)
        state = robot.low_state()
        robot.apply(to_low_cmd(cmd))
        robot.step()
        heights.setdefault(rep.phase, []).append(float(robot.state[2]))
    assert list(heights) == [Phase.STAND_UP, Phase.HOLD, Phase.WALK, Phase.SIT_DOWN]
    assert min(min(heights[p]) for p in (Phase.STAND_UP, Phase.HOLD, Phase.WALK)) > cfg.fail_height_tracking
    sitting = heights[Phase.SIT_DOWN]
    assert max(sitting) <= sitting[0] + 0.005 and sitting[-1] < cfg.fail_height_push  # down, without a jolt upwards first
    np.testing.assert_allclose(robot.state[7:19], hw.sit_down.pose, atol=0.15)


def test_record_rejects_torn_and_unwritten_values():
    mb = Mailbox(ring=4, status_size=3)
    rec = mb.status
    assert rec.read() is None  # never written
    rec.write([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(rec.read(), [1.0, 2.0, 3.0])
    rec._data[1] = 9.0  # a copy torn between the writer's stores: values changed, CRC not
    assert rec.read() is None
    rec.write([4.0, 5.0, 6.0])
    rec._head[0] += 1  # odd sequence: a write in progress
    assert rec.read() is None
    assert Record.nbytes(3) == 8 * 5


def test_state_ring_hands_over_in_order_and_counts_what_it_overwrote():
    writer = Mailbox(ring=4, status_size=1)
    reader = Mailbox(writer.ring, writer.status_size, writer.raw)  # the other process's view of the same memory
    for n in range(3):
        writer.put_state(float(n), np.full(50, n))
    assert [t for t, _ in reader.take_states()] == [0.0, 1.0, 2.0] and reader.take_states() == []
    for n in range(3, 13):  # 10 more into 4 slots: 6 lost
        writer.put_state(float(n), np.full(50, n))
    got = reader.take_states()
    assert [t for t, _ in got] == [9.0, 10.0, 11.0, 12.0] and reader.lost == 6
    np.testing.assert_array_equal(got[-1][1], np.full(50, 12.0))


def test_loop_timer_puts_each_gap_down_to_the_side_that_paused():
    timer = LoopTimer(0.002, 0.004, 0.010)
    t = 0.0
    for _ in range(10):  # regular cycles, one packet each
        timer.cycle(t, t)
        timer.packet(t + 0.0005)
        t += 0.002
    timer.cycle(t, t)  # the peer goes quiet for 12 ms while we keep cycling
    for _ in range(6):
        t += 0.002
        timer.cycle(t, t)
    timer.packet(t + 0.0005)
    t += 0.015  # then we stop for 15 ms (a missed deadline)
    timer.cycle(t, t - 0.013)
    timer.packet(t + 0.0005)
    s = timer.summary()
    assert s["packet_gaps_over_4ms"] == {"link": 1, "robot": 1} and s["packet_gaps_over_10ms"] == {"link": 1, "robot": 1}
    assert s["missed_deadlines"] == 1 and s["period_ms"]["max"] == pytest.approx(15.0, abs=0.01)
    assert s["jitter_ms"]["p50"] == pytest.approx(0.0, abs=0.006) and s["lateness_ms"]["max"] == pytest.approx(13.0, abs=0.01)
