"""A MuJoCo Go1 that speaks the LOWLEVEL UDP protocol: `dynaflow emulate`.

Physics: the project's Go1 model (load_model) at `1 / rate_hz` seconds per step. Each step
applies the latest received LowCmd with the motor law
tau = Kp (q* - q) + Kd (dq* - dq) + tau_ff, clipped to the model's torque limits, where
q* = PosStopF drops the position term and dq* = VelStopF the velocity term; a motor in any
mode other than servo (0x0A), e.g. damping 0x00, gives tau = -stop_kd dq. The robot stays
frozen in its keyframe until the first valid LowCmd arrives (like a robot held until its
controller connects); after that it runs in real time whether or not commands keep coming
(the last command stays applied). Every valid LowCmd is answered at once with a LowState of
the latest step, sent to the command's source address, as the robot does.

The loop records its timing (timing.LoopTimer: step lateness, missed deadlines, and gaps between
the states it sends, each put down to the emulator pausing or to the link not asking) and a trace
of the true base height, so that a load test can tell the controller's faults from its own;
`dynaflow emulate` asks for SCHED_FIFO for it.
"""

from __future__ import annotations

import collections
import dataclasses
import math
import select
import socket
import time

import mujoco
import numpy as np

from dynaflow_drake.hardware import codec
from dynaflow_drake.hardware.config import Go1Hardware
from dynaflow_drake.hardware.timing import LoopTimer
from dynaflow_drake.hardware.udp import GAP_CYCLES, RECV_BYTES
from dynaflow_drake.physics import instability
from dynaflow_drake.physics.model import foot_contact_forces, foot_geom_ids, keyframe_state, load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import GO1, Go1Config

NUM_JOINTS = 12
_INT16 = (-(1 << 15), (1 << 15) - 1)
_TICK_WRAP = 1 << 32
TRACE_EVERY = 10  # steps between two samples of the height trace
TRACE_LENGTH = 1 << 16  # samples kept (22 min at 500 Hz)


@dataclasses.dataclass
class EmulatorConfig:
    """Where the emulator listens and how its motors behave."""

    host: str = "127.0.0.1"
    port: int = 8007
    rate_hz: float = 500.0
    seconds: float = 0.0  # 0: until interrupted
    stop_kd: float = 1.0  # damping of a motor that is not in servo mode, N m s/rad
    foot_force_scale: float = 1.0  # newtons per footForce count (Go1Hardware.foot_force_scale must match)
    max_late_steps: int = 5  # steps the loop may run back to back to catch up before it restarts its schedule
    realtime_priority: int = 80  # SCHED_FIFO priority `dynaflow emulate` asks for (0: do not ask)


class EmulatedGo1:
    """The physics half of the emulator: apply(LowCmd), step(), low_state(). No sockets, no clock."""

    def __init__(self, cfg: Go1Config = GO1, timestep: float = 1.0 / EmulatorConfig.rate_hz,
                 stop_kd: float = EmulatorConfig.stop_kd, foot_force_scale: float = EmulatorConfig.foot_force_scale,
                 x0: np.ndarray | None = None):
        m = load_model(cfg)
        m.opt.timestep = timestep
        m.actuator_gainprm[:, 0] = 1.0  # ctrl carries Kp q* + Kd dq* + tau_ff; biasprm the -Kp q - Kd dq
        m.actuator_ctrllimited[:] = 0
        self._m, self._d = m, mujoco.MjData(m)
        self.stop_kd, self.foot_force_scale = stop_kd, foot_force_scale
        self._feet = foot_geom_ids(m)
        x0 = keyframe_state(cfg) if x0 is None else np.asarray(x0, dtype=float)
        self._d.qpos[:], self._d.qvel[:] = x0[: S.NQ], x0[S.NQ :]
        mujoco.mj_forward(m, self._d)
        self._accel = -m.opt.gravity.copy()  # specific force at rest, world frame
        self.physics_warnings = 0
        self._ddq = np.zeros(NUM_JOINTS)
        self.apply(codec.LowCmd())  # InitCmdData: no position or velocity loop, no torque

    @property
    def state(self) -> np.ndarray:
        """The true 37-d state."""
        return np.concatenate([self._d.qpos, self._d.qvel])

    @property
    def time(self) -> float:
        return self._d.time

    def apply(self, cmd: codec.LowCmd) -> None:
        """Set the motor law of the 12 joints from a LowCmd (held until the next apply)."""
        j = slice(0, NUM_JOINTS)
        servo = cmd.mode[j] == codec.SERVO_MODE
        pos = servo & (cmd.q[j] != codec.POS_STOP_F)
        vel = servo & (cmd.dq[j] != codec.VEL_STOP_F)
        kp = np.where(pos, cmd.kp[j], 0.0)
        kd = np.where(vel, cmd.kd[j], np.where(servo, 0.0, self.stop_kd))
        self._m.actuator_biasprm[:, 1] = -kp
        self._m.actuator_biasprm[:, 2] = -kd
        self._d.ctrl[:] = kp * np.where(pos, cmd.q[j], 0.0) + kd * np.where(vel, cmd.dq[j], 0.0) + np.where(servo, cmd.tau[j], 0.0)

    def step(self) -> None:
        """One physics step (`physics_warnings` counts the steps on which MuJoCo warned: physics.instability)."""
        d = self._d
        v_before, dq_before = d.qvel[:3].copy(), d.qvel[6:].copy()
        self.physics_warnings += bool(instability.step(self._m, d))
        dt = self._m.opt.timestep
        self._accel = (d.qvel[:3] - v_before) / dt - self._m.opt.gravity
        self._ddq = (d.qvel[6:] - dq_before) / dt

    def foot_forces(self) -> np.ndarray:
        """Normal contact force on each foot (N), FR, FL, RR, RL."""
        return foot_contact_forces(self._m, self._d, self._feet)

    def low_state(self) -> codec.LowState:
        """What the robot would report now."""
        d = self._d
        quat = d.qpos[3:7].copy()
        body_accel = np.empty(3)
        mujoco.mju_rotVecQuat(body_accel, self._accel, quat * np.array([1.0, -1.0, -1.0, -1.0]))
        s = codec.LowState()
        j = slice(0, NUM_JOINTS)
        s.mode[j] = codec.SERVO_MODE
        s.q[j] = s.q_raw[j] = d.qpos[7:]
        s.dq[j] = s.dq_raw[j] = d.qvel[6:]
        s.ddq[j] = s.ddq_raw[j] = np.clip(np.trunc(self._ddq), *_INT16)
        s.tau_est[j] = d.actuator_force
        s.imu = codec.Imu(quat, d.qvel[3:6].copy(), body_accel, _rpy(quat), 0)
        counts = np.clip(np.round(self.foot_forces() / self.foot_force_scale), *_INT16).astype(np.int64)
        s.foot_force, s.foot_force_est = counts, counts.copy()
        s.tick = int(round(d.time * 1000.0)) % _TICK_WRAP
        return s


def _rpy(q: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (ZYX Euler) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array([math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
                     math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
                     math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))])


class Emulator:
    """EmulatedGo1 behind a UDP socket, stepped in real time; `run()` returns timing statistics."""

    def __init__(self, ecfg: EmulatorConfig, cfg: Go1Config = GO1, clock=time.monotonic):
        self.ecfg, self.clock = ecfg, clock
        self.robot = EmulatedGo1(cfg, 1.0 / ecfg.rate_hz, ecfg.stop_kd, ecfg.foot_force_scale)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind((ecfg.host, ecfg.port))
        except OSError:
            self.sock.close()
            raise
        self.sock.setblocking(False)
        self._reply = codec.encode_low_state(self.robot.low_state())
        self._cmd: codec.LowCmd | None = None
        self.counters = {"steps": 0, "commands": 0, "rejected": 0, "states_sent": 0, "send_errors": 0, "resyncs": 0}
        period = 1.0 / ecfg.rate_hz
        self.timer = LoopTimer(period, GAP_CYCLES * period, Go1Hardware.watchdog_gap_s, sides=("emulator", "link"))

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def close(self) -> None:
        self.sock.close()

    def run(self) -> dict:
        """Serve until `seconds` have passed (or KeyboardInterrupt); timing and ground-truth statistics."""
        dt = 1.0 / self.ecfg.rate_hz
        t0 = self.clock()
        t_end = t0 + self.ecfg.seconds if self.ecfg.seconds > 0 else math.inf
        trace = collections.deque(maxlen=TRACE_LENGTH)  # (monotonic time, base height, up z)
        min_height = min_up = math.inf
        deadline = t0
        try:
            while self.clock() < t_end:
                self._serve_until(min(deadline, t_end))
                if self._cmd is None:  # frozen until the first command
                    deadline = self.clock() + dt
                    continue
                if self.clock() < deadline:
                    continue
                now = self.clock()
                self.timer.cycle(now, deadline)
                self.counters["steps"] += 1
                self.robot.apply(self._cmd)
                self.robot.step()
                self._reply = codec.encode_low_state(self.robot.low_state())
                x = self.robot.state
                up = float(S.base_up_z(x))
                min_height, min_up = min(min_height, x[2]), min(min_up, up)
                if self.counters["steps"] % TRACE_EVERY == 1:
                    trace.append((now, float(x[2]), up))
                deadline += dt
                if self.clock() - deadline > self.ecfg.max_late_steps * dt:
                    self.counters["resyncs"] += 1
                    deadline = self.clock() + dt
        except KeyboardInterrupt:
            pass
        return self._stats(list(trace), min_height, min_up)

    def _serve_until(self, deadline: float) -> None:
        while True:
            self._drain()
            remaining = deadline - self.clock()
            if remaining <= 0:
                return
            select.select([self.sock], [], [], remaining)

    def _drain(self) -> None:
        while True:
            try:
                data, peer = self.sock.recvfrom(RECV_BYTES)
            except OSError:  # nothing waiting, or an error reported by the kernel: try again on the next wake
                return
            try:
                self._cmd = codec.decode_low_cmd(data)
            except codec.PacketError:
                self.counters["rejected"] += 1
                continue
            self.counters["commands"] += 1
            try:
                self.sock.sendto(self._reply, peer)
                self.counters["states_sent"] += 1
                self.timer.packet(self.clock())
            except OSError:
                self.counters["send_errors"] += 1

    def _stats(self, trace: list, min_height: float, min_up: float) -> dict:
        timing = self.timer.summary()
        period = timing["period_ms"].get("mean")
        return {"rate_hz_target": self.ecfg.rate_hz, **self.counters, "physics_warnings": self.robot.physics_warnings,
                "sim_time_s": self.robot.time,
                "achieved_rate_hz": round(1e3 / period, 1) if period else None, "timing": timing,
                "min_base_height_m": min_height, "min_up_z": min_up, "final_state": self.robot.state.tolist(),
                "trace": [[round(t, 4), round(z, 4), round(u, 4)] for t, z, u in trace]}
