"""CLI: `dynaflow emulate` (a MuJoCo Go1 on UDP) and `dynaflow bench hardware`."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.hardware.emulator import Emulator, EmulatorConfig
from dynaflow_drake.hardware.timing import request_realtime
from dynaflow_drake.io import write_json_atomic


def register(subparsers, bench) -> None:
    d = EmulatorConfig()
    emulate = subparsers.add_parser("emulate", help="run a MuJoCo Go1 that speaks the Go1 LOWLEVEL UDP protocol (loopback by default)")
    emulate.add_argument("--host", default=d.host, help=f"address to bind (default {d.host})")
    emulate.add_argument("--port", type=int, default=d.port, help=f"UDP port to bind, 0 picks a free one (default {d.port}, the robot's)")
    emulate.add_argument("--rate-hz", type=float, default=d.rate_hz, help="physics steps per second (real time)")
    emulate.add_argument("--seconds", type=float, default=d.seconds, help="stop after this long (0: until Ctrl-C)")
    emulate.add_argument("--stop-kd", type=float, default=d.stop_kd, help="damping of motors not in servo mode (N m s/rad)")
    emulate.add_argument("--foot-force-scale", type=float, default=d.foot_force_scale, help="newtons per footForce count")
    emulate.add_argument("--realtime-priority", type=int, default=d.realtime_priority,
                         help=f"SCHED_FIFO priority to ask for, 0: do not ask (default {d.realtime_priority}; without the right it runs SCHED_OTHER)")
    emulate.add_argument("--stats-out", type=Path, help="write the run's timing statistics (JSON) here")
    emulate.set_defaults(func=_emulate)

    hw = bench.add_parser("hardware", help="fuzz the state receiver, time the watchdog and the emulator loop; "
                                           "--load N: the emulated trot under N CPU hogs (loopback only)")
    hw.add_argument("--packets", type=int, default=100_000, help="fuzz packets to send")
    hw.add_argument("--watchdog-trials", type=int, default=20)
    hw.add_argument("--emulator-seconds", type=float, default=10.0)
    hw.add_argument("--load", type=int, default=None, metavar="N",
                    help="instead: run scenarios/hardware_trot.yaml against the emulator while N CPU-hog processes run")
    hw.add_argument("--faults", action="store_true",
                    help="run scenarios/hardware_trot.yaml through a fault proxy, once per network fault (loss, outage, "
                         "duplicates, reordering, corrupt CRCs), and judge each by its rule (benchmark/fault_matrix.py)")
    hw.add_argument("--seconds", type=float, default=60.0, help="with --load or --faults: length of a run (default 60)")
    hw.add_argument("--link", choices=("process", "thread"), default="process", help="with --load: robot.link of the run")
    hw.add_argument("--out", type=Path, help="also write the figures (JSON) here")
    hw.set_defaults(func=_bench)


def _emulate(args) -> int:
    if not (args.rate_hz > 0 and args.seconds >= 0 and args.stop_kd >= 0 and args.foot_force_scale > 0 and 0 <= args.port <= 65535
            and 0 <= args.realtime_priority <= 99):
        raise UserInputError("dynaflow emulate: expected --rate-hz > 0, --seconds >= 0, --stop-kd >= 0, --foot-force-scale > 0, "
                             "0 <= --port <= 65535, 0 <= --realtime-priority <= 99")
    ecfg = EmulatorConfig(host=args.host, port=args.port, rate_hz=args.rate_hz, seconds=args.seconds,
                          stop_kd=args.stop_kd, foot_force_scale=args.foot_force_scale, realtime_priority=args.realtime_priority)
    try:
        emu = Emulator(ecfg)
    except OSError as e:
        raise UserInputError(f"dynaflow emulate: cannot bind --host {args.host} --port {args.port} ({e.strerror})") from None
    signal.signal(signal.SIGTERM, _interrupt)
    host, port = emu.address
    scheduling = request_realtime(ecfg.realtime_priority)
    print(f"dynaflow emulate: listening on {host}:{port}", flush=True)
    try:
        stats = {"scheduling": scheduling} | emu.run()
    finally:
        emu.close()
    if args.stats_out:
        write_json_atomic(args.stats_out, stats)
    summary = {k: v for k, v in stats.items() if k not in ("final_state", "trace")}
    print(json.dumps(summary), flush=True)
    return 0


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _bench(args) -> int:
    from dynaflow_drake.benchmark.hardware import run  # not at CLI startup: only for this command
    from dynaflow_drake.benchmark.load_test import bench_load  # not at CLI startup: only for this command
    from dynaflow_drake.benchmark.fault_matrix import bench_faults  # not at CLI startup: only for this command

    if args.packets < 1 or args.watchdog_trials < 1 or args.emulator_seconds <= 0 or args.seconds <= 0 or (args.load or 0) < 0:
        raise UserInputError("dynaflow bench hardware: expected --packets >= 1, --watchdog-trials >= 1, --emulator-seconds > 0, "
                             "--load >= 0, --seconds > 0")
    if args.load is not None and args.faults:
        raise UserInputError("dynaflow bench hardware: --load and --faults are separate runs; pass one of them")
    if args.load is not None:
        figures = bench_load(args.load, args.seconds, args.link)
    elif args.faults:
        figures = bench_faults(args.seconds, outage_at=args.seconds / 2)
    else:
        figures = run(args.packets, args.watchdog_trials, args.emulator_seconds)
    if args.out:
        write_json_atomic(args.out, figures)
    print(json.dumps(figures, indent=2), file=sys.stdout)
    return 1 if args.faults and not figures["passed"] else 0
