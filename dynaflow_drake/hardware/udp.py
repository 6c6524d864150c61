"""The UDP link to the Go1: a loop runs receive -> safety -> send at rate_hz.

Why a loop of its own and not a 500 Hz Drake event: the safety layer must keep its 2 ms cycle
and its watchdog while the diagram is busy (a planner call, a slow Python system, a simulator
that fell behind real time). `Go1Link` owns the socket and the SafetyLayer; the diagram only
writes the latest desired action (`set_command`) and takes the states received since its last
look (`take_states`), so neither side blocks the other. `Go1Link.start()` runs the loop in a
thread of the diagram's process (sharing its GIL); `link_process.ProcessLink` runs the same loop
in a process of its own (the station's default). Waiting is a `select` on the socket until the
next cycle's deadline, so state packets are taken as they arrive; each is timestamped for the watchdog with the
kernel's receive time (SO_TIMESTAMPNS, where the system has it), so a state that waited in the socket while
the link was stopped is as old as it is, not fresh.

Only `hw.local_ip:hw.local_port` is bound (one address; "auto" is the one routed to the robot),
and a state packet counts only if it comes from `hw.robot_ip:hw.robot_port`, has the LowState length, CRC, head and level flag, and readings
the sensors can produce (unit IMU quaternion, joint angles, speeds, gyro and accelerometer within
the `plausible_*` bounds; NaN fails every bound), and is not older than the last one used: its `tick` (the robot's
clock, ms) is not behind the last accepted tick (a reordered or replayed packet is "stale"; an equal tick, a repeat
of the same reading, is used). Everything else is dropped and counted.
"""

from __future__ import annotations

import collections
import dataclasses
import logging
import select
import socket
import struct
import sys
import threading
import time

import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.hardware import codec
from dynaflow_drake.hardware.config import AUTO, Go1Hardware
from dynaflow_drake.hardware.safety import Desired, Measured, MotorCommand, Phase, Report, SafetyLayer
from dynaflow_drake.hardware.timing import LoopTimer
from dynaflow_drake.robot.config import GO1, Go1Config

log = logging.getLogger(__name__)
NUM_JOINTS = 12
STATE_QUEUE_SECONDS = 0.5  # states kept for the diagram between two looks
GAP_CYCLES = 2  # a receive gap longer than this many cycles is counted (and put down to a side)
RECV_BYTES = 2048  # larger than any Unitree packet, so oversized datagrams are seen (and rejected) whole
REJECT_REASONS = ("source", "length", "crc", "header", "content", "stale")
TICK_WRAP = 1 << 32  # LowState.tick is a uint32 of milliseconds
# The kernel's receive time of a datagram (CLOCK_REALTIME): Linux's SO_TIMESTAMPNS (<asm-generic/socket.h>;
# Python's socket module does not name it) and its timespec of two longs.
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35 if sys.platform.startswith("linux") else None)
_TIMESPEC = struct.Struct("@qq")
COUNTERS = ("sent", "sent_damping", "send_errors", "recv_errors", "accepted", "dropped_states", "overruns", "loop_errors",
            *(f"rejected_{r}" for r in REJECT_REASONS))


def resolve_local_ip(hw: Go1Hardware) -> str:
    """hw.local_ip, or for "auto" the address this computer uses to reach hw.robot_ip (nothing is sent)."""
    if hw.local_ip != AUTO:
        return hw.local_ip
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect((hw.robot_ip, hw.robot_port))  # a UDP connect only asks the kernel for the route
        except OSError as e:
            raise UserInputError(f"robot.local_ip: 'auto' found no route to robot.robot_ip {hw.robot_ip} ({e.strerror}); "
                                 "expected this computer on the robot's network, or set local_ip") from None
        return probe.getsockname()[0]


def low_state_vector(s: codec.LowState, hw: Go1Hardware) -> np.ndarray:
    """The 50-d low_state (layout robot.low_level.LOW_STATE) of a decoded packet; foot forces in newtons."""
    j = slice(0, NUM_JOINTS)
    imu = s.imu
    return np.concatenate([s.q[j], s.dq[j], s.tau_est[j], imu.quaternion, imu.gyroscope, imu.accelerometer,
                           s.foot_force * hw.foot_force_scale])


def parse_state_packet(data: bytes, source, hw: Go1Hardware) -> tuple[codec.LowState | None, str | None]:
    """(state, None) for a packet that may be used, else (None, reason) with reason in REJECT_REASONS."""
    if source != (hw.robot_ip, hw.robot_port):
        return None, "source"
    try:
        s = codec.decode_low_state(data)
    except codec.PacketError as e:
        return None, e.reason
    j = slice(0, NUM_JOINTS)
    imu = s.imu
    plausible = (
        abs(np.linalg.norm(imu.quaternion) - 1.0) <= hw.quaternion_norm_tolerance
        and np.all(np.abs(s.q[j]) <= hw.plausible_joint_angle) and np.all(np.abs(s.dq[j]) <= hw.plausible_joint_speed)
        and np.all(np.abs(imu.gyroscope) <= hw.plausible_angular_rate)
        and np.all(np.abs(imu.accelerometer) <= hw.plausible_acceleration)
    )  # every comparison is False for NaN
    return (s, None) if plausible else (None, "content")


def enable_timestamps(sock: socket.socket) -> bool:
    """Ask the kernel to stamp each datagram's receive time (SO_TIMESTAMPNS); False where it cannot."""
    if SO_TIMESTAMPNS is None:
        return False
    try:
        sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    except OSError:
        return False
    return True


def receive(sock: socket.socket, stamped: bool, now: float) -> tuple[bytes, tuple, float]:
    """(data, source, arrival) of the next datagram (BlockingIOError if none): arrival is `now` minus how long it
    waited in the socket (its kernel receive time; `now` itself without `stamped`)."""
    if not stamped:
        data, source = sock.recvfrom(RECV_BYTES)
        return data, source, now
    data, ancillary, _, source = sock.recvmsg(RECV_BYTES, socket.CMSG_SPACE(_TIMESPEC.size))
    return data, source, now - _waited(ancillary)


def _waited(ancillary) -> float:
    """Seconds a datagram waited in the socket: now minus its kernel receive time (0 without a timestamp)."""
    for level, kind, data in ancillary:
        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= _TIMESPEC.size:
            sec, nsec = _TIMESPEC.unpack(data[: _TIMESPEC.size])
            return max(0.0, time.time() - (sec + 1e-9 * nsec))
    return 0.0


def is_older(tick: int, last: int) -> bool:
    """Whether robot clock reading `tick` comes before `last` (uint32 milliseconds, wrapping)."""
    return 0 < (last - tick) % TICK_WRAP < TICK_WRAP // 2


def to_low_cmd(c: MotorCommand) -> codec.LowCmd:
    """A LowCmd with the 12 joint commands and the SDK's InitCmdData values in the unused slots."""
    cmd = codec.LowCmd()
    j = slice(0, NUM_JOINTS)
    cmd.mode[j], cmd.q[j], cmd.dq[j], cmd.tau[j], cmd.kp[j], cmd.kd[j] = c.mode, c.q, c.dq, c.tau, c.kp, c.kd
    return cmd


@dataclasses.dataclass
class LinkStatus:
    """A snapshot for the diagram: the last safety report and the packet counters."""

    report: Report
    counters: dict


class Go1Link:
    """Socket + SafetyLayer + 500 Hz loop (`start()`: in a thread). `cycle(now)` is one iteration (tests call it directly)."""

    def __init__(self, hw: Go1Hardware, cfg: Go1Config = GO1, clock=time.monotonic):
        self.hw, self.clock = hw, clock
        self.safety = SafetyLayer(hw, cfg)
        self._robot = (hw.robot_ip, hw.robot_port)
        self._damping_packet = codec.encode_low_cmd(to_low_cmd(self.safety.damping))
        self._lock = threading.Lock()
        self._desired: Desired | None = None
        self._estop = False
        self._measured: Measured | None = None
        self._last_tick: int | None = None  # of the last accepted state
        self._states: collections.deque = collections.deque(maxlen=max(1, round(STATE_QUEUE_SECONDS * hw.rate_hz)))
        self._first_state = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._old_switch_interval: float | None = None
        self._sit_requested = self._sitting = False
        self.timer = LoopTimer(hw.period, GAP_CYCLES * hw.period, hw.watchdog_gap_s)
        self.mode, self.scheduling = "thread", "thread of the diagram's process (GIL shared)"
        self.counters = collections.Counter({k: 0 for k in COUNTERS})
        self.last_report = Report(Phase.WAITING, self.safety.latched, 0, 0.0)
        self.sock: socket.socket | None = None
        self._stamped = False

    # --- lifecycle -------------------------------------------------------------------------
    def open(self) -> None:
        """Bind the configured local address (UserInputError naming the keys if that fails)."""
        if self.sock is not None:
            return
        local_ip = resolve_local_ip(self.hw)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((local_ip, self.hw.local_port))
        except OSError as e:
            sock.close()
            raise UserInputError(f"robot.local_ip/robot.local_port: cannot bind {local_ip}:{self.hw.local_port} "
                                 f"({e.strerror}); expected an address of this computer on the robot's network") from None
        sock.setblocking(False)
        # a state is timed by its kernel receive time: with the real clock only (a test's own clock runs at its pace)
        self._stamped = self.clock is time.monotonic and enable_timestamps(sock)
        self.sock = sock

    @property
    def local_address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def start(self) -> None:
        """Open the socket and start the thread (idempotent)."""
        self.open()
        if self._thread is not None:
            return
        self._old_switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(self._old_switch_interval, self.hw.gil_switch_interval_s))
        self._thread = threading.Thread(target=self._run, name="go1-link", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stop the thread, send one damping command, close the socket (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
            sys.setswitchinterval(self._old_switch_interval)
        if self.sock is not None:
            self._send(self._damping_packet)
            self.sock.close()
            self.sock = None

    # --- diagram side ----------------------------------------------------------------------
    def set_command(self, action: np.ndarray | None, estop: bool) -> None:
        """The planner's latest action (12; None: no planner, hold the pose) and the e-stop input, stamped now."""
        desired = None if action is None else Desired(self.clock(), np.array(action, dtype=float))
        with self._lock:
            self._desired, self._estop = desired, bool(estop)

    def take_states(self) -> list[tuple[float, np.ndarray]]:
        """(arrival time, 50-d low_state) of every valid state since the last call, oldest first."""
        with self._lock:
            out = list(self._states)
            self._states.clear()
        return out

    def wait_for_state(self, timeout: float) -> bool:
        """True once a valid state has arrived (waits at most `timeout` seconds)."""
        return self._first_state.wait(timeout)

    def status(self) -> LinkStatus:
        return LinkStatus(self.last_report, dict(self.counters))

    @property
    def running(self) -> bool:
        return self._thread is not None

    def request_sit_down(self) -> None:
        """Start the sit-down phase on the next cycle."""
        self._sit_requested = True

    def sitting_done(self) -> bool:
        """True once a requested sit-down has run (or had nothing to run: no servo yet, a latched fault)."""
        return self._sitting and self.safety.sitting_done(self.clock())

    def report(self) -> dict:
        """What the run's summary gets: scheduling, loop timing, counters, latched faults and phase start times."""
        out = {"link": self.mode, "scheduling": self.scheduling, "timing": self.timer.summary(), "counters": dict(self.counters),
               "fault_events": [list(e) for e in self.safety.events], "phase_starts": self.safety.phase_starts(),
               "packet_gaps": [list(g) for g in self.timer.gaps]}
        if self.safety.t_sit is not None and self._measured is not None:
            out["sit_down_joint_error_rad"] = round(float(np.abs(self._measured.q - self.safety.q_sit).max()), 4)
        return out

    # --- the loop --------------------------------------------------------------------------
    def cycle(self, now: float) -> MotorCommand:
        """Take pending packets, run the safety layer, send the result; returns what was sent."""
        self.drain(now)
        desired, estop = self._command(now)
        command, report = self.safety.step(now, self._measured, desired, estop)
        try:
            packet = self._damping_packet if command is self.safety.damping else codec.encode_low_cmd(to_low_cmd(command))
        except codec.PacketError as e:  # the safety layer should never let this happen; damping if it does
            log.error("link: unencodable command replaced by damping: %s", e)
            command, packet = self.safety.damping, self._damping_packet
        self._send(packet)
        self.counters["sent_damping"] += packet is self._damping_packet
        self.last_report = report
        return command

    def drain(self, now: float) -> None:
        """Read every datagram waiting on the socket; keep the valid states."""
        while True:
            try:
                data, source, arrived = receive(self.sock, self._stamped, now)
            except BlockingIOError:
                return
            except OSError:  # e.g. an ICMP port unreachable reported on a later recv; try again on the next wake
                self.counters["recv_errors"] += 1
                return
            state, reason = parse_state_packet(data, source, self.hw)
            if state is not None and self._last_tick is not None and is_older(state.tick, self._last_tick):
                state, reason = None, "stale"
            if state is None:
                self.counters[f"rejected_{reason}"] += 1
                continue
            self._last_tick = state.tick
            j = slice(0, NUM_JOINTS)
            self._measured = Measured(arrived, state.q[j], state.dq[j], state.tau_est[j])
            self._deliver(arrived, low_state_vector(state, self.hw))
            self.timer.packet(arrived)
            self.counters["accepted"] += 1
            self._first_state.set()

    def _command(self, now: float) -> tuple[Desired | None, bool]:
        """This cycle's desired action and e-stop (and a requested sit-down starts here)."""
        if self._sit_requested and not self._sitting:
            self.safety.sit_down(now)
            self._sitting = True
        with self._lock:
            return self._desired, self._estop

    def _deliver(self, now: float, low_state: np.ndarray) -> None:
        """Queue a valid state for the diagram."""
        with self._lock:
            self.counters["dropped_states"] += len(self._states) == self._states.maxlen
            self._states.append((now, low_state))

    def _send(self, packet: bytes) -> None:
        try:
            self.sock.sendto(packet, self._robot)
            self.counters["sent"] += 1
        except OSError:
            self.counters["send_errors"] += 1

    def _run(self) -> None:
        period = self.hw.period
        deadline = self.clock()
        while not self._stop.is_set():
            now = self.clock()
            self.timer.cycle(now, deadline)
            try:
                self.cycle(now)
            except Exception:  # a bug must not stop the loop: log it and send damping
                self.counters["loop_errors"] += 1
                if self.counters["loop_errors"] == 1:
                    log.exception("link: cycle failed; sending damping")
                self._send(self._damping_packet)
            deadline += period
            if self.clock() > deadline + period:  # more than a cycle late: start a fresh schedule
                self.counters["overruns"] += 1
                deadline = self.clock()
            self._wait_until(deadline)

    def _wait_until(self, deadline: float) -> None:
        while (remaining := deadline - self.clock()) > 0:
            ready, _, _ = select.select([self.sock], [], [], remaining)
            if ready:
                self.drain(self.clock())

