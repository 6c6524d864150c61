"""`dynaflow bench hardware`: fuzz the state receiver, time the watchdog, the link and the emulator loop
(`--load N`: see load_test.py).

Loopback (127.0.0.1) only, every loop bounded. Prints figures; asserts nothing about timing.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from dynaflow_drake.hardware import codec
from dynaflow_drake.hardware.config import GainPhase, Go1Hardware, WalkPhase
from dynaflow_drake.hardware.crc import unitree_crc32
from dynaflow_drake.hardware.link_process import ProcessLink
from dynaflow_drake.hardware.loopback_robot import LOOPBACK, LoopbackRobot
from dynaflow_drake.hardware.udp import REJECT_REASONS, Go1Link, parse_state_packet
from dynaflow_drake.robot.config import GO1

BURST = 50  # fuzz packets between two waits for the receiver (keeps the socket buffer from overflowing)
CATCH_UP_S = 1.0  # longest wait for the receiver to account for a burst (a kernel drop shows as seen < packets)
FUZZ_KINDS = ("random", "truncated", "corrupted", "crc_valid_garbage", "wrong_level", "wrong_source")
WARM_STATES = 100  # states the link accepts before a watchdog trial cuts them
BUSY_SECONDS = 2.0


def _valid_state() -> bytes:
    return codec.encode_low_state(codec.LowState())


def _resealed(data: bytearray) -> bytes:
    struct.pack_into("<I", data, codec.LOW_STATE_LENGTH - 4, unitree_crc32(bytes(data[:800])))
    return bytes(data)


def fuzz_packet(kind: str, rng: np.random.Generator, valid: bytes) -> bytes:
    """One bad packet of a kind in FUZZ_KINDS (wrong_source is a valid packet; the sender makes it wrong)."""
    if kind == "random":
        return rng.bytes(int(rng.integers(0, 1500)))
    if kind == "truncated":
        return valid[: int(rng.integers(0, len(valid)))]
    if kind == "corrupted":
        bad = bytearray(valid)
        for pos in rng.integers(0, 800, int(rng.integers(1, 9))):
            bad[pos] ^= int(rng.integers(1, 256))
        return bytes(bad)
    if kind == "crc_valid_garbage":
        bad = bytearray(rng.bytes(codec.LOW_STATE_LENGTH))
        bad[0:3] = bytes([*codec.HEAD, codec.LOWLEVEL])
        return _resealed(bad)
    if kind == "wrong_level":
        bad = bytearray(valid)
        bad[2] = 0xEE
        return _resealed(bad)
    return valid


def _percentiles(v) -> dict:
    v = np.asarray(v, dtype=float)
    if not len(v):
        return {}
    return {f"p{p}": round(float(np.percentile(v, p)), 1) for p in (50, 90, 99)} | {"max": round(float(v.max()), 1)}


def _hw(robot_port: int, **kw) -> Go1Hardware:
    return Go1Hardware(robot_ip=LOOPBACK, robot_port=robot_port, local_ip=LOOPBACK, local_port=0, **kw)


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((LOOPBACK, 0))
    return s


def bench_fuzz(n: int, seed: int = 0) -> dict:
    """n bad packets through parse_state_packet, then n through a running link's socket."""
    rng = np.random.default_rng(seed)
    valid = _valid_state()
    hw = _hw(8007)
    forwarded = crashes = 0
    busy = 0.0
    for i in tqdm(range(n), desc="fuzz (parser)", leave=False):
        kind = FUZZ_KINDS[i % len(FUZZ_KINDS)]
        data = fuzz_packet(kind, rng, valid)
        source = (LOOPBACK, 8008 if kind == "wrong_source" else 8007)
        t = time.perf_counter()
        try:
            state, _ = parse_state_packet(data, source, hw)
        except Exception:  # a crash is what this counts
            crashes += 1
            continue
        busy += time.perf_counter() - t
        forwarded += state is not None
    parser = {"packets": n, "forwarded": forwarded, "crashes": crashes, "packets_per_s": round(n / busy)}

    with _udp() as robot, _udp() as stranger:
        link = Go1Link(_hw(robot.getsockname()[1]), GO1)
        link.start()
        target = link.local_address
        t0 = time.perf_counter()
        try:
            for start in tqdm(range(0, n, BURST), desc="fuzz (socket)", leave=False):
                count = min(BURST, n - start)
                for i in range(start, start + count):
                    kind = FUZZ_KINDS[i % len(FUZZ_KINDS)]
                    (stranger if kind == "wrong_source" else robot).sendto(fuzz_packet(kind, rng, valid), target)
                deadline = time.monotonic() + CATCH_UP_S
                while _seen(link) < start + count and time.monotonic() < deadline:
                    time.sleep(0.0005)
            wall = time.perf_counter() - t0
            alive = link._thread.is_alive()
        finally:
            link.close()
    counters = link.status().counters
    socket_path = {"packets": n, "seen": _seen(link), "forwarded": counters["accepted"],
                   "crashes": 0 if alive else 1, "packets_per_s": round(n / wall),
                   "rejected": {r: counters[f"rejected_{r}"] for r in REJECT_REASONS},
                   "faults": link.last_report.faults.name if link.last_report.faults else "NONE"}
    return {"parser": parser, "socket": socket_path}


def _seen(link: Go1Link) -> int:
    """Datagrams the link has looked at (accepted or rejected)."""
    return link.counters["accepted"] + sum(link.counters[f"rejected_{r}"] for r in REJECT_REASONS)


def bench_watchdog(trials: int) -> dict:
    """How long after the watchdog gap (default 10 ms) the link decides damping and the robot receives it.

    The responder stops answering; L is the arrival of the state the safety layer held at the trip, E the cycle
    at which it latched STALE_STATE, D the first damping packet's arrival at the responder. The layer trips only
    when its newest state is older than the gap, so a state stamped within the gap before E was read after E (a
    reply still in flight, or one a stalled host read late: its kernel time is earlier) and does not count.
    """
    detect, on_wire = [], []
    gap, period = Go1Hardware().watchdog_gap_s, Go1Hardware().period
    for _ in tqdm(range(trials), desc="watchdog", leave=False):
        with LoopbackRobot(_valid_state()) as responder:
            link = Go1Link(_hw(responder.port, stand_up=GainPhase(0.0), hold=GainPhase(0.0), walk=WalkPhase(0.01)), GO1)
            link.start()
            try:
                deadline = time.monotonic() + CATCH_UP_S
                while link.counters["accepted"] < WARM_STATES and time.monotonic() < deadline:
                    link.set_command(np.zeros(12), False)
                    time.sleep(0.002)
                link.set_command(np.zeros(12), False)
                responder.replying.clear()
                time.sleep(gap + 20 * period)
                arrivals = np.array([t for t, _ in link.take_states()])
            finally:
                link.close()
        servo_seen, t_recv = False, None
        for t, data in responder.received:  # the first damping packet after servoing
            damping = codec.decode_low_cmd(data).kp[0] == 0.0
            servo_seen |= not damping
            if servo_seen and damping:
                t_recv = t
                break
        trips = [t for t, name, _ in link.safety.events if name == "STALE_STATE"]
        if t_recv is None or not trips:
            continue
        held = arrivals[arrivals <= trips[0] - gap]
        if not held.size:
            continue
        last = held.max()
        detect.append((trips[0] - last - gap) * 1e6)
        on_wire.append((t_recv - last - gap) * 1e6)
    return {"gap_ms": gap * 1e3, "cycle_ms": period * 1e3, "trials": trials, "measured": len(detect),
            "decided_within_one_cycle": int(np.sum(np.asarray(detect) <= period * 1e6)),
            "decided_after_gap_us": _percentiles(detect), "received_after_gap_us": _percentiles(on_wire)}


def bench_busy_main_thread() -> dict:
    """Link cycle timing while the main thread runs pure Python: a thread link at the default and at our GIL
    switch interval, and the process link."""
    out = {}
    default = sys.getswitchinterval()
    for label, interval, kind in (("thread_switch_interval_5ms", 0.005, Go1Link),
                                  ("thread_switch_interval_0.5ms", Go1Hardware().gil_switch_interval_s, Go1Link),
                                  ("process", default, ProcessLink)):
        with LoopbackRobot(_valid_state()) as responder:
            link = kind(_hw(responder.port, gil_switch_interval_s=interval), GO1)
            sys.setswitchinterval(interval)
            link.start()
            try:
                t_end, x = time.monotonic() + BUSY_SECONDS, 0
                while time.monotonic() < t_end:
                    for i in range(1000):
                        x += i * i
            finally:
                link.close()
                sys.setswitchinterval(default)
        timing = link.report()["timing"]
        out[label] = {k: timing[k] for k in ("period_ms", "jitter_ms", "missed_deadlines")}
    return out


def start_emulator(stats_path: Path, seconds: float) -> tuple[subprocess.Popen, int]:
    """`dynaflow emulate` on a free loopback port in a subprocess; (process, port)."""
    proc = subprocess.Popen([sys.executable, "-m", "dynaflow_drake.cli", "emulate", "--host", LOOPBACK, "--port", "0",
                             "--seconds", str(seconds), "--stats-out", str(stats_path)], stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    if "listening on" not in line:
        proc.kill()
        raise RuntimeError(f"the emulator did not start: {line!r}")
    return proc, int(line.strip().rsplit(":", 1)[1])


def stop_emulator(proc: subprocess.Popen, stats_path: Path) -> dict:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    stats = json.loads(stats_path.read_text())
    stats.pop("final_state")
    return stats


def bench_emulator(seconds: float) -> dict:
    """`dynaflow emulate` in a subprocess driven by the hardware station (zero actions: stand) in real time."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator  # pydrake: only for the emulator bench
    from pydrake.systems.framework import DiagramBuilder  # pydrake: only for the emulator bench
    from pydrake.systems.primitives import ConstantVectorSource  # pydrake: only for the emulator bench

    from dynaflow_drake.hardware.station import hardware_simulator_config, make_hardware_station  # pydrake: only for the emulator bench

    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "emulator.json"
        proc, port = start_emulator(stats_path, seconds + 60)
        try:
            hw = _hw(port)
            with make_hardware_station(hw, GO1) as station:
                b = DiagramBuilder()
                b.AddSystem(station)
                b.Connect(b.AddSystem(ConstantVectorSource(np.zeros(12))).get_output_port(), station.GetInputPort("action"))
                sim = Simulator(b.Build())
                ApplySimulatorConfig(hardware_simulator_config(hw), sim)
                sim.Initialize()
                t0 = time.perf_counter()
                sim.AdvanceTo(station.interface.link_started_at + seconds)
                wall = time.perf_counter() - t0
                status = station.interface.link.status()
        finally:
            emu = stop_emulator(proc, stats_path)
        link = station.interface.link_report()
    emu.pop("trace")
    return {"seconds": seconds, "drake_realtime_rate": round(seconds / wall, 3), "emulator": emu,
            "link": {"phase_at_end": status.report.phase.name, **{k: link[k] for k in ("link", "scheduling", "timing", "counters",
                                                                                       "fault_events")}}}


def run(packets: int, watchdog_trials: int, emulator_seconds: float) -> dict:
    """All figures as one dict (also the machine's load, which the timings depend on)."""
    figures = {"machine": {"cpus": os.cpu_count(), "loadavg_1min_before": round(os.getloadavg()[0], 2)}}
    figures["fuzz"] = bench_fuzz(packets)
    figures["watchdog"] = bench_watchdog(watchdog_trials)
    figures["link_busy_main_thread"] = bench_busy_main_thread()
    figures["emulator_loop"] = bench_emulator(emulator_seconds)
    figures["machine"]["loadavg_1min_after"] = round(os.getloadavg()[0], 2)
    return figures


