"""A loopback UDP proxy between the link and the robot (or emulator) that injects network faults, and the rules
the link must keep under them.

The link sends its LowCmds to `FaultProxy.address` (its robot_ip:robot_port); the proxy forwards them to the
robot and the robot's LowStates back to the link, each packet in either direction, independently and from a
seeded generator: dropped (`loss`), dropped during an outage window, sent twice (`duplicate`), held back and
sent after the next packet of its direction (`reorder`, at most `REORDER_HOLD_S` late), or with a byte of
its CRC flipped (`corrupt`). Every packet is logged (its kernel receive time, fate, when it left) for `judge`.

`judge(log, hw)` measures, from what the proxy saw: the age of the newest state the link had been given when
each command left it (a servo command older than `watchdog_gap_s` + one period is a stale command), the
damping delay after the last state before each gap longer than the watchdog's limit that began while the link
was servoing, and whether any command that reached the robot was not byte-identical to one the link sent (a
corrupt command applied).
"""

from __future__ import annotations

import bisect
import dataclasses
import multiprocessing
import random
import select
import socket
import time

from dynaflow_drake.hardware import codec
from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.hardware.timing import request_realtime
from dynaflow_drake.hardware.udp import enable_timestamps, is_older, receive

REORDER_HOLD_S = 0.004  # a held packet goes out after the next one of its direction, or after this long
POLL_S = 0.0005  # the proxy's longest wait, so a held packet is not held much longer than REORDER_HOLD_S
START_TIMEOUT_S = 30.0
TIMING_MARGIN_S = 0.001  # how far the proxy's clock readings may be off the packets' real times (its own scheduling)
COMMAND, STATE = "command", "state"


@dataclasses.dataclass(frozen=True)
class Faults:
    """Per packet and direction: probabilities of each fault; `outage`: (start, length) in seconds from the first
    command, during which nothing passes."""

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    corrupt: float = 0.0
    outage: tuple[float, float] | None = None
    seed: int = 0


@dataclasses.dataclass
class Packet:
    """One datagram the proxy received: its kernel receive time, which way, its bytes, what was done, when copies
    left (monotonic seconds) and the bytes that left (corrupt: not the original)."""

    t: float
    direction: str
    data: bytes
    fate: str = "forwarded"
    sent: list = dataclasses.field(default_factory=list)
    sent_data: bytes | None = None


class FaultProxy:
    """The proxy on 127.0.0.1 (a free port) in a process of its own at SCHED_FIFO `realtime_priority`, as the link
    and the emulator (spawned: no GIL shared with a diagram; a pause of the proxy would be a fault of its own);
    `start()`, `close()`, then `log` holds every packet and `scheduling` says what priority it got."""

    def __init__(self, robot: tuple[str, int], faults: Faults, host: str = "127.0.0.1", realtime_priority: int = 80):
        self.robot, self.faults, self.host, self.priority = robot, faults, host, realtime_priority
        self.log: list[Packet] = []
        self.address: tuple[str, int] | None = None
        self.scheduling = ""
        self._proc = self._conn = None

    def start(self) -> None:
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(self.robot, self.faults, self.host, self.priority, child),
                                 name="fault-proxy", daemon=True)
        self._proc.start()
        child.close()
        if not self._conn.poll(START_TIMEOUT_S):
            self._proc.kill()
            raise RuntimeError(f"the fault proxy did not start within {START_TIMEOUT_S:g} s")
        address, self.scheduling = self._conn.recv()
        self.address = tuple(address)

    def close(self) -> None:
        if self._proc is None:
            return
        self._conn.send("stop")
        if self._conn.poll(START_TIMEOUT_S):
            self.log = self._conn.recv()
        self._proc.join(START_TIMEOUT_S)
        if self._proc.is_alive():
            self._proc.kill()
        self._proc = None


def _serve(robot, faults: Faults, host: str, priority: int, conn) -> None:
    """The proxy's process: bind, report the address, forward with faults until asked to stop, send the log."""
    proxy = _Proxy(robot, faults, host)
    conn.send((proxy.sock.getsockname(), request_realtime(priority)))
    while not conn.poll(0):
        proxy.serve(POLL_S)
    conn.send(proxy.log)
    proxy.sock.close()


class _Proxy:
    def __init__(self, robot, faults: Faults, host: str):
        self.robot, self.faults = tuple(robot), faults
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.sock.setblocking(False)
        self._stamped = enable_timestamps(self.sock)
        self.log: list[Packet] = []
        self._rng = random.Random(faults.seed)
        self._link = None
        self._held: dict[str, tuple[Packet, float]] = {}
        self._first_command: float | None = None

    def serve(self, seconds: float) -> None:
        """Forward what arrives for up to `seconds`."""
        ready, _, _ = select.select([self.sock], [], [], seconds)
        now = time.monotonic()
        for direction, (packet, since) in list(self._held.items()):
            if now - since >= REORDER_HOLD_S:
                del self._held[direction]
                self._send(packet)
        while ready:
            try:
                data, source, arrived = receive(self.sock, self._stamped, time.monotonic())
            except (BlockingIOError, OSError):
                return
            self._handle(data, source, arrived)

    def _handle(self, data: bytes, source, now: float) -> None:
        if source == self.robot:
            direction = STATE
        else:
            direction, self._link = COMMAND, source
            self._first_command = now if self._first_command is None else self._first_command
        packet = Packet(now, direction, data)
        self.log.append(packet)
        f, rng = self.faults, self._rng
        if f.outage is not None and self._first_command is not None and 0 <= now - self._first_command - f.outage[0] < f.outage[1]:
            packet.fate = "outage"
            return
        if rng.random() < f.loss:
            packet.fate = "lost"
            return
        if rng.random() < f.corrupt:
            packet.fate, packet.sent_data = "corrupt", data[:-4] + bytes(b ^ 0xFF for b in data[-4:])  # the CRC word
        held = self._held.pop(direction, None)
        if rng.random() < f.reorder and held is None:
            packet.fate = "reordered" if packet.fate == "forwarded" else packet.fate
            self._held[direction] = (packet, now)
            return
        self._send(packet)
        if rng.random() < f.duplicate:
            packet.fate = "duplicated" if packet.fate == "forwarded" else packet.fate
            self._send(packet)
        if held is not None:
            self._send(held[0])

    def _send(self, packet: Packet) -> None:
        target = self.robot if packet.direction == COMMAND else self._link
        t = time.monotonic()  # before the send: a state given later, a command's state age counted longer
        try:
            self.sock.sendto(packet.sent_data or packet.data, target)
            packet.sent.append(t)
        except OSError:
            pass


def judge(log: list[Packet], hw: Go1Hardware) -> dict:
    """What the link did under the faults (see the module docstring), from the proxy's log; times in ms. A gap is
    `clear` if longer than the limit by more than TIMING_MARGIN_S (the proxy's clock readings are that uncertain):
    the link must damp after it; one within the margin is `borderline` (damping or not)."""
    limit, period = hw.watchdog_gap_s, hw.period
    states = _usable_states(log)
    commands = sorted((p for p in log if p.direction == COMMAND), key=lambda p: p.t)
    servo = [bool(codec.decode_low_cmd(p.data).kp[:12].any()) for p in commands]  # damping has Kp = 0
    ages, gaps, j, last = [], [], 0, None
    for p, is_servo in zip(commands, servo):
        while j < len(states) and states[j] <= p.t:
            if last is not None and states[j] - last > limit:
                gaps.append((last, states[j] - last))
            last, j = states[j], j + 1
        if is_servo and last is not None:
            ages.append(p.t - last)
    if last is not None and commands and commands[-1].t - last > limit:
        gaps.append((last, commands[-1].t - last))  # a gap that lasted to the end (an outage the link never saw end)
    clear = [(start, g) for start, g in gaps if g > limit + TIMING_MARGIN_S]
    times = [p.t for p in commands]
    damping_delay = []  # per clear gap that began while the link was servoing (after a latch it already damps)
    for start, _ in clear:
        k = bisect.bisect_right(times, start)  # the first command after the gap's last state
        servoing = servo[k - 1] if k > 0 else k < len(servo) and servo[k]  # what the link was sending when it began
        if servoing:
            after = next((t for t, is_servo in zip(times[k:], servo[k:]) if not is_servo), None)
            damping_delay.append(None if after is None else round(1e3 * (after - start), 2))
    sent = {p.data for p in commands}
    applied = [p.sent_data or p.data for p in commands if p.sent]
    fates: dict[str, int] = {}
    for p in log:
        fates[f"{p.direction}s_{p.fate}"] = fates.get(f"{p.direction}s_{p.fate}", 0) + 1
    return {"servo_commands": sum(servo), "damping_commands": len(servo) - sum(servo),
            "stale_servo_commands": sum(a > limit + period + TIMING_MARGIN_S for a in ages),
            "worst_servo_state_age_ms": round(1e3 * max(ages, default=0.0), 2),
            "clear_gaps": len(clear), "borderline_gaps": len(gaps) - len(clear),
            "longest_gaps_ms": sorted((round(1e3 * g, 2) for _, g in gaps), reverse=True)[:5],
            "damping_after_gap_ms": damping_delay,
            "corrupt_commands_applied": sum(d not in sent and _decodes(d) for d in applied), "fates": fates}


def _usable_states(log: list[Packet]) -> list[float]:
    """When the link was given each state it can use (proxy clock, s): valid CRC, tick not behind the last (the
    link's rule, udp.is_older)."""
    copies = sorted((t, p.sent_data or p.data) for p in log if p.direction == STATE for t in p.sent)
    out, last_tick = [], None
    for t, data in copies:
        try:
            tick = codec.decode_low_state(data).tick
        except codec.PacketError:
            continue
        if last_tick is None or not is_older(tick, last_tick):
            out.append(t)
            last_tick = tick
    return out


def _decodes(data: bytes) -> bool:
    try:
        codec.decode_low_cmd(data)
    except codec.PacketError:
        return False
    return True
