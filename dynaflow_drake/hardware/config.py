"""Typed configuration of the Go1 hardware station: `robot: !Go1Hardware {...}` in a scenario.

A plain dataclass with a default for every field, so `pydrake.common.yaml.yaml_load_typed`
can load it as a tagged member of the scenario's `robot:` union. Values loaded from YAML
are checked by `validate()` (called by `make_hardware_station`), which raises
UserInputError naming the key.
"""


import dataclasses
import ipaddress
import math
import typing

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot.friction_compensation import FrictionCompensation

BASE_STATE_SOURCES = ("kinematic", "external")
LINKS = ("process", "thread")
AUTO = "auto"


def _per_leg(hip: float, thigh: float, calf: float) -> list[float]:
    return [hip, thigh, calf] * 4


@dataclasses.dataclass
class GainPhase:
    """A start or stop phase of the link: how long it takes and the motor gains it uses."""

    duration: float = 1.0
    kp: float = 80.0
    kd: float = 2.0


@dataclasses.dataclass
class SitDownPhase(GainPhase):
    """The stop phase: from the last target to `pose` (12 joint angles, FR FL RR RL x hip thigh calf)."""

    pose: list[float] = dataclasses.field(default_factory=lambda: _per_leg(0.0, 1.36, -2.65))


@dataclasses.dataclass
class WalkPhase:
    """Walking: the planner's targets, blended in from the stand pose over ramp_seconds, gains included.
    kp, kd None: Go1Config's (the gains the planner was trained with). Lasts until the station is closed."""

    ramp_seconds: float = 1.0
    kp: typing.Optional[float] = None
    kd: typing.Optional[float] = None


@dataclasses.dataclass
class Go1Hardware:
    """The Go1 over unitree_legged_sdk 3.8 LOWLEVEL UDP, with the safety layer's limits.

    Network: commands go to robot_ip:robot_port from a socket bound to local_ip:local_port;
    state packets are accepted only from robot_ip:robot_port. local_ip "auto" (the default)
    binds the one address of this computer that the kernel's routing table uses to reach
    robot_ip (e.g. 192.168.123.162 on the robot's wired network, 127.0.0.1 for an emulator on
    loopback), not 0.0.0.0: one interface only, so packets from other networks (Wi-Fi, VPN)
    never reach the socket, and the same config works on the robot and against the emulator.
    An explicit IPv4 address binds exactly that.
    """

    robot_ip: str = "192.168.123.10"
    robot_port: int = 8007
    local_ip: str = AUTO
    local_port: int = 8090
    rate_hz: float = 500.0
    # Watchdogs: no valid state for longer than watchdog_gap_s, or no fresh command from the
    # diagram for longer than command_timeout_s, latches damping.
    watchdog_gap_s: float = 0.010
    command_timeout_s: float = 0.1
    connect_timeout_s: float = 2.0
    # Phases (docs/hardware.md): stand up from the first measured pose to the stand pose
    # (Go1Config's nominal pose, the planner's u = 0), hold it, walk (the planner), and when the
    # station closes sit down to sit_down.pose; then one damping command.
    stand_up: GainPhase = dataclasses.field(default_factory=lambda: GainPhase(1.0))
    hold: GainPhase = dataclasses.field(default_factory=lambda: GainPhase(0.5))
    walk: WalkPhase = dataclasses.field(default_factory=WalkPhase)
    sit_down: SitDownPhase = dataclasses.field(default_factory=lambda: SitDownPhase(1.5))
    # Damping command (velocity loop only, target speed 0): tau = -damping_kd * dq.
    damping_kd: float = 1.0
    # Limits. Positions: the SDK's Safety::PositionLimit for the Go1 (go1_const.h), intersected
    # with the Go1Config joint limits. Velocities: the Go1's motor speed limits (Unitree URDF
    # joint velocity limits, 30.1 rad/s hip/thigh, 20.06 rad/s calf); a measured joint speed above
    # them latches damping, and no command with dq* beyond them is sent. Torques: Go1Config.torque_limit
    # times torque_limit_scale bound the motor PD torque predicted from the measured state.
    position_lower: list[float] = dataclasses.field(default_factory=lambda: _per_leg(-1.047, -0.663, -2.721))
    position_upper: list[float] = dataclasses.field(default_factory=lambda: _per_leg(1.047, 2.966, -0.837))
    velocity_limit: list[float] = dataclasses.field(default_factory=lambda: _per_leg(30.1, 30.1, 20.06))
    torque_limit_scale: float = 1.0
    # In the spirit of the SDK's PowerProtect: the measured mechanical power sum_i |tauEst_i dq_i|
    # above power_limit_w for power_trip_cycles consecutive cycles latches damping.
    power_limit_w: float = 1000.0
    power_trip_cycles: int = 5
    # Actions outside [-action_limit, action_limit] (or non-finite) are replaced by damping.
    action_limit: float = 1.0
    # The motors' feed-forward torque against dry joint friction, tau_ff = torque * tanh((q* - q) / band), sent
    # while the motors servo (robot.friction_compensation; None: tau_ff = 0).
    friction_compensation: typing.Optional[FrictionCompensation] = None
    # State estimation.
    base_state_source: str = "kinematic"
    foot_force_scale: float = 1.0
    contact_threshold: float = 20.0
    kinematic_velocity_weight: float = 0.2
    # A state packet with a valid CRC is still rejected as corrupted when a reading is outside what
    # the sensors can report: IMU quaternion norm off by more than quaternion_norm_tolerance, a joint
    # angle beyond one turn either way (no Go1 joint turns that far), a joint speed above
    # plausible_joint_speed (3x the motors' limit), gyro or accelerometer beyond a MEMS IMU's widest
    # full scale (2000 deg/s, 16 g).
    quaternion_norm_tolerance: float = 0.05
    plausible_joint_angle: float = 2.0 * math.pi
    plausible_joint_speed: float = 90.0
    plausible_angular_rate: float = 34.9
    plausible_acceleration: float = 157.0
    # Where the 500 Hz loop runs: "process" (its own process, started with `spawn`, talking to the
    # diagram through shared memory) or "thread" (a thread of the diagram's process, sharing its GIL).
    link: str = "process"
    # SCHED_FIFO priority asked for the link's process (1-99; 0: do not ask). Without the right
    # (root, CAP_SYS_NICE or an RLIMIT_RTPRIO) it runs SCHED_OTHER; the run's summary says which.
    realtime_priority: int = 80
    # Nice value asked for the diagram's process (all its threads: the simulator's, the planner's) while
    # the station runs, so that on a loaded computer it keeps real time; restored on close. Without the
    # right it stays as it was; the run's summary says which.
    diagram_nice: int = -10
    # Python's GIL switch interval while a "thread" link runs (default 5 ms would let a busy diagram
    # delay the 2 ms I/O loop by a whole watchdog gap).
    gil_switch_interval_s: float = 0.0005

    @property
    def period(self) -> float:
        """Seconds per send/receive cycle."""
        return 1.0 / self.rate_hz

    def validate(self, key: str = "robot") -> None:
        """Raise UserInputError naming `key.field` for any value out of its range."""
        for name in ("robot_ip", "local_ip"):
            if name == "local_ip" and self.local_ip == AUTO:
                continue
            try:
                ip = ipaddress.IPv4Address(getattr(self, name))
            except ValueError:
                want = "an IPv4 address" + (f" or {AUTO!r}" if name == "local_ip" else "")
                raise UserInputError(f"{key}.{name}: expected {want}, got {getattr(self, name)!r}") from None
            if name == "robot_ip" and (ip.is_unspecified or ip.is_multicast or ip == ipaddress.IPv4Address("255.255.255.255")):
                raise UserInputError(f"{key}.robot_ip: expected one robot's unicast address, got {self.robot_ip!r}")
        _check(key, "robot_port", self.robot_port, 1, 65535, integer=True)
        _check(key, "local_port", self.local_port, 0, 65535, integer=True)
        for name in ("rate_hz", "watchdog_gap_s", "command_timeout_s", "connect_timeout_s",
                     "power_limit_w", "action_limit", "foot_force_scale", "quaternion_norm_tolerance",
                     "plausible_joint_angle", "plausible_joint_speed", "plausible_angular_rate",
                     "plausible_acceleration", "gil_switch_interval_s"):
            _check(key, name, getattr(self, name), 0.0, math.inf, open_low=True)
        for name in ("damping_kd", "contact_threshold"):
            _check(key, name, getattr(self, name), 0.0, math.inf)
        for name in ("stand_up", "hold", "sit_down"):
            phase = getattr(self, name)
            for field in ("duration", "kp", "kd"):
                _check(key, f"{name}.{field}", getattr(phase, field), 0.0, math.inf)
        _check(key, "walk.ramp_seconds", self.walk.ramp_seconds, 0.0, math.inf)
        for field in ("kp", "kd"):
            if getattr(self.walk, field) is not None:
                _check(key, f"walk.{field}", getattr(self.walk, field), 0.0, math.inf)
        _check(key, "realtime_priority", self.realtime_priority, 0, 99, integer=True)
        _check(key, "diagram_nice", self.diagram_nice, -20, 19, integer=True)
        if self.link not in LINKS:
            raise UserInputError(f"{key}.link: expected one of {list(LINKS)}, got {self.link!r}")
        _check(key, "torque_limit_scale", self.torque_limit_scale, 0.0, 1.0, open_low=True)
        _check(key, "kinematic_velocity_weight", self.kinematic_velocity_weight, 0.0, 1.0, open_low=True)
        _check(key, "power_trip_cycles", self.power_trip_cycles, 1, math.inf, integer=True)
        if self.watchdog_gap_s < self.period:
            raise UserInputError(f"{key}.watchdog_gap_s: expected >= one cycle ({self.period:g} s), got {self.watchdog_gap_s}")
        for name in ("position_lower", "position_upper", "velocity_limit", "sit_down.pose"):
            values = self.sit_down.pose if name == "sit_down.pose" else getattr(self, name)
            if len(values) != 12 or not all(math.isfinite(v) for v in values):
                raise UserInputError(f"{key}.{name}: expected 12 finite numbers, got {values!r}")
        if not all(lo < hi for lo, hi in zip(self.position_lower, self.position_upper)):
            raise UserInputError(f"{key}.position_lower: expected each value below position_upper, got {self.position_lower} vs {self.position_upper}")
        if not all(v > 0 for v in self.velocity_limit):
            raise UserInputError(f"{key}.velocity_limit: expected 12 positive numbers, got {self.velocity_limit}")
        if self.friction_compensation is not None:
            self.friction_compensation.check(f"{key}.friction_compensation")
        if self.base_state_source not in BASE_STATE_SOURCES:
            raise UserInputError(f"{key}.base_state_source: expected one of {list(BASE_STATE_SOURCES)}, got {self.base_state_source!r}")


def _check(key, name, value, low, high, integer=False, open_low=False) -> None:
    kind = "an integer" if integer else "a number"
    ok = isinstance(value, int) if integer else isinstance(value, (int, float)) and math.isfinite(value)
    ok = ok and not isinstance(value, bool) and (value > low if open_low else value >= low) and value <= high
    if not ok:
        bounds = f"{'>' if open_low else '>='} {low}" + ("" if high == math.inf else f" and <= {high}")
        raise UserInputError(f"{key}.{name}: expected {kind} {bounds}, got {value!r}")
