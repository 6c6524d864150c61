"""What the trained expert sees and what is measured about its gait (pure JAX, no brax).

The expert's spec (gaits, gait clock, command ranges) is a frozen `ExpertSpec`, stored in the policy
file and read back from it. The observation is a function of the 37-d state, the command, the gait,
the gait-clock phase and the last action only, so the same policy drives the brax training env, the
evaluator and the dataset generator:

    obs = [projected gravity (3), body-frame base linear velocity (3), body-frame base angular
           velocity (3), joint positions - nominal (12), joint velocities (12), last action (12),
           command v_x, v_y, omega_z (3), gait one-hot (len(spec.gaits)), gait clock (8)]

Gait clock: a phase p in [0, 1) advances by frequency * control_dt per control step; foot i's phase is
(p + offset_i) mod 1 (legs FR, FL, RR, RL); a foot should be in stance while its phase is below the
duty factor. The clock features are sin and cos of 2 pi * foot phase.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from dynaflow_drake.physics.mjx_import import mjx

from dynaflow_drake.data.conditioning import GAITS
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.physics.model import FOOT_GEOMS, foot_geom_ids, load_model
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import LEGS, Go1Config

OBS_VERSION = 1
CLOCK_DIM = 2 * len(LEGS)
CONTACT_HEIGHT = 0.003  # m: a foot sphere whose lowest point is this close to the floor counts as in contact


@dataclasses.dataclass(frozen=True)
class ExpertSpec:
    """Gaits, gait clock and command ranges of the trained expert (all saved with the policy)."""

    gaits: tuple[str, ...] = ("trot", "bound")
    # Per gait, per leg (FR, FL, RR, RL) phase offsets: trot pairs the diagonals, bound the front and rear legs.
    phase_offsets: tuple[tuple[float, ...], ...] = ((0.0, 0.5, 0.5, 0.0), (0.0, 0.0, 0.5, 0.5))
    frequency_hz: tuple[float, ...] = (3.0, 3.0)
    duty: float = 0.5
    command_low: tuple[float, ...] = (-1.0, -0.5, -1.0)
    command_high: tuple[float, ...] = (2.0, 0.5, 1.0)

    def __post_init__(self):
        n = len(self.gaits)
        unknown = [g for g in self.gaits if g not in GAITS]
        if unknown:
            raise UserInputError(f"ExpertSpec.gaits: expected names from {list(GAITS)}, got {unknown}")
        if len(self.phase_offsets) != n or any(len(o) != len(LEGS) for o in self.phase_offsets):
            raise UserInputError(f"ExpertSpec.phase_offsets: expected {n} tuples of {len(LEGS)}, got {self.phase_offsets}")
        if len(self.frequency_hz) != n:
            raise UserInputError(f"ExpertSpec.frequency_hz: expected {n} values, got {self.frequency_hz}")
        if not 0.0 < self.duty < 1.0:
            raise UserInputError(f"ExpertSpec.duty: expected a value in (0, 1), got {self.duty}")
        if len(self.command_low) != 3 or len(self.command_high) != 3:
            raise UserInputError("ExpertSpec.command_low/high: expected 3 values each (v_x, v_y, omega_z)")

    @property
    def obs_dim(self) -> int:
        """Length of the observation vector."""
        return sum(n for _, n in obs_layout(self))

    def to_dict(self) -> dict:
        """JSON-able form (stored in the policy file)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict, source: str = "ExpertSpec") -> "ExpertSpec":
        """Rebuild from to_dict(); unknown keys are an error naming source."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - fields)
        if unknown:
            raise UserInputError(f"{source}: unknown expert spec keys {unknown}, expected a subset of {sorted(fields)}")
        tup = lambda v: tuple(tup(e) for e in v) if isinstance(v, (list, tuple)) else v
        return cls(**{k: tup(v) for k, v in d.items()})


def obs_layout(spec: ExpertSpec) -> tuple[tuple[str, int], ...]:
    """(name, size) of each observation block, in order."""
    return (
        ("gravity", 3), ("linvel", 3), ("angvel", 3), ("joint_pos", S.NU), ("joint_vel", S.NU),
        ("last_action", S.NU), ("command", 3), ("gait", len(spec.gaits)), ("clock", CLOCK_DIM),
    )


def gait_index(spec: ExpertSpec, gait):
    """Index into spec.gaits of integer gait ids (ids of data.conditioning.GAITS); unsupported ids clip to 0."""
    table = jnp.asarray([spec.gaits.index(g) if g in spec.gaits else 0 for g in GAITS], jnp.int32)
    return jnp.take(table, jnp.asarray(gait, jnp.int32), mode="clip")


def supported_gait_ids(spec: ExpertSpec) -> tuple[int, ...]:
    """Gait ids (of data.conditioning.GAITS) the spec covers."""
    return tuple(GAITS.index(g) for g in spec.gaits)


def phase_increment(spec: ExpertSpec, gait_idx, control_dt: float):
    """Clock advance per control step for gait indices (...)."""
    return jnp.asarray(spec.frequency_hz)[gait_idx] * control_dt


def advance_phase(spec: ExpertSpec, phase, gait_idx, control_dt: float):
    """Phase after one control step, wrapped to [0, 1)."""
    return jnp.mod(phase + phase_increment(spec, gait_idx, control_dt), 1.0)


def foot_phases(spec: ExpertSpec, phase, gait_idx):
    """Per-foot phases (..., 4) in [0, 1) from the clock phase (...) and gait indices (...)."""
    return jnp.mod(phase[..., None] + jnp.asarray(spec.phase_offsets)[gait_idx], 1.0)


def clock_features(foot_phase):
    """sin and cos of 2 pi * foot phase, (..., 8)."""
    angle = 2.0 * jnp.pi * foot_phase
    return jnp.concatenate([jnp.sin(angle), jnp.cos(angle)], axis=-1)


def desired_stance(spec: ExpertSpec, foot_phase):
    """1.0 where a foot should be on the ground, (..., 4)."""
    return (foot_phase < spec.duty).astype(foot_phase.dtype)


def swing_progress(spec: ExpertSpec, foot_phase):
    """Progress through the swing, 0 at lift-off and 1 at touch-down (0 during stance), (..., 4)."""
    return jnp.clip((foot_phase - spec.duty) / (1.0 - spec.duty), 0.0, 1.0)


def observation(spec: ExpertSpec, cfg: Go1Config, x, command, gait_idx, phase, last_action):
    """The policy observation (..., obs_dim) from x (..., 37), command (..., 3), gait indices, phase, last action."""
    one_hot = (gait_idx[..., None] == jnp.arange(len(spec.gaits))).astype(x.dtype)
    return jnp.concatenate([
        S.projected_gravity(x, jnp),
        S.body_linear_velocity(x, jnp),
        x[..., S.BASE_ANGVEL],
        x[..., S.JOINT_POS] - jnp.asarray(cfg.nominal_pose, x.dtype),
        x[..., S.JOINT_VEL],
        last_action.astype(x.dtype),
        command.astype(x.dtype),
        one_hot,
        clock_features(foot_phases(spec, phase, gait_idx)).astype(x.dtype),
    ], axis=-1)


def heading_velocity(x):
    """World base linear velocity rotated into the yaw-only heading frame, (..., 3): forward, left, up."""
    psi = S.yaw(x, jnp)
    v = x[..., S.BASE_LINVEL]
    c, s = jnp.cos(psi), jnp.sin(psi)
    return jnp.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1], v[..., 2]], axis=-1)


def yaw_rate(x):
    """World-frame yaw rate (rad/s) from the body-frame angular velocity."""
    q = x[..., S.BASE_QUAT]
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    # Third row of R(q): world z expressed in the body frame, dotted with the body angular velocity.
    r20, r21, r22 = 2.0 * (qx * qz - w * qy), 2.0 * (qy * qz + w * qx), 1.0 - 2.0 * (qx * qx + qy * qy)
    om = x[..., S.BASE_ANGVEL]
    return r20 * om[..., 0] + r21 * om[..., 1] + r22 * om[..., 2]


class FootKinematics:
    """Foot sphere centres and heights from the 37-d state (MJX forward kinematics, jit/vmap-able)."""

    def __init__(self, cfg: Go1Config):
        m = load_model(cfg)
        self.site_ids = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, g) for g in FOOT_GEOMS])
        if (self.site_ids < 0).any():
            raise UserInputError(f"{cfg.model_path}: expected foot sites named {FOOT_GEOMS}")
        self.radius = float(m.geom_size[foot_geom_ids(m), 0].max())
        with jax.ensure_compile_time_eval():  # concrete arrays even if first built inside a jit trace
            self.model = mjx.put_model(m, impl="jax")
            self._data0 = mjx.make_data(self.model)

    def positions(self, x):
        """World positions of the foot sphere centres, x (37,) -> (4, 3)."""
        d = mjx.kinematics(self.model, self._data0.replace(qpos=x[: S.NQ]))
        return d.site_xpos[self.site_ids]

    def heights(self, feet):
        """Height of each foot sphere's lowest point above the floor plane z = 0, (..., 4)."""
        return feet[..., 2] - self.radius


def foot_contacts(heights, contact_height: float = CONTACT_HEIGHT):
    """1.0 where a foot is on the (flat, z = 0) floor, from foot heights (..., 4)."""
    return (heights < contact_height).astype(heights.dtype)


@functools.lru_cache(maxsize=4)
def get_foot_kinematics(cfg: Go1Config) -> FootKinematics:
    """Shared FootKinematics per config."""
    return FootKinematics(cfg)
