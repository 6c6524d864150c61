"""The Go1 link in a process of its own: the 500 Hz loop never waits for the diagram's GIL.

`ProcessLink` has Go1Link's diagram-side methods. `start()` spawns (multiprocessing `spawn`:
the diagram's process holds JAX, which must not be forked) a process that binds the socket, asks
for SCHED_FIFO `realtime_priority` (falls back to SCHED_OTHER without the right, and says so in
`report()`), and runs Go1Link's loop with a `Mailbox` as its diagram side: the diagram writes
commands and reads states and status through shared memory, and neither side ever waits for the
other. The link process ignores Ctrl-C (the diagram's process handles it and closes the link),
stops cleanly (damping) on SIGTERM, and latches damping and exits if the diagram's process dies.
"""

from __future__ import annotations

import multiprocessing
import signal
import time

import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.hardware.mailbox import COMMAND_SIZE, Mailbox
from dynaflow_drake.hardware.safety import Desired, Fault, Phase, Report
from dynaflow_drake.hardware.timing import request_realtime
from dynaflow_drake.hardware.udp import COUNTERS, NUM_JOINTS, STATE_QUEUE_SECONDS, Go1Link, LinkStatus
from dynaflow_drake.robot.config import GO1, Go1Config

RUN, SIT_DOWN, STOP = 0, 1, 2  # requests from the diagram, in the command record
STATUS_SIZE = 4 + len(COUNTERS)  # phase, faults, invalid commands, sit-down done, counters
SPAWN_TIMEOUT_S = 60.0  # starting a Python process on a loaded machine can take seconds
CLOSE_TIMEOUT_S = 5.0
POLL_S = 0.001
PARENT_CHECK_CYCLES = 50
ORPHAN_DAMPING_S = 1.0  # damping sent after the diagram's process is gone, before the link exits


class _MailboxLink(Go1Link):
    """Go1Link whose diagram side is the mailbox; runs in the link's process."""

    def __init__(self, hw: Go1Hardware, cfg: Go1Config, mailbox: Mailbox):
        super().__init__(hw, cfg)
        self.mailbox, self.mode = mailbox, "process"
        self._request = RUN
        self._parent = multiprocessing.parent_process()
        self._orphaned: float | None = None

    def _command(self, now: float):
        rec = self.mailbox.command.read()  # None: torn on every try; keep the last one
        if rec is not None:
            self._desired = Desired(float(rec[0]), rec[4:]) if rec[1] else None
            self._estop, self._request = bool(rec[2]), int(rec[3])
        if self._request >= SIT_DOWN and not self._sitting:
            self.safety.sit_down(now)
            self._sitting = True
        if self._request == STOP:
            self._stop.set()
        return self._desired, self._estop

    def _deliver(self, now: float, low_state: np.ndarray) -> None:
        self.mailbox.put_state(now, low_state)

    def cycle(self, now: float):
        command = super().cycle(now)
        r = self.last_report
        self.mailbox.status.write([r.phase, int(r.faults), r.invalid_commands, self.sitting_done(),
                                   *(self.counters[k] for k in COUNTERS)])
        if self.timer.cycles % PARENT_CHECK_CYCLES == 0 and self._parent is not None and not self._parent.is_alive():
            if self._orphaned is None:
                self._orphaned = now
                self.safety.latch(now, Fault.STALE_COMMAND, "the diagram's process is gone")
            elif now - self._orphaned > ORPHAN_DAMPING_S:
                self._stop.set()
        return command


def _serve(hw: Go1Hardware, cfg: Go1Config, mailbox: Mailbox, conn) -> None:
    """The link process: bind, report the address, run until asked to stop, send the final report."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    link = _MailboxLink(hw, cfg, mailbox)
    signal.signal(signal.SIGTERM, lambda *_: link._stop.set())
    try:
        link.open()
    except UserInputError as e:
        conn.send(("error", str(e)))
        return
    link.scheduling = request_realtime(hw.realtime_priority)
    conn.send(("ready", link.local_address))
    try:
        if conn.recv() == "go":  # the diagram has stamped a fresh command (spawning took longer than the command timeout)
            link._run()
    finally:
        link.close()
        try:
            conn.send(("final", link.report()))
        except OSError:  # the diagram's process is gone
            pass


class ProcessLink:
    """The link's loop in a spawned process; Go1Link's diagram-side methods (see the module docstring)."""

    def __init__(self, hw: Go1Hardware, cfg: Go1Config = GO1):
        self.hw, self.cfg, self.clock = hw, cfg, time.monotonic  # CLOCK_MONOTONIC: the same clock in both processes
        self.mailbox = Mailbox(max(1, round(STATE_QUEUE_SECONDS * hw.rate_hz)), STATUS_SIZE)
        self._action: np.ndarray | None = None
        self._estop, self._request = False, RUN
        self._proc = self._conn = None
        self._address: tuple[str, int] | None = None
        self._final: dict = {}
        self._status = LinkStatus(Report(Phase.WAITING, Fault.NONE, 0, 0.0), {k: 0 for k in COUNTERS})
        self._sat_down = False

    @property
    def running(self) -> bool:
        return self._proc is not None

    @property
    def local_address(self) -> tuple[str, int]:
        return self._address

    def start(self) -> None:
        """Spawn the link process and wait until its socket is bound (UserInputError if it cannot bind)."""
        if self._proc is not None:
            return
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(self.hw, self.cfg, self.mailbox, child), name="go1-link", daemon=True)
        self._proc.start()
        child.close()
        try:
            if not self._conn.poll(SPAWN_TIMEOUT_S):
                raise RuntimeError(f"the link process did not start within {SPAWN_TIMEOUT_S:g} s")
            kind, value = self._conn.recv()
        except (EOFError, RuntimeError) as e:
            self._stop_process()
            raise RuntimeError(f"Go1 link process failed to start ({str(e) or 'it exited'}); when this runs from a script, its "
                               "entry point must be guarded by `if __name__ == \"__main__\":` (multiprocessing's spawn "
                               "imports the main module in the new process)") from None
        if kind == "error":
            self._stop_process()
            raise UserInputError(value)
        self._address = tuple(value)
        self._write_command()
        self._conn.send("go")

    def close(self) -> None:
        """Ask the link process to stop (it sends one damping command), keep its final report (idempotent)."""
        if self._proc is None:
            return
        self._request = STOP
        self._write_command()
        try:
            if self._conn.poll(CLOSE_TIMEOUT_S):
                self._final = self._conn.recv()[1]
        except EOFError:
            pass
        self._stop_process()

    def _stop_process(self) -> None:
        try:
            self._conn.send("stop")  # if it still waits for "go"
        except OSError:
            pass
        self._proc.join(CLOSE_TIMEOUT_S)
        if self._proc.is_alive():
            self._proc.terminate()  # SIGTERM: the loop stops and sends damping
            self._proc.join(CLOSE_TIMEOUT_S)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
        self._conn.close()
        self._proc = None

    def set_command(self, action: np.ndarray | None, estop: bool) -> None:
        """The planner's latest action (12; None: no planner, hold the pose) and the e-stop input, stamped now."""
        self._action = None if action is None else np.array(action, dtype=float)
        self._estop = bool(estop)
        self._write_command()

    def _write_command(self) -> None:
        rec = np.zeros(COMMAND_SIZE)
        rec[:4] = self.clock(), self._action is not None, self._estop, self._request
        if self._action is not None:
            rec[4:] = self._action if self._action.shape == (NUM_JOINTS,) else np.nan  # wrong size: invalid, as in Go1Link
        self.mailbox.command.write(rec)

    def request_sit_down(self) -> None:
        self._request = SIT_DOWN
        self._write_command()

    def sitting_done(self) -> bool:
        self.status()
        return self._sat_down

    def take_states(self) -> list[tuple[float, np.ndarray]]:
        if self._proc is not None and self._proc.exitcode is not None:
            raise RuntimeError(f"Go1 link process exited (code {self._proc.exitcode}); nothing has been sent to the robot since")
        return self.mailbox.take_states()

    def wait_for_state(self, timeout: float) -> bool:
        deadline = self.clock() + timeout
        while self.status().counters["accepted"] == 0:
            if self.clock() > deadline or self._proc is None or not self._proc.is_alive():
                return False
            time.sleep(POLL_S)
        return True

    def status(self) -> LinkStatus:
        rec = self.mailbox.status.read()
        if rec is not None:
            self._status = LinkStatus(Report(Phase(int(rec[0])), Fault(int(rec[1])), int(rec[2]), 0.0),
                                      dict(zip(COUNTERS, (int(v) for v in rec[4:]))))
            self._sat_down = bool(rec[3])
        return self._status

    def report(self) -> dict:
        """The link process's final report (after close), plus states the diagram never took."""
        return self._final | {"states_lost_in_mailbox": self.mailbox.lost}
