"""State-estimate noise on the controller's input only: per tick, per component, bias + N(0, std^2), times `scale`."""

from __future__ import annotations

import dataclasses as dc
import typing

import numpy as np

from dynaflow_drake.control.observation import NOISE_CHANNELS, NOISE_DIM
from dynaflow_drake.disturbances.base import (BIAS, NOISE, NOISE_STREAM, Number, Seed, Uniform, check_number, check_per_joint,
                                             draw_float)

NAME = "sensor_noise"
REPEATABLE = False
Bias = typing.Union[typing.List[float], Uniform]  # 0, 1 or n values, or a range drawn per component


@dc.dataclass
class SensorNoise:
    """Noise on the controller's state estimate (plant, logger and failure test see the true state): at each control
    tick, per component, bias + N(0, std^2), all times `scale`. Channels: joint encoders (rad, rad/s), IMU gyro
    (body-frame base angular velocity, rad/s), orientation (a rotation vector in the body frame, rad, applied to the
    base quaternion), base linear velocity (m/s). A std: a number or !Uniform {min, max}; a bias: one value for all
    components, one per component (12 joints, 3 axes), none (0), or !Uniform {min, max} drawn per component.
    Drawn once per run as in !Push."""

    scale: float = 1.0
    joint_position_std: Number = 0.0
    joint_velocity_std: Number = 0.0
    gyro_std: Number = 0.0
    orientation_std: Number = 0.0
    base_velocity_std: Number = 0.0
    joint_position_bias: Bias = dc.field(default_factory=list)
    joint_velocity_bias: Bias = dc.field(default_factory=list)
    gyro_bias: Bias = dc.field(default_factory=list)
    orientation_bias: Bias = dc.field(default_factory=list)
    base_velocity_bias: Bias = dc.field(default_factory=list)
    seed: Seed = None


CONFIG = SensorNoise


def check(d: SensorNoise, key: str, need) -> None:
    check_number(d, "scale", key, need, 0.0, 100.0)
    for ch, n, _ in NOISE_CHANNELS:
        check_number(d, f"{ch}_std", key, need, rule=NOISE[ch])
        check_per_joint(d, f"{ch}_bias", key, need, n, BIAS[ch].lo, may_be_empty=True, hi=BIAS[ch].hi)


def draw(d: SensorNoise, rng: np.random.Generator) -> SensorNoise:
    """Per channel (NOISE_CHANNELS order) its std, then its bias components if a range."""
    kw = {}
    for ch, n, _ in NOISE_CHANNELS:
        kw[f"{ch}_std"] = draw_float(rng, getattr(d, f"{ch}_std"))
        b = getattr(d, f"{ch}_bias")
        kw[f"{ch}_bias"] = draw_float(rng, b, n) if isinstance(b, Uniform) else list(b)
    return SensorNoise(scale=d.scale, **kw)


def acts_on(d: SensorNoise) -> set[str]:
    return {"observation"}


def observation_noise(d: SensorNoise, seed: int, index: int, ticks: int) -> np.ndarray | None:
    """(ticks, NOISE_DIM) noise vectors of a drawn entry, row k from [seed, NOISE_STREAM, index, k]; None if zero."""
    std = d.scale * np.concatenate([np.full(n, getattr(d, f"{ch}_std")) for ch, n, _ in NOISE_CHANNELS])
    bias = d.scale * np.concatenate([np.broadcast_to(np.asarray(getattr(d, f"{ch}_bias") or [0.0], float), n)
                                     for ch, n, _ in NOISE_CHANNELS])
    if not (std.any() or bias.any()):
        return None
    return np.stack([bias + std * np.random.default_rng([seed, NOISE_STREAM, index, k]).standard_normal(NOISE_DIM)
                     for k in range(ticks)])
