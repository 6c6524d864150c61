"""The Go1 hardware interface as a Drake LeafSystem (the wire and the safety layer run in the link's loop).

Inputs: `action` (12, DynaFlow action in [-1, 1]), `estop` (1; > 0.5 latches damping), and
`base_state` (13; only with base_state_source "external"). Outputs: `low_state` (50, layout
robot.low_level.LOW_STATE), `state_estimated` (37), `hardware_status` (STATUS). Every output
depends on discrete state only, so the system has no direct feedthrough.

Events, all at the link's rate: a publish event hands the current action and e-stop to the
link; a discrete update takes the states received since the last update and runs the
estimator on each. The initialization event starts the link and waits up to
`connect_timeout_s` for the first valid state, so the outputs are measured values from t = 0.
The diagram must run in real time: an update that finds context time ahead of the wall clock by
more than `command_timeout_s` raises. `close()` sits the robot down (`sit_down`, while the diagram
keeps the link's command watchdog fed) and then stops the link. The initialization also moves every
object the process holds to Python's permanent GC generation (gc.freeze): a full collection of a
process with Drake and JAX loaded takes ~0.2 s, longer than the command timeout; frozen, only what the
run allocates is scanned; and it asks for nice `diagram_nice` for the process's threads (restored on close),
so that the simulator and the planner keep real time on a loaded computer.
"""

from __future__ import annotations

import gc
import time
import weakref

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.hardware.estimator import BASE_STATE_DIM, KinematicEstimator, external_state
from dynaflow_drake.hardware.link_process import ProcessLink
from dynaflow_drake.hardware.timing import request_nice, restore_nice
from dynaflow_drake.hardware.udp import Go1Link
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import GO1, Go1Config
from dynaflow_drake.robot.low_level import LOW_STATE_SIZE

ESTOP_THRESHOLD = 0.5  # docs/CONTRACTS.md: estop > 0.5 stops
STATUS = {"phase": 0, "faults": 1, "invalid_commands": 2, "accepted_states": 3, "rejected_packets": 4, "sent_damping": 5}
STATUS_SIZE = len(STATUS)
_LOW = slice(0, LOW_STATE_SIZE)
_X = slice(_LOW.stop, _LOW.stop + S.STATE_DIM)
_T = _X.stop  # arrival time (link clock) of the last state used
_STATUS = slice(_T + 1, _T + 1 + STATUS_SIZE)
SIT_DOWN_MARGIN_S = 1.0  # close() waits this much longer than sit_down.duration for the link to finish


class Go1HardwareInterface(LeafSystem):
    """The Go1 over UDP, see the module docstring. One context per process (it owns a socket)."""

    def __init__(self, hw: Go1Hardware, cfg: Go1Config = GO1, link: Go1Link | ProcessLink | None = None):
        super().__init__()
        hw.validate()
        self.hw, self.cfg = hw, cfg
        self.link = link or (ProcessLink if hw.link == "process" else Go1Link)(hw, cfg)
        weakref.finalize(self, self.link.close)
        self._estimator = KinematicEstimator(hw, cfg) if hw.base_state_source == "kinematic" else None
        self._action = self.DeclareVectorInputPort("action", S.ACTION_DIM)
        self._estop = self.DeclareVectorInputPort("estop", 1)
        self._base = self.DeclareVectorInputPort("base_state", BASE_STATE_DIM) if self._estimator is None else None
        self._xd = self.DeclareDiscreteState(np.zeros(_STATUS.stop))
        self._wall_start = 0.0  # link clock at context time 0, set when the link starts
        self.link_started_at: float | None = None  # context time of the first state (starting the link takes a while)
        self._last_command: tuple[np.ndarray | None, bool] = (None, False)
        self.diagram_scheduling: str | None = None  # what diagram_nice got, in words
        self._nice_before: dict[int, int] | None = None  # thread id: nice value before the run
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(hw.period, 0.0, self._update)
        self.DeclarePeriodicPublishEvent(hw.period, 0.0, self._publish)
        deps = {self.xd_ticket()}
        for name, size, part in (("low_state", LOW_STATE_SIZE, _LOW), ("state_estimated", S.STATE_DIM, _X),
                                 ("hardware_status", STATUS_SIZE, _STATUS)):
            self.DeclareVectorOutputPort(name, size, self._output(part), prerequisites_of_calc=deps)

    def close(self) -> None:
        """Sit down (at most sit_down.duration + SIT_DOWN_MARGIN_S), then stop the link: one damping command goes out."""
        if self.link.running:
            self.link.request_sit_down()
            deadline = self.link.clock() + self.hw.sit_down.duration + SIT_DOWN_MARGIN_S
            while not self.link.sitting_done() and self.link.clock() < deadline:
                self.link.set_command(*self._last_command)  # fresh, so the command watchdog stays quiet
                self.link.take_states()
                time.sleep(self.hw.period)
        self.link.close()
        if self._nice_before is not None:
            restore_nice(self._nice_before)
            self._nice_before = None

    def link_report(self) -> dict:
        """The link's report (after close): timing, scheduling, counters, and the phase starts and
        fault events in context time."""
        report = dict(self.link.report())
        report["diagram_scheduling"] = self.diagram_scheduling
        report["phase_starts"] = {k: round(t - self._wall_start, 4) for k, t in report.get("phase_starts", {}).items()}
        report["fault_events"] = [[round(t - self._wall_start, 4), name, why] for t, name, why in report.get("fault_events", [])]
        return report

    def _output(self, part: slice):
        def calc(context, output: BasicVector) -> None:
            output.SetFromVector(context.get_discrete_state(self._xd).get_value()[part])
        return calc

    def _initialize(self, context, discrete_state) -> None:
        if self._base is not None and not self._base.HasValue(context):
            raise RuntimeError("Go1HardwareInterface: base_state_source is 'external' but the `base_state` input is not connected")
        gc.freeze()
        if self._nice_before is None:
            self.diagram_scheduling, self._nice_before = request_nice(self.hw.diagram_nice)
        # Context time 0 is now: the simulator's real-time pacing starts before the initialization events,
        # so the time spent starting the link is time the diagram is behind, never ahead.
        self._wall_start = self.link.clock() - context.get_time()
        self._publish(context)  # the first action and e-stop are in place before the link's first cycle
        self.link.start()
        if not self.link.wait_for_state(self.hw.connect_timeout_s):
            bound = self.link.local_address
            self.link.close()
            raise RuntimeError(
                f"Go1HardwareInterface: no valid LowState from {self.hw.robot_ip}:{self.hw.robot_port} within "
                f"{self.hw.connect_timeout_s} s (counters {self.link.status().counters}); is the robot on, in low-level mode, "
                f"and does it reach this computer at {bound[0]}:{bound[1]}?")
        self.link_started_at = self.link.clock() - self._wall_start
        self._update(context, discrete_state, first=True)

    def _publish(self, context) -> None:
        action = np.asarray(self._action.Eval(context)) if self._action.HasValue(context) else None
        estop = bool(self._estop.HasValue(context) and self._estop.Eval(context)[0] > ESTOP_THRESHOLD)
        self._last_command = (action, estop)
        self.link.set_command(action, estop)

    def _update(self, context, discrete_state, first: bool = False) -> None:
        ahead = context.get_time() - (self.link.clock() - self._wall_start)
        if ahead > self.hw.command_timeout_s:
            raise RuntimeError(f"Go1HardwareInterface: the diagram runs {ahead:.2f} s ahead of the wall clock; run it in real "
                               "time (hardware_simulator_config: target_realtime_rate 1.0)")
        xd = context.get_discrete_state(self._xd).get_value().copy()
        for t, low in self.link.take_states():
            if self._estimator is not None:
                xd[_X] = self._estimator.initial(low) if first else self._estimator.update(xd[_X], low, t - xd[_T])
            first = False
            xd[_LOW], xd[_T] = low, t
        if self._base is not None:
            xd[_X] = external_state(self._base.Eval(context), xd[_LOW])
        status = self.link.status()
        counters, report = status.counters, status.report
        xd[_STATUS] = (report.phase, int(report.faults), report.invalid_commands, counters["accepted"],
                       sum(v for k, v in counters.items() if k.startswith("rejected_")), counters["sent_damping"])
        discrete_state.get_mutable_vector(self._xd).SetFromVector(xd)
