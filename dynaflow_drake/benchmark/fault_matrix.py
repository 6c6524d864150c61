"""`dynaflow bench hardware --faults`: the hardware scenario against the emulator through the fault proxy, one run
per network fault, each judged by its rule.

Cases (CASES): 5 % packet loss, a 50 ms outage during the walk, 20 % duplicated packets, 10 % reordered packets,
5 % corrupted checksums, each way. Rules, from what the proxy saw (fault_proxy.judge) and the link's report:
- always: no servo command left the link more than `watchdog_gap_s` + one period after the last usable state
  it was given (0 stale commands), no command that reached the robot differed from one the link sent (0 corrupt
  commands applied), and after every gap in the usable states longer than `watchdog_gap_s` that began while it
  servoed, the link sent damping within `watchdog_gap_s` + one period (each + TIMING_MARGIN_S: the proxy's
  clock readings);
- a stale-state trip happens exactly when there was such a gap (one within the margin may go either way): the
  outage must trip it; the other faults keep the walk going unless their losses, or the machine's pauses,
  happened to make one (then the trip is the rule, not a failure);
- the fault was exercised: packets lost, duplicated, reordered (the link rejects the older states: `stale`) or
  corrupted (both ends reject them: `crc`).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from dynaflow_drake.benchmark.hardware import LOOPBACK, start_emulator, stop_emulator
from dynaflow_drake.hardware.fault_proxy import TIMING_MARGIN_S, FaultProxy, Faults, judge
from dynaflow_drake.robot.config import REPO_ROOT

TROT_SCENARIO = REPO_ROOT / "scenarios" / "hardware_trot.yaml"
CASES = {
    "loss 5 %": lambda t: Faults(loss=0.05, seed=1),
    "outage 50 ms": lambda t: Faults(outage=(t, 0.05)),
    "duplicated 20 %": lambda t: Faults(duplicate=0.2, seed=2),
    "reordered 10 %": lambda t: Faults(reorder=0.1, seed=3),
    "corrupted CRC 5 %": lambda t: Faults(corrupt=0.05, seed=4),
}
EMULATOR_SPARE_S = 900.0  # the emulator's own time limit beyond the run (building the diagram comes first)


def run_case(name: str, seconds: float, outage_at: float, scenario: Path = TROT_SCENARIO, overrides=()) -> dict:
    """One fault case: the scenario (its planner or controller) for `seconds` through the proxy; figures and verdict."""
    from dynaflow_drake.composition import runner  # pydrake: only for this bench
    from dynaflow_drake.composition.runnable import load_runnable  # pydrake: only for this bench
    from dynaflow_drake.composition.station import build_diagram  # pydrake: only for this bench

    faults = CASES[name](outage_at)
    with tempfile.TemporaryDirectory() as tmp:
        stats_path = Path(tmp) / "emulator.json"
        proc, port = start_emulator(stats_path, seconds + EMULATOR_SPARE_S)
        proxy = FaultProxy((LOOPBACK, port), faults)
        try:
            proxy.start()
            overrides = [f"robot.robot_ip={LOOPBACK}", f"robot.robot_port={proxy.address[1]}", "robot.local_port=0",
                         f"duration={seconds}", "stop_on_failure=false", "visualization.replay_html=false", "plots=false",
                         *overrides]
            built = build_diagram(load_runnable(scenario, overrides), progress=False)
            summary = runner.summarize(built, runner.simulate(built, progress=False))
        finally:
            proxy.close()
            emu = stop_emulator(proc, stats_path)
    hw = built.scenario.robot
    seen = judge(proxy.log, hw)
    link = summary["link"]
    trips = [e for e in link["fault_events"] if e[1] == "STALE_STATE"]
    return {"case": name, "faults": faults.__dict__, "proxy": seen | {"scheduling": proxy.scheduling},
            "fault_events": link["fault_events"], "link_scheduling": link["scheduling"],
            "link_rejected": {k: v for k, v in link["counters"].items() if k.startswith("rejected_") and v},
            "emulator": {k: emu[k] for k in ("scheduling", "achieved_rate_hz", "rejected")}
            | {k: emu["timing"].get(k) for k in ("missed_deadlines", "packet_gaps_over_10ms")},
            "walk_survived": summary["survived"], "verdict": verdict(name, seen, trips, link["counters"], emu, hw)}


def verdict(name: str, seen: dict, trips: list, counters: dict, emu: dict, hw) -> dict:
    """Each rule of the module docstring: rule -> passed."""
    limit = 1e3 * (hw.watchdog_gap_s + hw.period + TIMING_MARGIN_S)
    fates = seen["fates"]
    exercised = {"loss 5 %": fates.get("commands_lost", 0) + fates.get("states_lost", 0) > 0,
                 "outage 50 ms": fates.get("commands_outage", 0) + fates.get("states_outage", 0) > 0,
                 "duplicated 20 %": fates.get("commands_duplicated", 0) + fates.get("states_duplicated", 0) > 0,
                 "reordered 10 %": counters.get("rejected_stale", 0) > 0,
                 "corrupted CRC 5 %": counters.get("rejected_crc", 0) > 0 and emu["rejected"] > 0}[name]
    clear, any_gap = seen["clear_gaps"], seen["clear_gaps"] + seen["borderline_gaps"]
    return {"no stale servo command": seen["stale_servo_commands"] == 0,
            "no corrupt command applied": seen["corrupt_commands_applied"] == 0,
            "damping within one cycle past the limit": all(d is not None and d <= limit for d in seen["damping_after_gap_ms"]),
            "a stale-state trip exactly when a gap": (not clear or bool(trips)) and (not trips or any_gap > 0)
                                                     and (name != "outage 50 ms" or clear > 0),
            "fault exercised": exercised}


def bench_faults(seconds: float, outage_at: float, scenario: Path = TROT_SCENARIO, overrides=()) -> dict:
    """Every case of CASES (see run_case); `passed`: every rule of every case."""
    load_before = os.getloadavg()[0]
    cases = [run_case(name, seconds, outage_at, scenario, overrides) for name in CASES]
    return {"scenario": str(scenario), "seconds": seconds, "cases": cases,
            "loadavg_1min": [round(load_before, 2), round(os.getloadavg()[0], 2)],
            "passed": all(all(c["verdict"].values()) for c in cases)}
