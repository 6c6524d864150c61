"""The UDP link, the hardware station and the emulator on 127.0.0.1 (random free ports, bounded loops)."""

import json
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest
from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.hardware import codec
from dynaflow_drake.hardware.config import GainPhase, Go1Hardware, SitDownPhase, WalkPhase
from dynaflow_drake.hardware.emulator import EmulatedGo1
from dynaflow_drake.hardware.go1_hardware import STATUS
from dynaflow_drake.hardware.loopback_robot import LOOPBACK, LoopbackRobot
from dynaflow_drake.hardware.safety import Fault, Phase
from dynaflow_drake.hardware.station import hardware_simulator_config, make_hardware_station
from dynaflow_drake.hardware.udp import Go1Link
from dynaflow_drake.physics.model import keyframe_state
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import REPO_ROOT

QUICK_START = {"stand_up": GainPhase(0.0), "hold": GainPhase(0.0)}  # straight to the walk phase


def fake_robot(cfg) -> LoopbackRobot:
    """A loopback robot answering with the emulator's standing LowState."""
    return LoopbackRobot(codec.encode_low_state(EmulatedGo1(cfg).low_state()), poll_s=0.05)


def wait_for(predicate, timeout=5.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise TimeoutError
        time.sleep(0.005)


def test_link_binds_only_the_configured_address_and_ignores_other_senders(cfg):
    with fake_robot(cfg) as robot:
        link = Go1Link(robot.hw(), cfg)
        link.open()
        try:
            assert link.local_address[0] == LOOPBACK  # "auto": the address routed to the robot, not 0.0.0.0
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as intruder:  # a valid packet, wrong source port
                intruder.bind((LOOPBACK, 0))
                for _ in range(20):
                    intruder.sendto(robot.state_packet, link.local_address)
            time.sleep(0.05)
            link.cycle(time.monotonic())
            assert link.counters["rejected_source"] == 20 and link.counters["accepted"] == 0
            assert link.take_states() == []
            # The command that cycle sent makes the robot answer from its own address: that one counts.
            wait_for(lambda: (link.drain(time.monotonic()), link.counters["accepted"])[1] == 1)
        finally:
            link.close()
        explicit = Go1Link(robot.hw(local_ip=LOOPBACK), cfg)
        explicit.open()
        assert explicit.local_address[0] == LOOPBACK
        explicit.close()
    with pytest.raises(UserInputError, match="robot.local_ip"):
        Go1Link(Go1Hardware(local_ip="192.0.2.1", local_port=0)).open()  # TEST-NET address: not on this host


def test_socket_fuzz_forwards_nothing_and_the_link_keeps_running(cfg):
    rng = np.random.default_rng(0)
    with fake_robot(cfg) as robot:
        link = Go1Link(robot.hw(), cfg)
        link.start()
        try:
            valid = robot.state_packet
            sent = 0
            for i in range(1200):
                kind = i % 3
                if kind == 0:
                    data = rng.bytes(int(rng.integers(0, 1400)))
                elif kind == 1:
                    data = valid[: int(rng.integers(0, len(valid)))]
                else:
                    bad = bytearray(valid)
                    for pos in rng.integers(0, 800, int(rng.integers(1, 5))):
                        bad[pos] ^= int(rng.integers(1, 256))
                    data = bytes(bad)
                robot.sock.sendto(data, link.local_address)  # from the robot's own address: only content can reject it
                sent += 1
                if i % 50 == 49:  # small bursts: the kernel must not drop any, every packet is accounted for
                    wait_for(lambda: sum(v for k, v in link.counters.items() if k.startswith("rejected_")) >= sent)
            rejected = {k: v for k, v in link.counters.items() if k.startswith("rejected_")}
            assert sum(rejected.values()) == sent and link.counters["accepted"] > 0  # only the robot's own replies
            assert link._thread.is_alive()
            accepted_before = link.counters["accepted"]
            # No fuzz packet reached the estimator or the safety layer: every queued state is the robot's reply.
            states = link.take_states()
            assert len(states) == min(accepted_before, link._states.maxlen)
            reply = np.asarray(codec.decode_low_state(valid).q[:12])
            assert all(np.array_equal(low[:12], reply) for _, low in states)
        finally:
            link.close()


def test_stale_state_sends_damping_on_the_next_cycle_over_the_wire(cfg):
    """Deterministic clock: cycles every 2 ms; the robot stops answering; the first cycle past the gap sends damping."""
    with fake_robot(cfg) as robot:
        hw = robot.hw(**QUICK_START, walk=WalkPhase(0.01))
        # a clock of the link's own, so each state is timed by the test's `now` alone: with the real clock the
        # link subtracts the datagram's real wait in the socket, which a loaded machine makes milliseconds long
        link = Go1Link(hw, cfg, clock=time.perf_counter)
        link.open()
        try:
            t = 100.0
            for k in range(20):  # servo, each reply taken half a cycle after the command that caused it
                accepted = link.counters["accepted"]
                link.cycle(t + k * hw.period)
                wait_for(lambda: (link.drain(t + (k + 0.5) * hw.period), link.counters["accepted"])[1] > accepted)
            last_arrival = link.take_states()[-1][0]
            robot.replying.clear()
            sent_at = []
            for k in range(20, 40):
                now = t + k * hw.period
                n = len(robot.received)
                link.cycle(now)
                wait_for(lambda: len(robot.received) > n)
                sent_at.append(now)
            cmds = robot.commands()[-20:]
            damping = [c.kp[0] == 0.0 and c.q[0] == codec.POS_STOP_F for c in cmds]
            first = sent_at[damping.index(True)]
            assert last_arrival + hw.watchdog_gap_s < first <= last_arrival + hw.watchdog_gap_s + hw.period
            assert all(damping[damping.index(True):]) and not any(damping[: damping.index(True)])
            assert link.last_report.faults & Fault.STALE_STATE
        finally:
            link.close()


class _Forward(LeafSystem):
    """A feedthrough system with default prerequisites (all sources), as a planner might be."""

    def __init__(self):
        super().__init__()
        self.DeclareVectorInputPort("x", S.STATE_DIM)
        self.DeclareVectorOutputPort("u", S.ACTION_DIM, lambda ctx, out: out.SetFromVector(np.zeros(S.ACTION_DIM)))


def test_station_ports_and_no_false_algebraic_loop(cfg):
    station = make_hardware_station(Go1Hardware(robot_ip=LOOPBACK, local_ip=LOOPBACK, local_port=0), cfg)
    names_in = {station.get_input_port(i).get_name() for i in range(station.num_input_ports())}
    names_out = {station.get_output_port(i).get_name(): station.get_output_port(i).size() for i in range(station.num_output_ports())}
    assert names_in == {"action", "estop"}
    assert names_out == {"state_estimated": 37, "low_state": 50, "hardware_status": len(STATUS)}
    b = DiagramBuilder()
    b.AddSystem(station)
    planner = b.AddSystem(_Forward())
    b.Connect(station.GetOutputPort("state_estimated"), planner.get_input_port())
    b.Connect(planner.get_output_port(), station.GetInputPort("action"))
    b.Build()  # raises "algebraic loop" if any station output depended on its inputs
    external = make_hardware_station(Go1Hardware(robot_ip=LOOPBACK, local_ip=LOOPBACK, local_port=0, base_state_source="external"), cfg)
    assert external.GetInputPort("base_state").size() == 13
    with pytest.raises(UserInputError, match="robot.robot_port"):
        make_hardware_station(Go1Hardware(robot_port=0), cfg)


def _run_station(hw, cfg, seconds, sources):
    """Simulate the station for `seconds` with ConstantVectorSources on the named inputs; (status log, state log)."""
    with make_hardware_station(hw, cfg) as station:
        b = DiagramBuilder()
        b.AddSystem(station)
        for name, value in sources.items():
            b.Connect(b.AddSystem(ConstantVectorSource(value)).get_output_port(), station.GetInputPort(name))
        status = LogVectorOutput(station.GetOutputPort("hardware_status"), b, hw.period)
        states = LogVectorOutput(station.GetOutputPort("state_estimated"), b, hw.period)
        sim = Simulator(b.Build())
        ApplySimulatorConfig(hardware_simulator_config(hw), sim)
        sim.Initialize()
        sim.AdvanceTo(station.interface.link_started_at + seconds)  # `seconds` of the robot's time
        ctx = sim.get_context()
        return status.FindLog(ctx).data().T, states.FindLog(ctx).data().T


def test_nan_action_never_leaves_the_process(cfg):
    with fake_robot(cfg) as robot:
        hw = robot.hw(**QUICK_START, walk=WalkPhase(0.05), watchdog_gap_s=0.25)  # a shared CI box may stall > 10 ms
        action = np.zeros(12)
        action[7] = np.nan
        status, _ = _run_station(hw, cfg, 0.3, {"action": action})
        cmds = robot.commands()
    assert len(cmds) > 10
    for c in cmds:
        for field in (c.q, c.dq, c.tau, c.kp, c.kd):
            assert np.all(np.isfinite(field))
        assert np.all(c.kp == 0.0) and np.all(c.q == codec.POS_STOP_F)  # damping, every single one
    assert status[-1, STATUS["invalid_commands"]] > 10
    assert status[-1, STATUS["faults"]] == Fault.INVALID_COMMAND


def test_station_start_fails_clearly_when_the_robot_does_not_answer(cfg):
    with fake_robot(cfg) as robot:
        robot.replying.clear()
        hw = robot.hw(connect_timeout_s=0.2)
        with make_hardware_station(hw, cfg) as station:
            sim = Simulator(station)
            with pytest.raises(RuntimeError, match="no valid LowState"):
                sim.Initialize()
        cmds = robot.commands()
    assert cmds and all(np.all(c.kp == 0.0) for c in cmds)  # it asked with damping only


def test_station_refuses_to_run_faster_than_real_time(cfg):
    with fake_robot(cfg) as robot:
        hw = robot.hw()
        with make_hardware_station(hw, cfg) as station:
            sim = Simulator(station)  # target_realtime_rate 0: as fast as possible
            with pytest.raises(RuntimeError, match="real time"):
                sim.AdvanceTo(2.0)


def test_estop_input_latches_damping(cfg):
    with fake_robot(cfg) as robot:
        hw = robot.hw(**QUICK_START, walk=WalkPhase(0.05), watchdog_gap_s=0.25)
        status, _ = _run_station(hw, cfg, 0.2, {"action": np.zeros(12), "estop": np.array([1.0])})
        cmds = robot.commands()
    assert status[-1, STATUS["faults"]] == Fault.ESTOP and status[-1, STATUS["phase"]] == Phase.DAMPING
    assert len(cmds) >= 5 and all(np.all(c.kp == 0.0) for c in cmds)


def test_external_base_state_feeds_state_estimated(cfg):
    base = np.array([1.0, 2.0, 0.3, 0.0, 0.0, 0.0, 1.0, 0.5, -0.5, 0.1, 0.0, 0.0, 0.2])
    with fake_robot(cfg) as robot:
        hw = robot.hw(base_state_source="external", watchdog_gap_s=0.25)
        _, X = _run_station(hw, cfg, 0.1, {"action": np.zeros(12), "base_state": base})
        joints = codec.decode_low_state(robot.state_packet).q[:12]
    np.testing.assert_array_equal(X[-1, 0:7], base[0:7])
    np.testing.assert_array_equal(X[-1, 19:25], base[7:13])
    np.testing.assert_array_equal(X[-1, S.JOINT_POS], joints)


def test_emulated_motor_law_sentinels_and_damping_mode(cfg):
    robot = EmulatedGo1(cfg)
    x0 = keyframe_state(cfg)
    cmd = codec.LowCmd()
    j = slice(0, 12)
    cmd.q[j], cmd.dq[j], cmd.kp[j], cmd.kd[j], cmd.tau[j] = x0[S.JOINT_POS] + 0.1, 0.0, 20.0, 0.5, 1.0
    cmd.q[0] = codec.POS_STOP_F  # motor 0: velocity loop + tau only
    cmd.dq[1] = codec.VEL_STOP_F  # motor 1: position loop + tau only
    cmd.mode[2] = codec.DAMPING_MODE  # motor 2: damping
    robot.apply(cmd)
    robot.step()
    x = robot.state
    q, dq, tau = x0[S.JOINT_POS], x0[S.JOINT_VEL], robot.low_state().tau_est[:12]
    expected = 20.0 * (q + 0.1 - q) + 0.5 * (0.0 - dq) + 1.0
    expected[0] = 0.5 * (0.0 - dq[0]) + 1.0
    expected[1] = 20.0 * 0.1 + 1.0
    expected[2] = -robot.stop_kd * dq[2]
    np.testing.assert_allclose(tau, np.clip(expected, -np.asarray(cfg.torque_limit), cfg.torque_limit), atol=1 / 256)
    assert x[2] > 0  # it stepped


def _start_emulator(tmp_path, seconds):
    stats = tmp_path / "emulator.json"
    proc = subprocess.Popen([sys.executable, "-m", "dynaflow_drake.cli", "emulate", "--host", LOOPBACK, "--port", "0",
                             "--seconds", str(seconds), "--stats-out", str(stats)], stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if "listening on" not in line:
        proc.kill()
        raise RuntimeError(f"emulator did not start: {line!r}")
    return proc, int(line.strip().rsplit(":", 1)[1]), stats


def test_end_to_end_stand_against_the_emulator(cfg, tmp_path):
    """Station + zero actions (stand) against `dynaflow emulate` in a subprocess for 3 s of real time."""
    proc, port, stats_path = _start_emulator(tmp_path, seconds=60)
    try:
        # Generous watchdogs: this checks the path end to end, not the timing of a shared CI machine, where both
        # processes can be descheduled for tens of ms (the emulated robot's clock stops with them, a real one's
        # does not). `dynaflow bench hardware` measures the timing.
        # As `--set robot.robot_ip=127.0.0.1` would: local_ip stays "auto" (here 127.0.0.1); a free local port.
        hw = Go1Hardware(robot_ip=LOOPBACK, robot_port=port, local_port=0, stand_up=GainPhase(0.3), hold=GainPhase(0.2),
                         walk=WalkPhase(0.5), sit_down=SitDownPhase(0.3),
                         watchdog_gap_s=0.25, command_timeout_s=0.5)
        with make_hardware_station(hw, cfg) as station:
            b = DiagramBuilder()
            b.AddSystem(station)
            b.Connect(b.AddSystem(ConstantVectorSource(np.zeros(12))).get_output_port(), station.GetInputPort("action"))
            x_log = LogVectorOutput(station.GetOutputPort("state_estimated"), b, cfg.control_dt)
            s_log = LogVectorOutput(station.GetOutputPort("hardware_status"), b, cfg.control_dt)
            sim = Simulator(b.Build())
            ApplySimulatorConfig(hardware_simulator_config(hw), sim)
            sim.Initialize()
            t_end = station.interface.link_started_at + 3.0  # 3 s of the robot's time
            sim.AdvanceTo(t_end)
            status = s_log.FindLog(sim.get_context()).data()[:, -1]
            proc.send_signal(signal.SIGTERM)  # stop the robot while the station still commands it ...
            proc.wait(timeout=30)
            sim.AdvanceTo(t_end + 5 * cfg.control_dt)  # ... and let the station take the robot's last replies
            X = x_log.FindLog(sim.get_context()).data().T
    finally:
        if proc.poll() is None:
            proc.kill()
    emu = json.loads(stats_path.read_text())
    truth = np.asarray(emu["final_state"])
    assert status[STATUS["phase"]] == Phase.WALK and status[STATUS["faults"]] == Fault.NONE
    assert status[STATUS["accepted_states"]] > 100 and status[STATUS["rejected_packets"]] == 0
    assert emu["commands"] > 100 and emu["rejected"] == 0 and emu["steps"] > 100
    # Stayed up the whole time (push-trial criterion) and stood back at the nominal height at the end.
    assert emu["min_base_height_m"] > cfg.fail_height_push and emu["min_up_z"] > cfg.fail_min_up_z
    assert abs(truth[2] - keyframe_state(cfg)[2]) < 0.02
    assert not S.failed(X, cfg.fail_height_tracking, cfg.fail_min_up_z)[-50:].any()
    # The estimate from the robot's last reply agrees with its ground truth when it stopped. (The robot keeps
    # stepping between replies, so on a loaded machine the last reply can be several steps older.)
    assert abs(X[-1, 2] - truth[2]) < 0.01
    np.testing.assert_allclose(X[-1, S.JOINT_POS], truth[S.JOINT_POS], atol=0.02)
    np.testing.assert_allclose(X[-1, S.BASE_QUAT], truth[S.BASE_QUAT], atol=0.01)


def test_emulate_cli_rejects_bad_arguments(capsys):
    from dynaflow_drake.cli import main

    assert main(["emulate", "--rate-hz", "0", "--seconds", "1"]) == 2
    assert "--rate-hz" in capsys.readouterr().err


def test_bench_fuzz_and_watchdog_figures_run_small():
    """The figures `dynaflow bench hardware` prints, at CI size: nothing forwarded, nothing crashed, all seen."""
    from dynaflow_drake.benchmark.hardware import FUZZ_KINDS, bench_fuzz, bench_watchdog

    fuzz = bench_fuzz(10 * len(FUZZ_KINDS))
    for path in ("parser", "socket"):
        assert fuzz[path]["forwarded"] == 0 and fuzz[path]["crashes"] == 0
    assert fuzz["socket"]["seen"] == fuzz["socket"]["packets"] and fuzz["socket"]["faults"] == "NONE"
    watchdog = bench_watchdog(2)
    decided, received = watchdog["decided_after_gap_us"], watchdog["received_after_gap_us"]
    assert watchdog["measured"] >= 1 and 0 <= decided["p50"] <= received["p50"]  # the robot hears it after it is decided


def test_process_link_reports_a_bad_address_as_user_input():
    from dynaflow_drake.hardware.link_process import ProcessLink

    with pytest.raises(UserInputError, match="robot.local_ip"):
        ProcessLink(Go1Hardware(local_ip="192.0.2.1", local_port=0)).start()  # TEST-NET address: not on this host


def test_process_link_sends_damping_and_exits_when_the_diagram_process_dies(cfg):
    """A diagram process that starts the link, commands for 0.5 s and dies (os._exit: no cleanup at all)."""
    with fake_robot(cfg) as robot:
        code = ("import os, time, numpy as np\n"
                "from dynaflow_drake.hardware.config import GainPhase, Go1Hardware\n"
                "from dynaflow_drake.hardware.link_process import ProcessLink\n"
                f"link = ProcessLink(Go1Hardware(robot_ip='{LOOPBACK}', robot_port={robot.port}, local_port=0, "
                "stand_up=GainPhase(0.0), hold=GainPhase(0.0), watchdog_gap_s=0.25))\n"
                "link.set_command(np.zeros(12), False)\nlink.start()\nend = time.monotonic() + 0.5\n"
                "while time.monotonic() < end:\n    link.set_command(np.zeros(12), False)\n    time.sleep(0.01)\nos._exit(0)\n")
        subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
        died = time.monotonic()
        wait_for(lambda: robot.received and time.monotonic() - robot.received[-1][0] > 0.5, timeout=30)
        arrivals = np.array([t for t, _ in robot.received])
        damping = np.array([c.kp[0] == 0.0 and c.q[0] == codec.POS_STOP_F for c in robot.commands()])
    assert not damping[arrivals < died - 0.1].all()  # it servoed while the diagram lived
    assert damping[arrivals > died + 0.5].all() and (arrivals > died + 0.5).any()  # damping after, until it stopped


def test_hardware_run_summary_has_phases_judged_apart_and_the_link_timing(cfg, tmp_path):
    """`dynaflow run` of a hardware scenario (hold pose, no planner) against the emulator: summary.json fields."""
    from dynaflow_drake.commands.composition import run_scenario

    proc, port, _ = _start_emulator(tmp_path, seconds=120)
    try:
        overrides = [f"robot.robot_ip={LOOPBACK}", f"robot.robot_port={port}", "robot.local_port=0", "robot.watchdog_gap_s=0.25",
                     "robot.command_timeout_s=0.5", "robot.sit_down.duration=0.3", "robot.stand_up.duration=0.5",
                     "robot.hold.duration=0.2", "duration=4.0"]  # a loaded machine may take seconds to start the link
        summary = run_scenario(REPO_ROOT / "scenarios" / "hardware_trot.yaml", tmp_path / "run", overrides,
                               "{controller: !HoldPose {}, plots: false, visualization: {replay_html: false}}", progress=False)
    finally:
        proc.kill()
    written = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert written["phases"].keys() == {"stand_up", "hold", "walk", "sit_down"}
    assert written["survived"] is True, written["link"]["fault_events"]
    stand, hold, walk = (written["phases"][k] for k in ("stand_up", "hold", "walk"))
    assert stand["end_s"] == pytest.approx(hold["start_s"]) and hold["end_s"] == pytest.approx(walk["start_s"])
    assert walk["samples"] > 10 and not walk["failed"] and written["fall_time"] is None
    link = written["link"]
    assert link["link"] == "process" and link["scheduling"].startswith(("SCHED_FIFO", "SCHED_OTHER"))
    assert link["timing"]["cycles"] > 500 and link["timing"]["period_ms"]["p50"] == pytest.approx(2.0, abs=0.5)
    assert summary["phases"] == written["phases"]
