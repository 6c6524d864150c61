"""Network faults between the station and the emulator (hardware/fault_proxy.py, benchmark/fault_matrix.py): every case keeps
its rule: no stale or corrupt command reaches the motors, damping within one cycle past the stale-state limit,
a stale-state trip exactly when the states stopped for longer than it, the walk kept through the rest."""

import pytest

from dynaflow_drake.hardware import codec
from dynaflow_drake.benchmark.fault_matrix import CASES, run_case
from dynaflow_drake.hardware.fault_proxy import COMMAND, STATE, Packet, judge
from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.hardware.udp import is_older
from dynaflow_drake.robot.config import REPO_ROOT

# No planner (the walk phase holds the stand pose, u = 0): what is judged is the link, not a checkpoint. A 30 ms
# stale-state limit (the robot's default: 10 ms) so that the shared test machine's own pauses (10-20 ms at a load
# of 7 on its 2 cores) do not trip it; the 50 ms outage must. `dynaflow bench hardware --faults` runs the default.
HOLD = ["controller=!HoldPose {}", "robot.stand_up.duration=0.3", "robot.hold.duration=0.2", "robot.walk.ramp_seconds=0.2",
        "robot.sit_down.duration=0.2", "robot.command_timeout_s=0.5", "robot.watchdog_gap_s=0.03"]


@pytest.mark.parametrize("name", list(CASES))
def test_each_network_fault_keeps_its_rule(name):
    case = run_case(name, seconds=2.5, outage_at=1.2, scenario=REPO_ROOT / "scenarios" / "hardware_trot.yaml", overrides=HOLD)
    print(name, case["proxy"], case["fault_events"], case["link_rejected"], case["emulator"])
    assert all(case["verdict"].values()), case
    trips = [e for e in case["fault_events"] if e[1] == "STALE_STATE"]
    if name == "outage 50 ms":  # tripped by the outage (1.2 s after the first command), damping within 32 ms + 1
        assert trips and case["proxy"]["clear_gaps"] >= 1 and case["proxy"]["damping_after_gap_ms"][0] <= 33.0
    assert case["proxy"]["servo_commands"] > 300  # it walked (the outage: until the outage)


def test_judge_counts_a_servo_command_after_a_gap_as_stale():
    """The rule can fail: a link that kept servoing 30 ms after its last state is caught."""
    hw = Go1Hardware()
    state = codec.encode_low_state(codec.LowState())
    servo = codec.LowCmd()
    servo.kp[:12], servo.q[:12] = 40.0, 0.5
    log = [Packet(0.0, STATE, state, sent=[0.0]), Packet(0.002, COMMAND, codec.encode_low_cmd(servo), sent=[0.002]),
           Packet(0.032, COMMAND, codec.encode_low_cmd(servo), sent=[0.032])]
    seen = judge(log, hw)
    assert seen["stale_servo_commands"] == 1 and seen["worst_servo_state_age_ms"] == 32.0
    assert seen["clear_gaps"] == 1 and seen["damping_after_gap_ms"] == [None]
    damping = codec.encode_low_cmd(codec.LowCmd())  # Kp = 0: what the link sends once it latched
    later = log + [Packet(0.040, COMMAND, damping, sent=[0.040]), Packet(0.041, STATE, state, sent=[0.041]),
                   Packet(0.060, COMMAND, damping, sent=[0.060]), Packet(0.061, STATE, state, sent=[0.061])]
    seen = judge(later, hw)  # the 2nd gap began while damping: no rule on it
    assert seen["clear_gaps"] == 2 and seen["damping_after_gap_ms"] == [40.0]


def test_tick_order_wraps():
    assert is_older(5, 7) and not is_older(7, 5) and not is_older(7, 7)
    assert is_older(2**32 - 2, 3) and not is_older(3, 2**32 - 2)
