"""The safety layer between the planner and the wire: one pure step per 500 Hz cycle.

`SafetyLayer.step(now, measured, command, estop)` turns the last measured motor state and the
planner's desired action into the motor command to send, plus flags. It is used by the UDP
link and by the tests; it touches no socket and no clock of its own.

Per cycle, in order:
- no valid state yet: damping (the robot answers commands with state, so something is sent);
- latched faults (damping until restart): e-stop; no valid state for longer than
  `watchdog_gap_s`; no fresh command for longer than `command_timeout_s`; a measured joint
  speed above `velocity_limit`; measured power sum |tauEst dq| above `power_limit_w` for
  `power_trip_cycles` cycles in a row (the SDK's PowerProtect looks at the measured power too);
- a non-finite or out-of-range action is replaced by damping for that cycle, counted and logged;
- otherwise the target of the phase, timed from the first measured state: STAND_UP blends
  (smoothstep) from the first measured pose to the stand pose (Go1Config's nominal pose, u = 0);
  HOLD keeps the stand pose; WALK blends to q* = Go1Config.action_to_target(u) over
  `walk.ramp_seconds` (gains too) and then tracks it; after `sit_down(now)` SIT_DOWN blends from
  the last target and gains to `sit_down.pose` and its gains. The target is clamped to the position limits and moved so
  that the motor PD torque predicted from the measured state stays within the torque limits;
  Kp, Kd from the phase, dq* = 0, tau_ff = 0, or with `friction_compensation` the feed-forward torque against
  the joints' dry friction towards q* (robot.friction_compensation), counted in that torque limit.
"""

from __future__ import annotations

import dataclasses
import enum
import logging

import numpy as np

from dynaflow_drake.hardware.codec import POS_STOP_F, SERVO_MODE
from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.robot import friction_compensation
from dynaflow_drake.robot.config import GO1, Go1Config

log = logging.getLogger(__name__)
NUM_JOINTS = 12
LOG_EVERY = 500  # invalid commands between two log lines after the first (1 s of them at 500 Hz)


class Phase(enum.IntEnum):
    """What the layer is doing this cycle."""

    WAITING = 0  # no valid state yet: damping
    STAND_UP = 1  # from the first measured pose to the stand pose
    HOLD = 2  # holding the stand pose
    WALK = 3  # blending to, then tracking, the planner's targets
    SIT_DOWN = 4  # from the last target to the sit-down pose, then holding it
    DAMPING = 5  # a latched fault (or an invalid command, for that cycle)


class Fault(enum.IntFlag):
    """Reasons for damping. All but INVALID_COMMAND latch until restart."""

    NONE = 0
    STALE_STATE = 1
    STALE_COMMAND = 2
    ESTOP = 4
    POWER = 8
    OVERSPEED = 16
    INVALID_COMMAND = 32


LATCHING = Fault.STALE_STATE | Fault.STALE_COMMAND | Fault.ESTOP | Fault.POWER | Fault.OVERSPEED


@dataclasses.dataclass(frozen=True)
class Measured:
    """The last valid motor state (12 joints) and the monotonic time it arrived."""

    time: float
    q: np.ndarray
    dq: np.ndarray
    tau_est: np.ndarray


@dataclasses.dataclass(frozen=True)
class Desired:
    """The planner's action (12, in [-1, 1]) and the monotonic time the diagram last wrote it."""

    time: float
    action: np.ndarray


@dataclasses.dataclass(frozen=True)
class MotorCommand:
    """Per-joint motor command (12 each), in the units of the SDK's MotorCmd."""

    mode: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    tau: np.ndarray
    kp: np.ndarray
    kd: np.ndarray

    @property
    def is_damping(self) -> bool:
        return bool(np.all(self.kp == 0.0) and np.all(self.q == POS_STOP_F))


@dataclasses.dataclass(frozen=True)
class Report:
    """What the step decided: the phase, the faults (latched | this cycle) and counters."""

    phase: Phase
    faults: Fault
    invalid_commands: int
    power_w: float


def _smoothstep(x: float) -> float:
    """3x^2 - 2x^3 on [0, 1]: zero slope at both ends."""
    x = min(1.0, max(0.0, x))
    return x * x * (3.0 - 2.0 * x)


def _blend(a: np.ndarray, b: np.ndarray, s: float) -> np.ndarray:
    return a + s * (b - a)


def damping_command(hw: Go1Hardware) -> MotorCommand:
    """Velocity loop only with zero target speed: tau = -damping_kd * dq on every joint."""
    z = np.zeros(NUM_JOINTS)
    return MotorCommand(np.full(NUM_JOINTS, SERVO_MODE), np.full(NUM_JOINTS, POS_STOP_F), z, z,
                        z, np.full(NUM_JOINTS, hw.damping_kd))


class SafetyLayer:
    """Per-cycle safety logic; holds only its own memory (latched faults, held pose, counters)."""

    def __init__(self, hw: Go1Hardware, cfg: Go1Config = GO1):
        self.hw, self.cfg = hw, cfg
        self.lower = np.maximum(np.asarray(hw.position_lower), np.asarray(cfg.joint_lower))
        self.upper = np.minimum(np.asarray(hw.position_upper), np.asarray(cfg.joint_upper))
        self.torque_limit = hw.torque_limit_scale * np.asarray(cfg.torque_limit)
        self.velocity_limit = np.asarray(hw.velocity_limit)
        self.damping = damping_command(hw)
        self.compensation = None if hw.friction_compensation is None else hw.friction_compensation.compensation()
        self.latched = Fault.NONE
        self.events: list[tuple[float, str, str]] = []  # (time, fault, why) of each latch, in order
        self.invalid_commands = 0
        self.q_stand = np.asarray(cfg.action_to_target(np.zeros(NUM_JOINTS)), dtype=float)
        self.q_sit = np.asarray(hw.sit_down.pose, dtype=float)
        walk = hw.walk
        self.walk_gains = (cfg.kp if walk.kp is None else walk.kp, cfg.kd if walk.kd is None else walk.kd)
        self.t_start: float | None = None  # the first measured state: the phases are timed from here
        self.t_sit: float | None = None
        self._q_start: np.ndarray | None = None
        self._q_last: np.ndarray | None = None  # the last servo target and gains, where a sit-down starts
        self._gains_last = (0.0, 0.0)
        self._sit_from: tuple | None = None
        self._over_power = 0

    def step(self, now: float, measured: Measured | None, desired: Desired | None, estop: bool) -> tuple[MotorCommand, Report]:
        """The command to send at monotonic time `now`, and why."""
        if estop:
            self.latch(now, Fault.ESTOP, "e-stop")
        if measured is None:
            return self.damping, self._report(Phase.WAITING if not self.latched else Phase.DAMPING, Fault.NONE, 0.0)
        if self.t_start is None:
            self.t_start = now
            self._q_start = np.clip(measured.q, self.lower, self.upper)
        gap = now - measured.time
        if gap > self.hw.watchdog_gap_s:
            self.latch(now, Fault.STALE_STATE, f"no valid state for {gap * 1e3:.1f} ms")
        if desired is not None and now - desired.time > self.hw.command_timeout_s:
            self.latch(now, Fault.STALE_COMMAND, f"no command from the diagram for {(now - desired.time) * 1e3:.0f} ms")
        fast = np.abs(measured.dq) > self.velocity_limit
        if fast.any():
            self.latch(now, Fault.OVERSPEED, f"joint speed {np.abs(measured.dq).max():.1f} rad/s over the limit (joints {np.flatnonzero(fast).tolist()})")
        power = float(np.sum(np.abs(measured.tau_est * measured.dq)))
        self._over_power = self._over_power + 1 if power > self.hw.power_limit_w else 0
        if self._over_power >= self.hw.power_trip_cycles:
            self.latch(now, Fault.POWER, f"power {power:.0f} W over {self.hw.power_limit_w:.0f} W for {self._over_power} cycles")
        if self.latched:
            return self.damping, self._report(Phase.DAMPING, Fault.NONE, power)

        if self.t_sit is not None:
            phase, q_target, kp, kd = self._sitting(now)
        else:
            if desired is None:
                q_des = self.q_stand
            elif self._valid_action(desired.action):
                q_des = self.cfg.action_to_target(np.asarray(desired.action, dtype=float))
            else:
                return self._invalid(desired.action, power)
            phase, q_target, kp, kd = self._starting(now - self.t_start, q_des)
        cmd = self._servo(q_target, measured, kp, kd)
        if not self._sendable(cmd):
            return self._invalid(desired.action if desired else None, power)
        self._q_last, self._gains_last = q_target, (kp, kd)
        return cmd, self._report(phase, Fault.NONE, power)

    def sit_down(self, now: float) -> None:
        """Start the sit-down phase at `now` from the last servo target (none yet: nothing to sit down from)."""
        if self.t_sit is None and self._q_last is not None:
            self.t_sit, self._sit_from = now, (self._q_last, *self._gains_last)

    def sitting_done(self, now: float) -> bool:
        """After sit_down(): True once the phase has run its duration, or when there is none to run (no servo, a fault)."""
        return bool(self.latched) or self.t_sit is None or now - self.t_sit >= self.hw.sit_down.duration

    def phase_starts(self) -> dict[str, float]:
        """Monotonic start time of each phase reached so far (sit-down only once requested)."""
        if self.t_start is None:
            return {}
        su, hold = self.hw.stand_up.duration, self.hw.hold.duration
        out = {"stand_up": self.t_start, "hold": self.t_start + su, "walk": self.t_start + su + hold}
        return out | ({"sit_down": self.t_sit} if self.t_sit is not None else {})

    def _starting(self, t: float, q_des: np.ndarray):
        """(phase, target, kp, kd) at time t after the first state."""
        su, hold, walk = self.hw.stand_up, self.hw.hold, self.hw.walk
        if t < su.duration:
            return Phase.STAND_UP, _blend(self._q_start, self.q_stand, _smoothstep(t / su.duration)), su.kp, su.kd
        t -= su.duration
        if t < hold.duration:
            return Phase.HOLD, self.q_stand, hold.kp, hold.kd
        t -= hold.duration
        a = min(1.0, t / walk.ramp_seconds) if walk.ramp_seconds > 0 else 1.0
        kp, kd = self.walk_gains
        return Phase.WALK, _blend(self.q_stand, q_des, a), hold.kp + a * (kp - hold.kp), hold.kd + a * (kd - hold.kd)

    def _sitting(self, now: float):
        sit = self.hw.sit_down
        s = _smoothstep((now - self.t_sit) / sit.duration) if sit.duration > 0 else 1.0
        q, kp, kd = self._sit_from
        return Phase.SIT_DOWN, _blend(q, self.q_sit, s), kp + s * (sit.kp - kp), kd + s * (sit.kd - kd)

    def _servo(self, q_target: np.ndarray, m: Measured, kp: float, kd: float) -> MotorCommand:
        dq_target = np.zeros(NUM_JOINTS)
        q = np.clip(q_target, self.lower, self.upper)
        tau_ff = np.zeros(NUM_JOINTS)
        if kp > 0.0:  # move q* so that the motor's torque, predicted from the measured state, is within limits
            if self.compensation is not None:
                tau_ff = friction_compensation.torque(self.compensation, q, np.asarray(m.q, float))
            other = kd * (dq_target - m.dq) + tau_ff
            torque = np.clip(kp * (q - m.q) + other, -self.torque_limit, self.torque_limit)
            q = np.clip(m.q + (torque - other) / kp, self.lower, self.upper)
        return MotorCommand(np.full(NUM_JOINTS, SERVO_MODE), q, dq_target, tau_ff,
                            np.full(NUM_JOINTS, kp), np.full(NUM_JOINTS, kd))

    def _valid_action(self, u) -> bool:
        u = np.asarray(u)
        return u.shape == (NUM_JOINTS,) and bool(np.all(np.isfinite(u))) and bool(np.all(np.abs(u) <= self.hw.action_limit))

    def _sendable(self, c: MotorCommand) -> bool:
        arrays = (c.q, c.dq, c.tau, c.kp, c.kd)
        return (all(np.all(np.isfinite(a)) for a in arrays) and bool(np.all((c.q >= self.lower) & (c.q <= self.upper)))
                and bool(np.all(np.abs(c.dq) <= self.velocity_limit)) and bool(np.all(np.abs(c.tau) <= self.torque_limit)))

    def _invalid(self, action, power: float) -> tuple[MotorCommand, Report]:
        self.invalid_commands += 1
        n = self.invalid_commands
        if n == 1 or n % LOG_EVERY == 0:
            log.warning("safety: invalid command replaced by damping (%d so far): %s", n, np.asarray(action).tolist() if action is not None else None)
        return self.damping, self._report(Phase.DAMPING, Fault.INVALID_COMMAND, power)

    def latch(self, now: float, fault: Fault, why: str) -> None:
        """Damping until restart, for `why` (logged once per fault)."""
        if not self.latched & fault:
            log.error("safety: %s -> damping until restart (%s)", fault.name, why)
            self.events.append((now, fault.name, why))
        self.latched |= fault

    def _report(self, phase: Phase, extra: Fault, power: float) -> Report:
        return Report(phase, self.latched | extra, self.invalid_commands, power)
