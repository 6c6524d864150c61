"""`dynaflow bench hardware --load N`: the emulated hardware trot while N CPU hogs run.

Runs scenarios/hardware_trot.yaml (its checkpoint) against `dynaflow emulate` on loopback for
`seconds`, with N hog processes (pure Python arithmetic, no I/O, each stopping at its own deadline
or when the bench is gone) and one witness: a loop that only sleeps to a 2 ms deadline, at the
link's SCHED_FIFO priority. A stall the witness sees too is the machine's (a virtual machine's
vCPUs not running, say), not the controller's. Figures: the link's and the emulator's loop timing,
stale-state trips and gaps (whose side, and how many the witness shared), the true base height per
phase (the emulator's trace), the walk's survival and speed, the diagram process's CPU use and the
machine's load and steal time. Prints figures; asserts nothing about timing.
"""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from dynaflow_drake.benchmark.hardware import LOOPBACK, start_emulator, stop_emulator
from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.hardware.timing import request_realtime
from dynaflow_drake.hardware.udp import GAP_CYCLES
from dynaflow_drake.robot.config import REPO_ROOT

TROT_SCENARIO = REPO_ROOT / "scenarios" / "hardware_trot.yaml"
EMULATOR_SPARE_S = 900.0  # the emulator's own time limit beyond the run (loading the planner comes first)
SPARE_S = 120.0  # hogs' and witness's own time limit beyond the run, should the bench die without stopping them
HOG = ("import os, sys, time\nend, parent = time.monotonic() + float(sys.argv[1]), os.getppid()\n"
       "while time.monotonic() < end and os.getppid() == parent:\n    sum(i * i for i in range(10000))\n")
PHASES = ("stand_up", "hold", "walk", "sit_down")


@contextmanager
def cpu_hogs(n: int, seconds: float):
    """n busy processes (HOG, at nice 0 whatever the bench's own) for at most `seconds`, stopped on exit."""
    hogs = [subprocess.Popen([sys.executable, "-c", HOG, str(seconds)], preexec_fn=lambda: os.setpriority(os.PRIO_PROCESS, 0, 0))
            for _ in range(n)]
    try:
        yield
    finally:
        for h in hogs:
            h.kill()
            h.wait()


def witness(period: str, seconds: str, out: str, priority: str) -> None:
    """Sleep to each deadline until SIGTERM or `seconds`; write [deadline, lateness] of each start later than
    GAP_CYCLES periods to `out` (JSON). Run as its own process (`python -c`)."""
    request_realtime(int(priority))
    stopped = []
    signal.signal(signal.SIGTERM, lambda *_: stopped.append(True))
    dt = float(period)
    deadline = time.monotonic()
    end, stalls = deadline + float(seconds), []
    while not stopped and deadline < end:
        deadline += dt
        while (remaining := deadline - time.monotonic()) > 0:
            time.sleep(remaining)
        late = time.monotonic() - deadline
        if late > GAP_CYCLES * dt:
            stalls.append([deadline, late])
        if late > dt:
            deadline = time.monotonic()
    Path(out).write_text(json.dumps(stalls))


@contextmanager
def _witness(path: Path, hw: Go1Hardware, seconds: float):
    proc = subprocess.Popen([sys.executable, "-c", "import sys; from dynaflow_drake.benchmark.load_test import witness; "
                             "witness(*sys.argv[1:])", str(hw.period), str(seconds), str(path), str(hw.realtime_priority)])
    stalls: list = []
    try:
        yield stalls
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
        stalls.extend(json.loads(path.read_text()) if path.exists() else [])


def _steal_s() -> float | None:
    """CPU time the hypervisor gave to others, summed over CPUs (/proc/stat), or None."""
    try:
        fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def bench_load(hogs: int, seconds: float, link: str = "process", scenario: Path = TROT_SCENARIO) -> dict:
    """See the module docstring."""
    from dynaflow_drake.composition.station import build_diagram  # pydrake: the witness subprocess imports this module
    from dynaflow_drake.composition import runner  # pydrake: the witness subprocess imports this module
    from dynaflow_drake.composition.runnable import load_runnable  # pydrake: the witness subprocess imports this module

    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "emulator.json"
        proc, port = start_emulator(stats_path, seconds + EMULATOR_SPARE_S)
        try:
            overrides = [f"robot.robot_ip={LOOPBACK}", f"robot.robot_port={port}", "robot.local_port=0", f"robot.link={link}",
                         f"duration={seconds}", "stop_on_failure=false", "visualization.replay_html=false", "plots=false"]
            built = build_diagram(load_runnable(scenario, overrides), progress=False)
            hw = built.scenario.robot
            machine = {"cpus": os.cpu_count(), "loadavg_1min_before": round(os.getloadavg()[0], 2)}
            steal0, cpu0, t0 = _steal_s(), _cpu_s(), time.perf_counter()
            with cpu_hogs(hogs, seconds + SPARE_S), _witness(Path(tmp) / "witness.json", hw, seconds + SPARE_S) as stalls:
                result = runner.simulate(built, progress=False)
            wall, steal1 = time.perf_counter() - t0, _steal_s()
            summary = runner.summarize(built, result)
            raw = built.station.interface.link.report()  # monotonic times, as the emulator's trace and the witness's
        finally:
            emu = stop_emulator(proc, stats_path)
    machine |= {"loadavg_1min_after": round(os.getloadavg()[0], 2),
                "steal_s": round(steal1 - steal0, 2) if steal0 is not None and steal1 is not None else None,
                "diagram_process_cpu_cores": round((_cpu_s() - cpu0) / wall, 2)}
    timing = summary["link"]["timing"]
    t_link = timing["t0_monotonic"]  # the at_s of the link's and the witness's gaps count from here
    return {
        "machine": machine,
        "load": {"hogs": hogs, "seconds": seconds, "link": link, "scenario": str(scenario), "checkpoint": summary["checkpoint"]},
        "stale_state_trips": sum(name == "STALE_STATE" for _, name, _ in summary["link"]["fault_events"]),
        "fault_events": summary["link"]["fault_events"],
        "stale_state_gaps": _stale_gaps(raw["packet_gaps"], stalls, hw.watchdog_gap_s),
        "witness": {"stalls_over_4ms": len(stalls), "max_ms": round(max((s[1] for s in stalls), default=0.0) * 1e3, 2),
                    "first_stalls": [{"at_s": round(d - t_link, 3), "ms": round(late * 1e3, 2)} for d, late in stalls[:10]]},
        "link": {"scheduling": summary["link"]["scheduling"], "diagram_scheduling": summary["link"]["diagram_scheduling"],
                 **{k: v for k, v in timing.items() if k != "t0_monotonic"}},
        "emulator": {"scheduling": emu["scheduling"], "achieved_rate_hz": emu["achieved_rate_hz"], "resyncs": emu["resyncs"],
                     **{k: v for k, v in emu["timing"].items() if k != "t0_monotonic"}},
        "true_base_height_by_phase": _heights(np.asarray(emu["trace"]).reshape(-1, 3), raw["phase_starts"], hw),
        "phases": summary["phases"],
        "walk": {"survived": summary["survived"], "fall_time": summary["fall_time"],
                 **{k: summary["phases"].get("walk", {}).get(k) for k in ("mean_forward_speed", "commanded_forward_speed")}},
        "planner_latency_ms": {"p50": summary["planner_latency_ms_p50"], "p95": summary["planner_latency_ms_p95"],
                               "max": max(built.planner_system.latencies_ms, default=None) if built.planner_system else None},
        "realtime_factor": summary["realtime_factor"],
    }


def _stale_gaps(gaps: list, stalls: list, stale_s: float) -> dict:
    """Link receive gaps longer than stale_s, by side, and how many overlap a witness stall."""
    long = [(t, g, side) for t, g, side in gaps if g > stale_s]
    shared = sum(any(d < t + g and d + late > t for d, late in stalls) for t, g, _ in long)
    return {"total": len(long), **{side: sum(s == side for *_, s in long) for side in ("link", "robot")},
            "witness_stalled_too": shared}


def _heights(trace: np.ndarray, starts: dict, hw: Go1Hardware) -> dict:
    """Min and max true base height in each phase (the sit-down until its duration is over)."""
    names = [n for n in PHASES if n in starts]
    ends = [starts[n] for n in names[1:]] + [starts[names[-1]] + hw.sit_down.duration if names[-1] == "sit_down" else np.inf]
    out = {}
    for name, end in zip(names, ends):
        z = trace[(trace[:, 0] >= starts[name]) & (trace[:, 0] < end), 1]
        out[name] = {"min_m": round(float(z.min()), 4), "max_m": round(float(z.max()), 4)} if len(z) else {}
    return out
