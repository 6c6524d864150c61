"""The one frozen description of the Go1 that every module reads.

Joint order everywhere is FR, FL, RR, RL x (hip, thigh, calf), the Unitree motor order 0-11.
The action u in [-1, 1]^12 is a residual joint-position target:
q_target = clip(nominal_pose + action_scale * u, joint_lower, joint_upper), tracked by a
motor PD law tau = clip(kp (q_target - q) - kd qdot, -torque_limit, torque_limit) inside
every physics substep. Each action is held for control_dt = substeps * timestep.
action_scale is a per-model setting (ACTION_SCALES): it is part of the conventions every dataset and
checkpoint records and of the model hash, so Φ, the plants and the hardware safety layer use the
checkpoint's value and a robot that disagrees is refused.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from dynaflow_drake.errors import UserInputError
from dynaflow_drake.io import REPO_ROOT

DEFAULT_SCENE = REPO_ROOT / "models" / "go1" / "scene.xml"

LEGS = ("FR", "FL", "RR", "RL")
JOINT_KINDS = ("hip", "thigh", "calf")
JOINT_NAMES = tuple(f"{leg}_{kind}_joint" for leg in LEGS for kind in JOINT_KINDS)


def _per_leg(hip: float, thigh: float, calf: float) -> tuple[float, ...]:
    return (hip, thigh, calf) * len(LEGS)


def per_joint_type(values) -> np.ndarray:
    """(12,) one value for every joint, or three (hip, thigh, calf: abduction, hip, knee), per joint in JOINT_NAMES'
    order."""
    return np.tile(np.broadcast_to(np.asarray(values, float), len(JOINT_KINDS)), len(LEGS))


# Named action scales (rad per unit u, per joint). "default": trot/bound (the Simulation Rollouts). "gallop":
# the retargeted German Shepherd gallop, whose joint angles lie up to 0.70 (hip), 1.44 (thigh) and 0.65 (calf)
# rad from the nominal pose (docs/mocap.md): |u| <= 1 then reaches them with >= 10 % to spare.
ACTION_SCALES = {"default": _per_leg(0.3, 0.5, 0.5), "gallop": _per_leg(0.8, 1.6, 0.8)}
# The velocity commands (v_x, v_y in m/s, omega_z in rad/s; [min, max] each) a Go1 can be asked for: a bound on
# what a command can mean, not what a checkpoint tracks (the data go to 2 m/s, the retargeted gallop 3.37 m/s).
# Not part of the conventions (no model hash): scenarios and Monte Carlo specs are checked against it.
COMMAND_ENVELOPE = ((-2.0, 4.0), (-1.5, 1.5), (-4.0, 4.0))


@dataclasses.dataclass(frozen=True)
class Go1Config:
    """Robot conventions; every number used by physics, data, planner and hardware lives here."""

    model_path: str = str(DEFAULT_SCENE)
    keyframe: str = "home"
    joint_names: tuple[str, ...] = JOINT_NAMES
    nominal_pose: tuple[float, ...] = _per_leg(0.0, 0.9, -1.8)
    action_scale: tuple[float, ...] = ACTION_SCALES["default"]
    kp: float = 40.0
    kd: float = 0.7
    torque_limit: tuple[float, ...] = _per_leg(23.7, 23.7, 35.55)
    joint_lower: tuple[float, ...] = _per_leg(-0.863, -0.686, -2.818)
    joint_upper: tuple[float, ...] = _per_leg(0.863, 4.501, -0.888)
    control_dt: float = 0.02
    substeps: int = 2
    horizon: int = 16
    fail_height_push: float = 0.15
    fail_height_tracking: float = 0.2
    fail_min_up_z: float = 0.5

    def __post_init__(self):
        for name in ("nominal_pose", "action_scale", "torque_limit", "joint_lower", "joint_upper"):
            if len(getattr(self, name)) != 12:
                raise ValueError(f"Go1Config.{name}: expected 12 values, got {len(getattr(self, name))}")
        if self.substeps < 1:
            raise ValueError(f"Go1Config.substeps: expected >= 1, got {self.substeps}")
        if not all(np.isfinite(s) and s > 0 for s in self.action_scale):
            raise ValueError(f"Go1Config.action_scale: expected 12 positive numbers, got {list(self.action_scale)}")

    def with_action_scale(self, scale) -> "Go1Config":
        """This config with another action scale: a name of ACTION_SCALES or 12 numbers (UserInputError otherwise)."""
        try:
            values = ACTION_SCALES[scale] if isinstance(scale, str) else tuple(float(s) for s in scale)
            return dataclasses.replace(self, action_scale=values)
        except (KeyError, TypeError, ValueError) as e:
            raise UserInputError(f"action_scale: expected one of {sorted(ACTION_SCALES)} or 12 positive numbers, "
                                 f"got {scale!r} ({e})") from None

    @property
    def timestep(self) -> float:
        """Physics step: control_dt / substeps."""
        return self.control_dt / self.substeps

    def action_to_target(self, u, xp=np):
        """Map actions u (..., 12) in [-1, 1] to joint-position targets (..., 12); xp is numpy or jax.numpy."""
        target = xp.asarray(self.nominal_pose) + xp.asarray(self.action_scale) * u
        return xp.clip(target, xp.asarray(self.joint_lower), xp.asarray(self.joint_upper))

    def target_to_action(self, q_target):
        """Inverse of the action map (before clipping to [-1, 1])."""
        return (np.asarray(q_target) - np.asarray(self.nominal_pose)) / np.asarray(self.action_scale)

    def to_dict(self) -> dict:
        """JSON-able conventions, stored in datasets and checkpoints (model_path relative to the repo)."""
        d = dataclasses.asdict(self)
        path = Path(self.model_path)
        d["model_path"] = str(path.relative_to(REPO_ROOT)) if path.is_relative_to(REPO_ROOT) else str(path)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "Go1Config":
        """Rebuild from to_dict(); unknown keys are an error."""
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - fields)
        if unknown:
            raise ValueError(f"Go1Config: unknown keys {unknown}")
        d = dict(d)
        if "model_path" in d and not Path(d["model_path"]).is_absolute():
            d["model_path"] = str(REPO_ROOT / d["model_path"])
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})

    def conventions_json(self) -> str:
        """Canonical JSON of the conventions that define the dynamics and the data layout."""
        d = self.to_dict()
        d.pop("model_path")
        return json.dumps(d, sort_keys=True)


GO1 = Go1Config()
