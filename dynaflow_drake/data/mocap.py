"""Motion-capture clips: the marker importer, the pose-file importer, resampling to the control rate,
and poses -> 37-d states by finite differences.

Marker files (motion_imitation's `*_joint_pos.txt`, German Shepherd clips of Zhang et al. 2018): one
row per frame, 27 markers x (x, y, z) comma-separated, Y-up, metres, 60 Hz. `load_markers` turns them
Z-up with the proper rotation (x, y, z) -> (x, -z, y).

Pose files (motion_imitation's `motions/*.txt`): JSON with `FrameDuration` (s) and `Frames`, each
frame 19 numbers: root position (z-up, m), root quaternion (x, y, z, w) and 12 joint angles in the
order FR, FL, RR, RL x (hip, thigh, calf). `load_poses` reorders the quaternion to (w, x, y, z).
"""

from __future__ import annotations

import dataclasses
import datetime
import json
from pathlib import Path

import numpy as np

from dynaflow_drake.config_schema import quote
from dynaflow_drake.data.conditioning import gait_id
from dynaflow_drake.data.dataset import Dataset, make_meta
from dynaflow_drake.data.metrics import heading_velocity
from dynaflow_drake.errors import UserInputError
from dynaflow_drake.robot import state as S
from dynaflow_drake.robot.config import LEGS, Go1Config

N_MARKERS = 27
MARKER_RATE_HZ = 60.0
POSE_VALUES = 3 + 4 + S.NU
TIME_EPS = 1e-9  # slack when counting resampled frames that fit in a clip's span
SMALL = 1e-12  # below this sine / vector norm, rotations use their small-angle limits


@dataclasses.dataclass(frozen=True)
class MarkerLayout:
    """Marker indices of the clips (Peng et al.'s recipe); per-leg tuples follow LEGS (FR, FL, RR, RL)."""

    pelvis: int = 0
    neck: int = 3
    hips: tuple[int, ...] = (11, 6, 20, 16)  # right shoulder, left shoulder, right hip, left hip
    toes: tuple[int, ...] = (15, 10, 23, 19)

    def __post_init__(self):
        for name in ("hips", "toes"):
            idx = getattr(self, name)
            if len(idx) != len(LEGS) or not all(0 <= i < N_MARKERS for i in idx):
                raise UserInputError(f"marker layout: {name}: expected {len(LEGS)} indices in [0, {N_MARKERS}) for {LEGS}, got {idx}")


@dataclasses.dataclass(frozen=True)
class MarkerClip:
    """Marker positions (T, 27, 3), Z-up world frame (m), sampled every frame_dt seconds."""

    positions: np.ndarray
    frame_dt: float
    source: str
    start: int
    end: int

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def duration(self) -> float:
        """Span from the first to the last frame (s)."""
        return (self.n_frames - 1) * self.frame_dt


@dataclasses.dataclass(frozen=True)
class PoseClip:
    """Robot poses: root position (T, 3), root quaternion w,x,y,z (T, 4), joint angles (T, 12), every frame_dt s."""

    root_pos: np.ndarray
    root_quat: np.ndarray
    joints: np.ndarray
    frame_dt: float
    source: str

    @property
    def n_frames(self) -> int:
        return int(self.root_pos.shape[0])

    @property
    def duration(self) -> float:
        return (self.n_frames - 1) * self.frame_dt

    def qpos(self) -> np.ndarray:
        """MuJoCo qpos (T, 19): position, quaternion (w, x, y, z), joints."""
        return np.concatenate([self.root_pos, self.root_quat, self.joints], axis=1)


def y_up_to_z_up(p: np.ndarray) -> np.ndarray:
    """Rotate points (..., 3) by +90 deg about x: (x, y, z) -> (x, -z, y), so the file's y (height) becomes z."""
    return np.stack([p[..., 0], -p[..., 2], p[..., 1]], axis=-1)


def load_markers(path, start: int | None = None, end: int | None = None, frame_rate: float = MARKER_RATE_HZ) -> MarkerClip:
    """Read a marker file (rows of 81 values), keep frames [start, end) and convert to Z-up."""
    path = Path(path)
    rows = _read_rows(path, N_MARKERS * 3, "values per row (27 markers x (x, y, z))")
    n = rows.shape[0]
    start = 0 if start is None else start
    end = n if end is None else end
    if not 0 <= start < end <= n:
        raise UserInputError(f"{path}: frame window: expected 0 <= start < end <= {n} (the file's frames), got start={start}, end={end}")
    if end - start < 2:
        raise UserInputError(f"{path}: frame window [{start}, {end}): expected at least 2 frames")
    if frame_rate <= 0:
        raise UserInputError(f"frame rate: expected > 0 Hz, got {frame_rate}")
    pos = y_up_to_z_up(rows[start:end].reshape(-1, N_MARKERS, 3))
    return MarkerClip(pos, 1.0 / frame_rate, path.name, start, end)


POSE_KEYS = ("FrameDuration", "Frames", "LoopMode", "EnableCycleOffsetPosition", "EnableCycleOffsetRotation",
             "MotionWeight")  # a motion_imitation pose file's keys; only the first two are read


def load_poses(path, ignore_extra: bool = False) -> PoseClip:
    """Read a motion_imitation pose file (JSON: FrameDuration, Frames of 19 values, quaternion x, y, z, w); another
    key than POSE_KEYS is an error (a misspelled one would be ignored), unless `ignore_extra`."""
    path = Path(path)
    if not path.is_file():
        raise UserInputError(f"{path}: no such pose file")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserInputError(f"{path}: not a JSON pose file ({e})") from None
    if not isinstance(doc, dict) or "Frames" not in doc or "FrameDuration" not in doc:
        raise UserInputError(f"{path}: expected a JSON object with keys 'FrameDuration' and 'Frames'")
    extra = sorted(set(doc) - set(POSE_KEYS))
    if extra and not ignore_extra:
        raise UserInputError(f"{path}: unexpected key(s) {quote(extra)}; expected some of {list(POSE_KEYS)} "
                             "(--ignore-extra imports the file without them)")
    dt = doc["FrameDuration"]
    if not isinstance(dt, (int, float)) or dt <= 0:
        raise UserInputError(f"{path}: FrameDuration: expected a positive number of seconds, got {dt!r}")
    frames = doc["Frames"]
    if not isinstance(frames, list) or len(frames) < 2:
        raise UserInputError(f"{path}: Frames: expected a list of at least 2 frames")
    for i, f in enumerate(frames):
        if not isinstance(f, list) or len(f) != POSE_VALUES:
            got = len(f) if isinstance(f, list) else type(f).__name__
            raise UserInputError(f"{path}: Frames[{i}]: expected {POSE_VALUES} values (root xyz, quaternion xyzw, 12 joints), got {got}")
    a = np.asarray(frames, dtype=np.float64)
    if not np.isfinite(a).all():
        raise UserInputError(f"{path}: Frames: non-finite values in frame {int(np.nonzero(~np.isfinite(a))[0][0])}")
    quat = a[:, [6, 3, 4, 5]]
    norms = np.linalg.norm(quat, axis=1)
    if (norms < 0.5).any():
        raise UserInputError(f"{path}: Frames[{int(np.argmin(norms))}]: root quaternion has norm {norms.min():.3g}, expected 1")
    return PoseClip(a[:, :3], quat / norms[:, None], a[:, 7:], float(dt), path.name)


def resample_times(duration: float, dt: float) -> np.ndarray:
    """Times 0, dt, 2 dt, ... that fit in [0, duration]."""
    if dt <= 0:
        raise UserInputError(f"resampling step: expected > 0 s, got {dt}")
    n = int(np.floor(duration / dt + TIME_EPS)) + 1
    return np.arange(n) * dt


def resample_markers(clip: MarkerClip, dt: float) -> MarkerClip:
    """Linear interpolation of every marker onto the times 0, dt, ... within the clip's span."""
    t_in = np.arange(clip.n_frames) * clip.frame_dt
    t_out = resample_times(clip.duration, dt)
    flat = clip.positions.reshape(clip.n_frames, -1)
    out = np.stack([np.interp(t_out, t_in, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return dataclasses.replace(clip, positions=out.reshape(len(t_out), N_MARKERS, 3), frame_dt=dt)


def resample_poses(clip: PoseClip, dt: float) -> PoseClip:
    """Linear interpolation of positions and joints, slerp of the root quaternion, onto 0, dt, ..."""
    t_in = np.arange(clip.n_frames) * clip.frame_dt
    t_out = resample_times(clip.duration, dt)

    def lerp(a):
        return np.stack([np.interp(t_out, t_in, a[:, k]) for k in range(a.shape[1])], axis=1)

    idx = np.clip(np.searchsorted(t_in, t_out, side="right") - 1, 0, clip.n_frames - 2)
    frac = (t_out - t_in[idx]) / clip.frame_dt
    quat = slerp(clip.root_quat[idx], clip.root_quat[idx + 1], frac)
    return dataclasses.replace(clip, root_pos=lerp(clip.root_pos), root_quat=quat, joints=lerp(clip.joints), frame_dt=dt)


def slerp(q0: np.ndarray, q1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Spherical interpolation between unit quaternions (N, 4) at fractions s (N,), shortest path."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0, -q1, q1)
    dot = np.clip(np.abs(dot), -1.0, 1.0)
    theta = np.arccos(dot)
    sin = np.sin(theta)
    small = sin < SMALL
    w0 = np.where(small, 1.0 - s, np.sin((1.0 - s) * theta) / np.where(small, 1.0, sin))
    w1 = np.where(small, s, np.sin(s * theta) / np.where(small, 1.0, sin))
    q = w0[:, None] * q0 + w1[:, None] * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def poses_to_states(clip: PoseClip) -> np.ndarray:
    """37-d states (T, 37) from poses; velocities by backward differences over frame_dt.

    v_t = (p_t - p_{t-1}) / dt (world frame), ω_t = log(R_{t-1}^T R_t) / dt (body frame), joint
    velocities likewise; frame 0 reuses frame 1's velocities. Backward differences match the
    semi-implicit Euler integrator of Φ (the new velocity moves the position).
    """
    dt = clip.frame_dt
    quat = _continuous_quaternions(clip.root_quat)
    lin = np.diff(clip.root_pos, axis=0) / dt
    ang = _body_rotation_vectors(quat[:-1], quat[1:]) / dt
    jv = np.diff(clip.joints, axis=0) / dt
    vel = np.concatenate([lin, ang, jv], axis=1)
    vel = np.concatenate([vel[:1], vel], axis=0)
    return np.concatenate([clip.root_pos, quat, clip.joints, vel], axis=1)


def check_joint_limits(clip: PoseClip, cfg: Go1Config, where: str) -> None:
    """Raise UserInputError naming the first joint and frame outside the config's joint limits."""
    lo, hi = np.asarray(cfg.joint_lower), np.asarray(cfg.joint_upper)
    bad = (clip.joints < lo) | (clip.joints > hi)
    if bad.any():
        t, j = map(int, np.argwhere(bad)[0])
        raise UserInputError(f"{where}: frame {t}: {cfg.joint_names[j]} = {clip.joints[t, j]:.3f} rad is outside the Go1 limits "
                             f"[{lo[j]}, {hi[j]}] ({int(bad.any(axis=1).sum())} frames out of range); were the poses made for another robot?")


def clip_dataset(states: np.ndarray, cfg: Go1Config, gait: str, source: str, **extra) -> Dataset:
    """A one-trajectory, state-only dataset: commands = (mean heading-frame v_x, 0, 0) at every step, one gait id."""
    states = np.asarray(states, dtype=np.float32)[None]
    vx = float(heading_velocity(states.astype(np.float64))[0, :, 0].mean())
    t = states.shape[1]
    commands = np.zeros((1, t, 3), np.float32)
    commands[..., 0] = vx
    now = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    meta = make_meta(cfg, seed=None, source=source, expert="none", precision="none", created_at=now,
                     commands_from="mean heading-frame forward speed of the clip; v_y = omega_z = 0",
                     velocities="backward differences of the poses over control_dt (angular: body frame)", **extra)
    return Dataset(states, commands, np.full((1, t), gait_id(gait), np.int32), None, meta)


def pose_dataset(path, cfg: Go1Config, gait: str = "gallop", ignore_extra: bool = False) -> Dataset:
    """State-only dataset from a pose file: load, check the joint limits, resample to control_dt, differentiate."""
    clip = load_poses(path, ignore_extra)
    check_joint_limits(clip, cfg, str(path))
    clip50 = resample_poses(clip, cfg.control_dt)
    return clip_dataset(poses_to_states(clip50), cfg, gait, f"poses:{Path(path).name}",
                        pose_file={"file": str(path), "frames": clip.n_frames, "frame_dt": clip.frame_dt})


def _continuous_quaternions(q: np.ndarray) -> np.ndarray:
    """Flip signs so consecutive quaternions lie in the same hemisphere (w kept >= 0 at frame 0)."""
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    q = q * np.where(q[0, 0] < 0, -1.0, 1.0)
    out = q.copy()
    for i in range(1, len(q)):
        if np.dot(out[i - 1], q[i]) < 0:
            out[i] = -q[i]
    return out


def _body_rotation_vectors(q0: np.ndarray, q1: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) of q0^-1 q1 (the rotation from q0 to q1 in q0's body frame)."""
    w0, v0 = q0[:, :1], -q0[:, 1:]
    w1, v1 = q1[:, :1], q1[:, 1:]
    w = w0 * w1 - np.sum(v0 * v1, axis=1, keepdims=True)
    v = w0 * v1 + w1 * v0 + np.cross(v0, v1)
    v = v * np.where(w < 0, -1.0, 1.0)
    w = np.abs(w)
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    angle = 2.0 * np.arctan2(norm, w)
    return np.where(norm > SMALL, v / np.where(norm > SMALL, norm, 1.0) * angle, 2.0 * v)


def _read_rows(path: Path, columns: int, what: str) -> np.ndarray:
    """Numeric rows of a comma/whitespace-separated text file, each with `columns` values."""
    if not path.is_file():
        raise UserInputError(f"{path}: no such marker file")
    rows = []
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        fields = line.replace(",", " ").split()
        if not fields:
            continue
        if len(fields) != columns:
            raise UserInputError(f"{path}:{lineno}: expected {columns} {what}, got {len(fields)}")
        try:
            row = [float(f) for f in fields]
        except ValueError as e:
            raise UserInputError(f"{path}:{lineno}: not a number ({e})") from None
        if not np.isfinite(row).all():
            raise UserInputError(f"{path}:{lineno}: non-finite value")
        rows.append(row)
    if not rows:
        raise UserInputError(f"{path}: no frames (expected rows of {columns} {what})")
    return np.asarray(rows)
