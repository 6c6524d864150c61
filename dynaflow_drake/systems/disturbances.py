"""Disturbance injectors of the sim diagram; the batched Monte Carlo backend runs the same definitions.

* Pushes: `PushDisturbance`, a source of the sim station's `applied_wrench` (world frame, [torque; force] at
  the trunk CoM).
* State-estimate noise (`EstimateNoise`), observation delay (`DelayLine`) and the command link (`CommandLink`:
  actuation delay, dropped and late commands) are numpy classes over B trials; the LeafSystems
  `SensorNoiseSystem`, `ObservationDelay` and `CommandLinkSystem` run them with B = 1, their state in Drake
  discrete state. Per-tick draws come from `np.random.default_rng([seed, stream, entry index, tick])`.
* Plant parameters (`PlantParams`: motor strength, torque limits, payload, friction, slope): `apply_plant_params`
  edits a MuJoCo model, which MujocoGo1Plant simulates and the batched backend reads field by field into MJX.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import mujoco
import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from dynaflow_drake.physics.model import FOOT_GEOMS, body_id
from dynaflow_drake.robot import state as S

WRENCH_SIZE = 6
NOISE_STREAM, LINK_STREAM = 2, 3  # per-tick draw streams (a RandomX entry's own draw uses station's stream 1)
# The noise vector: (channel, size, state slice; None: a body-frame rotation vector applied to the quaternion).
NOISE_CHANNELS = (("joint_position", 12, S.JOINT_POS), ("joint_velocity", 12, S.JOINT_VEL),
                  ("gyro", 3, S.BASE_ANGVEL), ("base_velocity", 3, S.BASE_LINVEL), ("orientation", 3, None))
NOISE_DIM = sum(n for _, n, _ in NOISE_CHANNELS)


class PushSpec(NamedTuple):
    """A horizontal push: magnitude (N), direction in the world xy plane (deg, 0 = +x), start time, duration (s)."""

    start_time: float
    duration: float
    magnitude: float
    direction_deg: float

    @property
    def force(self) -> np.ndarray:
        """World-frame force (3,)."""
        a = math.radians(self.direction_deg)
        return self.magnitude * np.array([math.cos(a), math.sin(a), 0.0])


def sample_push(rng: np.random.Generator, magnitude: Sequence[float], direction_deg: Sequence[float],
                start_time: Sequence[float], duration: Sequence[float]) -> PushSpec:
    """A push with each value drawn uniformly from its [min, max] range."""
    return PushSpec(start_time=float(rng.uniform(*start_time)), duration=float(rng.uniform(*duration)),
                    magnitude=float(rng.uniform(*magnitude)), direction_deg=float(rng.uniform(*direction_deg)))


class PushDisturbance(LeafSystem):
    """Output `wrench` (6) = [0, 0, 0, sum of active pushes' forces]. The plant samples it once per control
    tick, so a push acts on the ticks k with round(start/dt) <= k < round((start + duration)/dt), at least one."""

    def __init__(self, pushes: Sequence[PushSpec], control_dt: float):
        super().__init__()
        self.pushes = tuple(pushes)
        self._dt = control_dt
        self._windows = []
        for p in self.pushes:
            first = round(p.start_time / control_dt)
            self._windows.append((first, max(first + 1, round((p.start_time + p.duration) / control_dt)), p.force))
        self.DeclareVectorOutputPort("wrench", WRENCH_SIZE, self._calc, prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output: BasicVector) -> None:
        k = round(context.get_time() / self._dt)
        force = np.zeros(3)
        for first, end, f in self._windows:
            if first <= k < end:
                force += f
        output.SetFromVector(np.concatenate([np.zeros(3), force]))


# ------------------------------------------------------------------------------------ estimate noise


class NoiseSpec(NamedTuple):
    """Per component of the noise vector (NOISE_CHANNELS order): standard deviation and constant bias."""

    std: np.ndarray
    bias: np.ndarray

    @property
    def is_zero(self) -> bool:
        return not (np.any(self.std) or np.any(self.bias))


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out = np.empty(4)
    mujoco.mju_mulQuat(out, a, b)
    return out


def corrupt_state(x: np.ndarray, noise: NoiseSpec, rng: np.random.Generator) -> np.ndarray:
    """x (37,) plus one tick's noise n = bias + std * N(0, 1); the orientation part rotates the base quaternion
    by exp(n) in the body frame. Zero noise returns x itself, unchanged."""
    if noise.is_zero:
        return x
    n = noise.bias + noise.std * rng.standard_normal(NOISE_DIM)
    out = np.array(x, dtype=float)
    offset = 0
    for _, size, part in NOISE_CHANNELS:
        v = n[offset:offset + size]
        offset += size
        if part is not None:
            out[part] += v
        elif v.any():
            angle = float(np.linalg.norm(v))
            dq = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * v / angle])
            q = _quat_mul(out[S.BASE_QUAT], dq)
            out[S.BASE_QUAT] = q / np.linalg.norm(q)
    return out


class EstimateNoise:
    """B trials' state-estimate noise: trial b's spec, noise drawn from [seeds[b], NOISE_STREAM, index, k]."""

    def __init__(self, specs: Sequence[NoiseSpec | None], seeds: Sequence[int], index: Sequence[int]):
        self.specs, self.seeds, self.index = list(specs), list(seeds), list(index)

    def apply(self, k: int, x: np.ndarray) -> np.ndarray:
        """x (B, 37) as the planner sees it at tick k (float64)."""
        out = np.array(x, dtype=float)
        for b, spec in enumerate(self.specs):
            if spec is not None and not spec.is_zero:
                out[b] = corrupt_state(out[b], spec, np.random.default_rng([self.seeds[b], NOISE_STREAM, self.index[b], k]))
        return out


class SensorNoiseSystem(LeafSystem):
    """Input `state_in` (37), output `state` (37): the input with EstimateNoise's noise of control tick k."""

    def __init__(self, spec: NoiseSpec, seed: int, index: int, control_dt: float):
        super().__init__()
        self._noise, self._dt = EstimateNoise([spec], [seed], [index]), control_dt
        self._in = self.DeclareVectorInputPort("state_in", S.STATE_DIM)
        self.DeclareVectorOutputPort("state", S.STATE_DIM, self._calc,
                                     prerequisites_of_calc={self._in.ticket(), self.time_ticket()})

    def _calc(self, context, output: BasicVector) -> None:
        x = np.asarray(self._in.Eval(context), dtype=float)[None]
        output.SetFromVector(self._noise.apply(round(context.get_time() / self._dt), x)[0])


# ------------------------------------------------------------------------------------------ latency


class LatencySpec(NamedTuple):
    """Link delays in control ticks and per-command drop / late probabilities (scenario.Latency)."""

    observation_ticks: int
    actuation_ticks: int
    drop_probability: float
    late_probability: float
    late_ticks: int


class _Stateful:
    """A fixed set of numpy arrays flattened into one float64 vector (for Drake discrete state)."""

    _FIELDS: tuple = ()

    def state_vector(self) -> np.ndarray:
        return np.concatenate([np.ravel(getattr(self, f)).astype(np.float64) for f in self._FIELDS])

    def set_state_vector(self, v) -> None:
        offset = 0
        for f in self._FIELDS:
            a = getattr(self, f)
            a[...] = np.asarray(v[offset:offset + a.size]).reshape(a.shape)
            offset += a.size


class DelayLine(_Stateful):
    """B trials' signals delayed by delays[b] whole ticks: `output(x_k)` is x_{k - delay}, the first input (x0)
    before there was one; then `push(x_k)` records the tick's input."""

    _FIELDS = ("buffer",)

    def __init__(self, delays: Sequence[int], x0: np.ndarray, dtype=np.float64):
        self.delays = np.asarray(delays, np.int64)
        self._n = max(int(self.delays.max()), 1)
        x0 = np.broadcast_to(np.asarray(x0, dtype), (len(self.delays), np.shape(x0)[-1]))
        self.buffer = np.repeat(x0[:, None], self._n, axis=1)  # (B, n, D), oldest first

    def output(self, x: np.ndarray | None = None) -> np.ndarray:
        """The delayed signals (B, D); x (this tick's input) is needed only when a delay is 0."""
        out = self.buffer[np.arange(len(self.delays)), np.clip(self._n - self.delays, 0, self._n - 1)].copy()
        zero = self.delays == 0
        if zero.any():
            out[zero] = np.asarray(x)[zero]
        return out

    def push(self, x: np.ndarray) -> None:
        self.buffer = np.concatenate([self.buffer[:, 1:], np.asarray(x, self.buffer.dtype)[:, None]], axis=1)


class CommandLink(_Stateful):
    """B trials' command links (scenario.Latency): the command sent at tick k arrives at k + actuation_ticks
    (+ late_ticks if late), or never if dropped, decided by u_k = uniform draw of [seed, LINK_STREAM, index, k]:
    dropped if u_k < drop_probability, late if u_k < drop + late probability. Each tick applies the newest
    command arriving on it, else keeps the last one applied (0 before any)."""

    _FIELDS = ("sent", "arrival", "applied")

    def __init__(self, specs: Sequence[LatencySpec], seeds: Sequence[int], index: Sequence[int], dim: int = S.ACTION_DIM,
                 dtype=np.float64):
        B = len(specs)
        self.seeds, self.index = list(seeds), list(index)
        self.delay = np.array([s.actuation_ticks for s in specs], np.int64)
        self.late = np.array([s.late_ticks for s in specs], np.int64)
        self.p_drop = np.array([s.drop_probability for s in specs], float)
        self.p_late = np.array([s.late_probability for s in specs], float)
        self._n = int((self.delay + self.late).max()) + 1  # sends that may still arrive
        self.sent = np.zeros((B, self._n, dim), dtype)  # slot k % n: the command sent at tick k
        self.arrival = np.full((B, self._n), -1, np.int64)  # its arrival tick, -1: never
        self.applied = np.zeros((B, dim), dtype)

    def _draws(self, k: int) -> np.ndarray:
        random = (self.p_drop > 0) | (self.p_late > 0)
        return np.array([np.random.default_rng([s, LINK_STREAM, i, k]).random() if r else 1.0
                         for s, i, r in zip(self.seeds, self.index, random)])

    def step(self, k: int, u: np.ndarray) -> np.ndarray:
        """Send u (B, dim) at tick k; return the commands (B, dim) the plant applies over tick k."""
        draw, slot = self._draws(k), k % self._n
        dropped, late = draw < self.p_drop, draw < self.p_drop + self.p_late
        self.sent[:, slot] = u
        self.arrival[:, slot] = np.where(dropped, -1, k + self.delay + np.where(late, self.late, 0))
        send_tick = k - (k - np.arange(self._n)) % self._n
        hit = self.arrival == k
        newest = np.where(hit, send_tick, -1).argmax(axis=1)
        has = hit.any(axis=1)
        self.applied[has] = self.sent[has, newest[has]]
        return self.applied.copy()


class ObservationDelay(LeafSystem):
    """Input `state_in` (37), output `state` (37) = the input `ticks` (>= 1) control ticks ago (DelayLine)."""

    def __init__(self, ticks: int, x0: np.ndarray, control_dt: float):
        super().__init__()
        if ticks < 1:
            raise ValueError(f"ObservationDelay: expected ticks >= 1, got {ticks}")
        self._line = DelayLine([ticks], x0[None])
        self._in = self.DeclareVectorInputPort("state_in", S.STATE_DIM)
        self._xd = self.DeclareDiscreteState(self._line.state_vector())
        self.DeclarePeriodicDiscreteUpdateEvent(control_dt, 0.0, self._update)
        self.DeclareVectorOutputPort("state", S.STATE_DIM, self._calc, prerequisites_of_calc={self.xd_ticket()})

    def _update(self, context, discrete_state) -> None:
        self._line.set_state_vector(context.get_discrete_state(self._xd).get_value())
        self._line.push(np.asarray(self._in.Eval(context))[None])
        discrete_state.get_mutable_vector(self._xd).SetFromVector(self._line.state_vector())

    def _calc(self, context, output: BasicVector) -> None:
        self._line.set_state_vector(context.get_discrete_state(self._xd).get_value())
        output.SetFromVector(self._line.output()[0])


class CommandLinkSystem(LeafSystem):
    """Input `action_in` (12), output `action` (12): what the plant applies at control tick k (CommandLink)."""

    def __init__(self, spec: LatencySpec, seed: int, index: int, control_dt: float):
        super().__init__()
        self._link, self._dt = CommandLink([spec], [seed], [index]), control_dt
        self._in = self.DeclareVectorInputPort("action_in", S.ACTION_DIM)
        self._xd = self.DeclareDiscreteState(self._link.state_vector())
        self.DeclarePeriodicDiscreteUpdateEvent(control_dt, 0.0, self._update)
        self.DeclareVectorOutputPort("action", S.ACTION_DIM, self._calc,
                                     prerequisites_of_calc={self._in.ticket(), self.xd_ticket(), self.time_ticket()})

    def _step(self, context) -> np.ndarray:
        self._link.set_state_vector(context.get_discrete_state(self._xd).get_value())
        return self._link.step(round(context.get_time() / self._dt), np.asarray(self._in.Eval(context))[None])[0]

    def _update(self, context, discrete_state) -> None:
        self._step(context)
        discrete_state.get_mutable_vector(self._xd).SetFromVector(self._link.state_vector())

    def _calc(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._step(context))


# ---------------------------------------------------------------------------------- plant parameters


class PlantParams(NamedTuple):
    """Changes of the MuJoCo model: per-joint torque and torque-limit factors, a payload (kg, and the trunk's
    centre-of-mass shift, m, trunk frame), the foot-floor sliding friction (None: the model's), a slope."""

    strength: np.ndarray
    torque_limit: np.ndarray
    payload_mass: float
    com_offset: np.ndarray
    friction: float | None
    slope_deg: float
    slope_direction_deg: float


def apply_plant_params(m: mujoco.MjModel, p: PlantParams) -> mujoco.MjModel:
    """Edit m (a model from physics.model.load_model) in place and return it; unchanged values stay bit-exact.

    Motor strength scales the position actuators' gain and bias (the PD torque), torque_limit their force range;
    the payload is a point mass on the trunk (inertia by the parallel-axis rule, re-diagonalized); friction sets
    the sliding coefficient of the floor and foot geoms (a contact takes the larger); the slope tilts gravity."""
    changed = False
    s, r = np.broadcast_to(p.strength, 12), np.broadcast_to(p.torque_limit, 12)
    if np.any(s != 1.0):
        m.actuator_gainprm[:, 0] *= s
        m.actuator_biasprm[:, 1:3] *= s[:, None]
        changed = True
    if np.any(r != 1.0):
        m.actuator_forcerange[:] *= r[:, None]
        changed = True
    if p.payload_mass > 0 or np.any(p.com_offset):
        _add_payload(m, body_id(m, "trunk"), float(p.payload_mass), np.asarray(p.com_offset, float))
        changed = True
    if p.friction is not None:
        ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, g) for g in ("floor", *FOOT_GEOMS)]
        if min(ids) < 0:
            raise KeyError("model lacks the floor or foot geoms a ground friction change needs")
        changed |= bool(np.any(m.geom_friction[ids, 0] != p.friction))
        m.geom_friction[ids, 0] = p.friction
    if p.slope_deg:
        theta, phi = math.radians(p.slope_deg), math.radians(p.slope_direction_deg)
        g = float(np.linalg.norm(m.opt.gravity))
        m.opt.gravity[:] = g * np.array([math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), -math.cos(theta)])
        changed = True
    if changed:
        mujoco.mj_setConst(m, mujoco.MjData(m))  # derived constants (subtree masses, ...) of the edited model
    return m


def _shift(d: np.ndarray) -> np.ndarray:
    """Parallel-axis term of a unit point mass at offset d."""
    return float(d @ d) * np.eye(3) - np.outer(d, d)


def _add_payload(m: mujoco.MjModel, body: int, mass: float, offset: np.ndarray) -> None:
    m0, c0 = float(m.body_mass[body]), m.body_ipos[body].copy()
    c = c0 + offset
    m.body_ipos[body] = c
    if mass <= 0:
        return
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, m.body_iquat[body])
    rot = rot.reshape(3, 3)
    inertia = rot @ np.diag(m.body_inertia[body]) @ rot.T  # about c0, body frame
    p = c0 + offset * (m0 + mass) / mass  # the point mass's position: the combined centre of mass is c
    inertia = inertia + m0 * _shift(c0 - c) + mass * _shift(p - c)
    values, vectors = np.linalg.eigh(inertia)
    if np.linalg.det(vectors) < 0:
        vectors[:, 0] = -vectors[:, 0]
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, vectors.flatten())
    m.body_mass[body] = m0 + mass
    m.body_inertia[body] = values
    m.body_iquat[body] = quat
