"""The observation core: what a controller sees at control tick k, for B trials at once (numpy or jax.numpy, `xp`).

The true state delayed by whole ticks (a delay line per trial), then noise: an additive vector on the state and a
body-frame rotation vector applied to the base quaternion (renormalized where either touches it). Rows without
noise are returned unchanged, bit for bit. Both executors call these functions: the Drake LeafSystems
(systems/observation.py) with B = 1 in numpy, the batched executor inside its jitted scan.
"""

from __future__ import annotations

import numpy as np

from dynaflow_drake.robot import state as S

# The sensor-noise vector: (channel, size, state slice; None: a body-frame rotation vector applied to the quaternion).
NOISE_CHANNELS = (("joint_position", 12, S.JOINT_POS), ("joint_velocity", 12, S.JOINT_VEL),
                  ("gyro", 3, S.BASE_ANGVEL), ("base_velocity", 3, S.BASE_LINVEL), ("orientation", 3, None))
NOISE_DIM = sum(n for _, n, _ in NOISE_CHANNELS)


def delay_buffer(x0, delays, xp=np):
    """The delay line's start (B, n, D): n = max(delays, 1) copies of x0 (B, D), oldest first."""
    n = max(int(np.max(delays)), 1)
    return xp.repeat(xp.asarray(x0)[:, None], n, axis=1)


def delayed(buffer, x, delays, xp=np):
    """x_{k - delay} per trial (B, D) from the buffer of the n ticks before k (x0 before there were any); x (this
    tick's input) where a delay is 0."""
    n = buffer.shape[1]
    index = xp.clip(n - xp.asarray(delays), 0, n - 1)
    out = xp.take_along_axis(buffer, index[:, None, None], axis=1)[:, 0]
    return xp.where((xp.asarray(delays) == 0)[:, None], x, out)


def push(buffer, x, xp=np):
    """The buffer after tick k's input x (B, D)."""
    return xp.concatenate([buffer[:, 1:], xp.asarray(x, buffer.dtype)[:, None]], axis=1)


def quat_mul(a, b, xp=np):
    """Hamilton products of quaternions (..., 4), w first."""
    aw, ax, ay, az = (a[..., i] for i in range(4))
    bw, bx, by, bz = (b[..., i] for i in range(4))
    return xp.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def noise_parts(n, xp=np):
    """A sensor-noise vector (B, NOISE_DIM) as (additive (B, 37), rotation (B, 3))."""
    add = xp.zeros(n.shape[:-1] + (S.STATE_DIM,), n.dtype)
    offset, rot = 0, None
    for _, size, part in NOISE_CHANNELS:
        v = n[..., offset:offset + size]
        offset += size
        if part is None:
            rot = v
        elif xp is np:
            add[..., part] = v
        else:
            add = add.at[..., part].set(v)
    return add, rot


def corrupt(x, additive, rotation, xp=np):
    """x (B, 37) plus noise: `additive` (B, 37), then the base quaternion rotated by exp(rotation) (B, 3) in the body
    frame; the quaternion is renormalized where the rotation or the additive noise touches it. A row whose noise is
    all zero is x's row unchanged."""
    moved = xp.any(additive != 0, axis=-1) | xp.any(rotation != 0, axis=-1)
    out = x + additive
    angle = xp.sqrt(xp.sum(rotation * rotation, axis=-1))
    turns = angle > 0
    safe = xp.where(turns, angle, 1.0)
    dq = xp.concatenate([xp.cos(safe / 2)[..., None], (xp.sin(safe / 2) / safe)[..., None] * rotation], axis=-1)
    q = out[..., S.BASE_QUAT]
    q = xp.where(turns[..., None], quat_mul(q, dq, xp), q)
    renorm = turns | xp.any(additive[..., S.BASE_QUAT] != 0, axis=-1)
    q = xp.where(renorm[..., None], q / xp.sqrt(xp.sum(q * q, axis=-1, keepdims=True)), q)
    out = xp.concatenate([out[..., :S.BASE_QUAT.start], q, out[..., S.BASE_QUAT.stop:]], axis=-1)
    return xp.where(moved[..., None], out, x)


def state_noise_row(std, seed: int, k: int) -> np.ndarray:
    """(37,) tick k's zero-mean Gaussian noise per state component: std * N(0, 1) drawn from [seed, k]."""
    return np.asarray(std, float) * np.random.default_rng([seed, k]).standard_normal(S.STATE_DIM)


def state_noise(std, seed: int, ticks: int) -> np.ndarray:
    """(ticks, 37) state_noise_row of ticks 0 .. ticks - 1."""
    return np.stack([state_noise_row(std, seed, k) for k in range(ticks)])
